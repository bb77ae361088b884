"""Back from the packed engine to the sections: contact events (:func:`split_events`) and
systems at a packed state (:func:`split_systems`) in each section's own frame and numbering.

Units: mm, m/s, rad/ms, ms.
"""

import dataclasses

import numpy as np


def split_events(events, layout):
    """Split a packed engine's contact events into each section's own numbering.

    Parameters
    ----------
    events : ndarray of EVENT_DTYPE
    layout : BatchLayout

    Returns
    -------
    list of ndarray of EVENT_DTYPE
        One per section, particle, body and segment ids of the section alone, in the given order.

    Raises
    ------
    ValueError
        An event whose body is not in its medium's section (two sections interacted: a bug).
    """
    events = np.asarray(events)
    which = layout.section_of_media(events["particle"]) if len(events) else np.zeros(0, int)
    out = []
    for k, slot in enumerate(layout.slots):
        ev = events[which == k].copy()
        local_body = ev["body"] - slot.body_offset
        if np.any((local_body < 0) | (local_body >= slot.n_bodies)):
            bad = ev[(local_body < 0) | (local_body >= slot.n_bodies)][0]
            raise ValueError(f"packed medium {int(bad['particle'])} of section {k} touched body "
                             f"{int(bad['body'])} of another section: the sections interacted")
        ev["particle"] -= slot.media[0]
        ev["body"] = local_body
        ev["segment"] -= slot.segment_offset
        out.append(ev)
    return out


def split_systems(layout, positions, velocities, omega, time):
    """The sections' own systems at a packed state.

    Parameters
    ----------
    layout : BatchLayout
    positions, velocities : ndarray (N+M, 2)
        Packed state, mm and m/s.
    omega : ndarray (N+M,)
        rad/ms.
    time : float
        ms.

    Returns
    -------
    list of DEMSystem
        Each section's system (as given to :func:`pack_sections`) with its media at the packed
        state moved back to its own frame and its boundary rows at ``time``.
    """
    out = []
    for k, (s, slot) in enumerate(zip(layout.systems, layout.slots)):
        n = s.n_media
        pos = layout.section_positions(k, positions)
        vel = layout.section_rows(k, velocities)
        omg = layout.section_rows(k, omega)
        p, v, w, _ = s.boundary_state(time)
        pos[n:], vel[n:], omg[n:] = p, v, w
        out.append(dataclasses.replace(s, positions=pos, velocities=vel, omega=omg,
                                       time=float(time)))
    return out
