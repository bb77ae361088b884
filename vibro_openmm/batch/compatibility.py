"""Which sections can share one engine: :func:`check_batchable` refuses the others, naming the
field that differs (contact model, gravity, drag, start time, body motions, time step, scheme).

Units: mm, ms; motions reported in Hz, mm and degrees.
"""

import math

import numpy as np

from ..errors import UserError

#: Relative tolerance of the time steps of a batch: default time steps of the same materials differ
#: in the last bits (the calibration takes a mean media mass over another count, a median sphere
#: radius of a moved contour); the batch runs with the first section's time step.
TOLERANCE = 1e-9


def _law_key(law):
    """A motion law without its centre: what a regime fixes."""
    return (tuple((float(h.frequency), tuple(float(a) for a in h.amplitude),
                   tuple(float(p) for p in h.phase)) for h in law.translation),
            tuple((float(h.frequency), float(h.amplitude), float(h.phase)) for h in law.rotation))


def _describe_motions(keys):
    """Motion keys (:func:`_law_key`) in the scene's units: Hz, mm, degrees."""
    def one(key):
        move, turn = key
        parts = [f"{f * 1e3:g} Hz ({a[0]:g}, {a[1]:g}) mm phase ({math.degrees(p[0]):g}, "
                 f"{math.degrees(p[1]):g}) deg" for f, a, p in move]
        parts += [f"rotation {f * 1e3:g} Hz {math.degrees(a):g} deg phase {math.degrees(p):g} deg"
                  for f, a, p in turn]
        return " + ".join(parts) or "at rest"
    return "[" + "; ".join(one(k) for k in keys) + "]"


def check_batchable(systems, dt=None, scheme=None, names=None):
    """Refuse sections that cannot share one engine, naming the field that differs.

    Parameters
    ----------
    systems : sequence of DEMSystem
    dt : sequence of float, optional
        Each section's time step, ms: must be equal.
    scheme : sequence of str, optional
        Each section's integrator scheme: must be equal.
    names : sequence of str, optional
        Section names for the messages (default ``sections[k]``).

    Raises
    ------
    UserError
        No sections; a section without boundary pseudo-particles (nothing keeps its media apart
        from the others) or without media; a different contact model (the laws), gravity,
        drag, start time, set of body motions, time step or integrator scheme. Pair tables
        (materials, restitution, friction, media size) may differ: each section keeps its own
        (:func:`merge_tables`).
    """
    systems = list(systems)
    if not systems:
        raise UserError("sections: give at least one section to batch")
    names = list(names) if names is not None else [f"sections[{k}]" for k in range(len(systems))]
    ref, first = systems[0], names[0]

    def refuse(k, field, mine, theirs, fix="batch only sections of one regime"):
        raise UserError(f"{names[k]}: {field} = {mine} differs from {first}'s {theirs}; {fix}")

    for k, s in enumerate(systems):
        if s.n_boundary == 0:
            raise UserError(f"{names[k]}: no boundary pseudo-particles; a batch needs walls that "
                            "keep each section's media apart from the others")
        if s.n_media == 0:
            raise UserError(f"{names[k]}: n_media = 0; add media to the section")
        if s.table.model != ref.table.model:
            refuse(k, "contact model", s.table.model, ref.table.model,
                   "one force computes every section with one set of laws: batch only sections "
                   "of one contact model")
        if not np.array_equal(s.gravity, ref.gravity):
            refuse(k, "gravity (mm/ms^2)", s.gravity.tolist(), ref.gravity.tolist())
        for field in ("drag_linear", "drag_angular", "time"):
            if getattr(s, field) != getattr(ref, field):
                refuse(k, field, getattr(s, field), getattr(ref, field))
        mine = sorted(set(_law_key(m) for m in s.motions))
        theirs = sorted(set(_law_key(m) for m in ref.motions))
        if mine != theirs:
            refuse(k, "body motions", _describe_motions(mine), _describe_motions(theirs),
                   "batch only sections vibrated by the same regime")
    for field, values in (("time step dt (ms)", dt), ("integrator scheme", scheme)):
        if values is None:
            continue
        values = list(values)
        if len(values) != len(systems):
            raise ValueError(f"{field}: {len(values)} values for {len(systems)} sections")
        for k, v in enumerate(values):
            if v != values[0] if isinstance(v, str) else \
                    not math.isclose(v, values[0], rel_tol=TOLERANCE, abs_tol=0.0):
                mine, theirs = (v, values[0]) if isinstance(v, str) else \
                    (f"{v:.6g}", f"{values[0]:.6g}")
                refuse(k, field, mine, theirs, "one integrator steps every section: give every "
                       "scene the same integrator.time_step_ms (and scheme)")
