"""Packed settling: :func:`settle_packed` settles sections together in one engine, each stopped by
its own rest criterion.

Units: mm, ms, g; m/s.
"""

import dataclasses
import time as _time

import numpy as np

from .. import contact
from ..errors import UserError
from .packing import pack_sections


def _needs_settling(section):
    """Whether ``run_job`` would settle ``section``: ``run.settle`` on, placed (not explicit)
    media, at least one medium."""
    run = section.scene.data["run"]
    return bool(run["settle"]) and section.placement.method != "explicit" and \
        section.system.n_media > 0


def settle_packed(sections, opts, scheme, dt, names=None):
    """Settle sections together in one engine, each stopped by its own rest criterion.

    The settling of :func:`vibro_openmm.job.run_job` (``job.settle_section``: moduli softened by
    ``run.settle_softening``, the time step scaled with the contact time, bodies at rest, media
    under gravity; :func:`vibro_openmm.loading.settle`'s criterion) for packed sections: the checks
    come every twentieth of the shortest free-fall time over the beds; a section is settled, and
    its state taken, when its media kinetic energy was below ``KE_FRACTION`` sum(m |g| R) at two
    consecutive checks and its own free-fall time has passed, or at its ``run.settle_max_ms``
    (default 30 free-fall times); each is then stiffened to the real moduli on its own
    (:func:`vibro_openmm.job.stiffen`, as ``job.settle_section`` does). Sections that do not settle
    (``run.settle`` false, explicit media) are returned as they are.

    Parameters
    ----------
    sections : sequence of Section
    opts : JobOptions
    scheme : str
    dt : float
        Vibration time step, ms.
    names : sequence of str, optional
        Section names for the messages.

    Returns
    -------
    list of (DEMSystem, dict or None)
        Each section's settled system (time 0) and its settle record, as ``job.settle_section``
        returns.
    """
    from .. import job as J
    from ..loading import KE_FRACTION, hold_bodies, measure_bed

    sections = list(sections)
    names = list(names) if names is not None else [f"sections[{k}]" for k in range(len(sections))]
    out = [(s.system, None) for s in sections]
    todo = [k for k, s in enumerate(sections) if _needs_settling(s)]
    if not todo:
        return out
    runs = [sections[k].scene.data["run"] for k in todo]
    for k, run in zip(todo, runs):
        if run["settle_softening"] != runs[0]["settle_softening"]:
            raise UserError(f"{names[k]}: run.settle_softening = {run['settle_softening']} differs "
                            f"from {names[todo[0]]}'s {runs[0]['settle_softening']}; settle the "
                            "sections one by one (settle='each') or give them one softening")
    start = _time.perf_counter()
    systems = [sections[k].system for k in todo]
    packed, layout = pack_sections(systems, names=[names[k] for k in todo])
    softening = max(J.settle_softening(s, J.settle_request(sections[k].scene))
                    for k, s in zip(todo, systems))
    table = contact.softened_table(packed.table, softening)
    soft_dt = dt * np.nanmin(table.contact_time) / np.nanmin(packed.table.contact_time)
    n = packed.n_media
    rest = dataclasses.replace(hold_bodies(packed), table=table)
    g = float(np.linalg.norm(packed.gravity))
    if not g > 0:
        raise UserError("gravity is zero; settling needs gravity (default (0, -9.81e-3) mm/ms^2)")
    threshold, t_fall, max_time = [], [], []
    for s, run in zip(systems, runs):
        r = s.radius[:s.n_media]
        threshold.append(KE_FRACTION * float(np.sum(s.mass[:s.n_media] * g * r)))
        t_fall.append(float(np.sqrt(2.0 * (np.ptp(s.positions[:s.n_media, 1]) + 2.0 * r.max())
                                    / g)))
        max_time.append(30.0 * t_fall[-1] if run["settle_max_ms"] is None
                        else float(run["settle_max_ms"]))
    check = min(t_fall) / 20.0
    J.say(opts, {"phase": "settle", "sections": len(todo), "softening": softening,
                  "dt_ms": soft_dt, "max_ms": max(max_time)},
           f"settling {len(todo)} sections together ({n} media under gravity, bodies at rest, "
           f"moduli x {softening:g}, dt {soft_dt * 1e3:.3g} us)...")
    limit = min(run["overlap_limit"] for run in runs)  # one engine: the strictest
    engine = J.make_engine(rest, scheme, soft_dt, opts, limit)
    below = [0] * len(todo)
    taken = [None] * len(todo)
    while any(t is None for t in taken):
        left = max(m for m, t in zip(max_time, taken) if t is None) - engine.time
        if left <= 0.5 * engine.dt:  # run() rounds to whole steps
            break
        engine.run(min(check, left))
        x, v, w = engine.positions, engine.velocities, engine.omega
        for i, (s, slot) in enumerate(zip(systems, layout.slots)):
            if taken[i] is not None:
                continue
            rows = np.arange(*slot.media)
            m = s.mass[:s.n_media]
            ke = 0.5 * float(np.sum(m * np.sum(v[rows] ** 2, axis=1))) + \
                0.5 * float(np.sum(s.inertia[:s.n_media] * w[rows] ** 2))
            below[i] = below[i] + 1 if ke < threshold[i] else 0
            if below[i] >= 2 and engine.time >= t_fall[i] or \
                    max_time[i] - engine.time <= 0.5 * engine.dt:
                taken[i] = (x[rows] - slot.offset, v[rows].copy(), w[rows].copy(),
                            float(engine.time), below[i] >= 2)
    wall = _time.perf_counter() - start
    for i, k in enumerate(todo):
        s = systems[i]
        pos, vel, omg, t, settled = taken[i] if taken[i] is not None else (
            engine.positions[np.arange(*layout.slots[i].media)] - layout.slots[i].offset,
            engine.velocities[np.arange(*layout.slots[i].media)],
            engine.omega[np.arange(*layout.slots[i].media)], float(engine.time), False)
        nk = s.n_media
        bed = measure_bed(sections[k].bodies, pos, s.radius[:nk])
        system = dataclasses.replace(
            s, positions=np.vstack([pos, s.positions[nk:]]),
            velocities=np.vstack([vel, s.velocities[nk:]]),
            omega=np.concatenate([omg, s.omega[nk:]]), time=0.0)
        record = {"settled": bool(settled), "settle_time_ms": t, "settle_wall_s": float(wall),
                  "packing_fraction": float(bed.packing_fraction),
                  "fill_height_mm": float(bed.fill_height), "settle_batched": True}
        system, stiffen_record = J.stiffen(system, softening, scheme, dt, opts,
                                           sections[k].scene.data["run"]["overlap_limit"])
        record.update(stiffen_record)
        out[k] = (system, record)
    J.say(opts, {"phase": "settled", "sections": len(todo), "wall_s": wall,
                  "settled": [out[k][1]["settled"] for k in todo],
                  "time_ms": [out[k][1]["settle_time_ms"] for k in todo]},
           f"settled {len(todo)} sections in {wall:.0f} s: "
           + ", ".join(f"{out[k][1]['settle_time_ms']:.3g} ms"
                       + ("" if out[k][1]["settled"] else " (not at rest)") for k in todo))
    return out
