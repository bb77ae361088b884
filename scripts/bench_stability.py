"""Stability: the largest stable dt/t_c of each integrator and normal law, found by bisection, and
what the program does past it.

Writes ``<out>/stability<tag>.json`` and ``<out>/stability<tag>.png``. Usage::

    python scripts/bench_stability.py                      # serial engine, about 3 minutes
    python scripts/bench_stability.py --laws hertz --cases binary --tol 0.05   # quick
    python scripts/bench_stability.py --energy-growth 2 --laws hertz --cases clamped bed \
        --tag _runaway                                     # runaway only (not the 1% criterion)
    python scripts/bench_stability.py --past-from benchmarks/stability.json  # past-limit part

t_c is the pair table's contact time at the reference speed 0.5 m/s of the pair in contact (what
``STABILITY_LIMIT`` multiplies in ``vibro_openmm/job.py`` and the serial engine). Cases, all 3 mm
steel balls, laws ``hertz`` (elastic), ``hertz_kuwabara_kono``, ``hertz_tsuji``, ``linear`` (e = 0.8
at 0.5 m/s):

* ``binary``: head-on impact of two balls at 0.5 m/s. Unstable when the state becomes non-finite,
  the overlap exceeds 10% of R (runaway), the contact does not end, or the restitution exceeds 1.01
  (energy growth: 2% kinetic energy gained in one contact; ``--energy-growth`` sets the factor).
* ``clamped``: a persistent contact: a ball pressed between two flat walls (1 um overlap on each)
  moving at 0.1 m/s, 100 t_c. Unstable when the total energy (kinetic + elastic) ever exceeds 1.01
  times its start value (``--energy-growth``; 2 asks for a runaway only: the 1% criterion also
  catches velocity Verlet's bounded energy fluctuation), the overlap exceeds 10% of R or the state
  becomes non-finite.
* ``bed``: 100 balls in a hexagonal packing (1 um overlaps, 0.1 m/s random velocities) in a fixed
  box of flat wall arcs, no gravity, 50 t_c; the same energy and overlap criteria.

Bisection in log(dt/t_c) between a stable 0.002 and 2.0 until the bracket is narrower than ``--tol``
(relative); it assumes one stable-unstable transition. The engines refuse dt past
``STABILITY_LIMIT``; this script lifts that refusal (``allow_unstable``, or the constant in older
versions) while it bisects: the limit is what it measures.
Units: mm, ms, g, m/s.
"""

import argparse
import contextlib
import inspect
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib  # noqa: E402

import vibro_openmm.serial.engine as serial_engine  # noqa: E402
from vibro_openmm.timestep import STABILITY_LIMIT  # noqa: E402
from vibro_openmm.contact import NORMAL_LAWS, ContactModel, PairProperties  # noqa: E402
from vibro_openmm.errors import UserError  # noqa: E402
from vibro_openmm.serial import INTEGRATORS, SerialEngine  # noqa: E402
from vibro_openmm.validation import (BALL_RADIUS, FLAT_WALL_HALF_LENGTH,  # noqa: E402
                                     box_walls, lattice_bed, make_system, run_impact)

OVERLAP_RUNAWAY = 0.1   # of R
ENERGY_GROWTH = 1.01
LINEAR_CONTACT_TIME = 0.01  # ms, contact time given to the linear law


def _takes_allow_unstable(cls):
    return "allow_unstable" in inspect.signature(cls).parameters


@contextlib.contextmanager
def _limits_lifted():
    """Let a serial engine without ``allow_unstable`` take any dt (its __init__ checks it)."""
    saved = serial_engine.STABILITY_LIMIT
    serial_engine.STABILITY_LIMIT = {k: np.inf for k in saved}
    try:
        yield
    finally:
        serial_engine.STABILITY_LIMIT = saved


def unchecked_serial(system, integrator, dt):
    """A SerialEngine that accepts dt past STABILITY_LIMIT (``allow_unstable``, where it exists)."""
    if _takes_allow_unstable(SerialEngine):
        return SerialEngine(system, integrator, dt, allow_unstable=True)
    with _limits_lifted():
        return SerialEngine(system, integrator, dt)


def job_check(dt, contact_time, integrator, force):
    """The job's time-step check: ``timestep.check_stability`` or ``job.check_time_step``."""
    try:
        from vibro_openmm.timestep import check_stability
    except ImportError:
        from vibro_openmm.job import check_time_step

        class _Section:  # the two attributes check_time_step reads
            pass
        sec = _Section()
        sec.contact_time, sec.dt = contact_time, dt
        return check_time_step(sec, integrator, force)
    return check_stability(integrator, dt, contact_time, allow_unstable=force,
                           name="integrator.time_step_ms")


def _props(law):
    return PairProperties(1.0 if law == "hertz" else 0.8, 0.0)


def _system(case, law):
    """(DEMSystem, t_c in ms, steps of the run as a multiple of t_c)."""
    r, model = BALL_RADIUS, ContactModel(law, "none")
    kw = dict(model=model, properties=_props(law), speed_ref=0.5,
              linear_contact_time=LINEAR_CONTACT_TIME if law == "linear" else None)
    if case == "binary":
        s = make_system([[-r - 0.002, 0.0], [r + 0.002, 0.0]], [[0.25, 0.0], [-0.25, 0.0]], r, **kw)
        return s, float(s.table.contact_time[0, 0]), None
    if case == "clamped":
        d0 = 1e-3
        walls = {"points": [[0.0, 0.0], [0.0, 2 * r - 2 * d0]], "normals": [[0, 1], [0, -1]],
                 "half_length": FLAT_WALL_HALF_LENGTH * r}
        s = make_system([[0.0, r - d0]], [[0.0, 0.1]], r, walls=walls, **kw)
        return s, float(s.table.contact_time[0, 1]), 100.0
    pos, vel, width, height = lattice_bed(10, 10, r, -0.001, 0.1, seed=3, hexagonal=True)
    s = make_system(pos, vel, r, walls=box_walls(width, height, 2 * r), **kw)
    return s, float(np.nanmin(s.table.contact_time)), 50.0


def _max_overlap(engine):
    """Largest overlap / R over the media pairs and media-boundary pairs of the serial engine."""
    e = engine
    n = e.system.n_media
    x, v, w = e.field.contact_space(e.positions[:n], e.velocities[:n], e.omega[:n],
                                    e.system.boundary_state(e.time))
    ev = e.field.evaluate(x, v, w)
    return float(np.max(ev.pair.delta, initial=0.0)) / BALL_RADIUS


def trial(case, law, integrator, fraction):
    """Whether ``case`` with ``law`` runs stably at dt = fraction t_c; (stable, detail dict).

    The energy criterion is the module's ``ENERGY_GROWTH`` (``--energy-growth``).
    """
    system, t_c, duration = _system(case, law)
    with np.errstate(all="ignore"):
        eng = unchecked_serial(system, integrator, fraction * t_c)
        try:
            if case == "binary":
                out = run_impact(eng, max_steps=int(50 / fraction) + 50)
                e = (eng.velocities[1, 0] - eng.velocities[0, 0]) / 0.5
                d = out["delta_max"] / BALL_RADIUS
                ok = bool(np.isfinite(e) and e <= ENERGY_GROWTH and d <= OVERLAP_RUNAWAY)
                return ok, {"restitution": float(e), "max_overlap_over_r": float(d)}
            e0 = eng.kinetic_energy() + eng.elastic_energy()
            steps = int(np.ceil(duration / fraction))
            chunk = max(1, steps // 200)
            worst_e, worst_d = 1.0, 0.0
            for _ in range(0, steps, chunk):
                eng.step(chunk)
                ratio = (eng.kinetic_energy() + eng.elastic_energy()) / e0
                worst_e = max(worst_e, ratio) if np.isfinite(ratio) else np.inf
                worst_d = max(worst_d, _max_overlap(eng))
                if not (worst_e <= ENERGY_GROWTH and worst_d <= OVERLAP_RUNAWAY):
                    break
            ok = bool(worst_e <= ENERGY_GROWTH and worst_d <= OVERLAP_RUNAWAY)
            return ok, {"max_energy_ratio": float(worst_e), "max_overlap_over_r": float(worst_d)}
        except (RuntimeError, FloatingPointError, ValueError, MemoryError) as error:
            return False, {"failure": f"{type(error).__name__}: {error}"[:200]}


def bisect(case, law, integrator, tol, lo=0.002, hi=2.0):
    """Largest stable dt/t_c in [lo, hi]; returns the record fields."""
    trials = []
    ok, detail = trial(case, law, integrator, hi)
    trials.append({"dt_over_tc": hi, "stable": ok, **detail})
    if ok:
        return {"limit_dt_over_tc": hi, "bracket": [hi, None], "trials": trials}
    ok, detail = trial(case, law, integrator, lo)
    trials.append({"dt_over_tc": lo, "stable": ok, **detail})
    if not ok:
        return {"limit_dt_over_tc": None, "bracket": [None, lo], "trials": trials}
    while hi / lo > 1.0 + tol:
        mid = np.sqrt(lo * hi)
        ok, detail = trial(case, law, integrator, mid)
        trials.append({"dt_over_tc": mid, "stable": ok, **detail})
        lo, hi = (mid, hi) if ok else (lo, mid)
    return {"limit_dt_over_tc": lo, "bracket": [lo, hi], "trials": trials}


def past_the_limit(measured):
    """What the program does past the limit: the job's and engines' answers, as records.

    ``measured``: (case, law, integrator) -> measured limit. Runs the OpenMM engine (Reference) on
    the elastic bed at 0.9 STABILITY_LIMIT (accepted by the job without --force) where that is past
    the measured limit, and on the damped bed at 1.5 times its measured limit.
    """
    out = []
    t_c = 0.01
    for integ in INTEGRATORS:
        dt = 1.2 * STABILITY_LIMIT[integ] * t_c
        try:
            job_check(dt, t_c, integ, False)
            answer = "accepted"
        except UserError as error:
            answer = f"UserError: {error}"
        forced = job_check(dt, t_c, integ, True)
        out.append({"what": "the job's time-step check at 1.2 STABILITY_LIMIT", "integrator": integ,
                    "answer": answer, "with_force": "accepted" if forced is None else str(forced)})
        system, t_c, _ = _system("binary", "hertz_kuwabara_kono")
        try:
            SerialEngine(system, integ, 1.2 * STABILITY_LIMIT[integ] * t_c)
            answer = "accepted"
        except UserError as error:
            answer = f"UserError: {error}"
        out.append({"what": "SerialEngine at 1.2 STABILITY_LIMIT", "integrator": integ,
                    "answer": answer})
    for integ in INTEGRATORS:  # dt the job accepts without --force, past a measured limit
        frac = 0.9 * STABILITY_LIMIT[integ]
        limit = measured.get(("bed", "hertz", integ))
        if limit is not None and limit < frac:
            out.append(_openmm_past("bed", "hertz", integ, frac))
    for (case, law, integ), limit in measured.items():
        if limit is None or case != "bed" or law != "hertz_kuwabara_kono":
            continue
        frac = 1.5 * limit
        ok, detail = trial(case, law, integ, frac)
        out.append({"what": f"serial engine (refusal lifted) on the {case} at 1.5 x measured limit",
                    "integrator": integ, "law": law, "dt_over_tc": frac, "stable": ok,
                    "engine_guard": "none in the serial engine's step: only the job/engine dt "
                                    "refusal and the final non-finite check stop it",
                    **detail})
        out.append(_openmm_past(case, law, integ, frac))
    return out


def _openmm_past(case, law, integ, frac):
    """Run the OpenMM engine (Reference) past the limit and record whether its guard stops it."""
    rec = {"what": f"OpenMMEngine Reference on the {case} at {frac:.3g} t_c", "integrator": integ,
           "law": law, "dt_over_tc": frac}
    try:
        from vibro_openmm.engine.runner import GuardError, OpenMMEngine
    except ImportError as error:
        return {**rec, "answer": f"not run: {error}"}
    system, t_c, duration = _system(case, law)
    extra = {"allow_unstable": True} if _takes_allow_unstable(OpenMMEngine) else {}
    try:
        eng = OpenMMEngine(system, integ, frac * t_c, platform="Reference", **extra)
        e0 = eng.kinetic_energy() + eng.elastic_energy()
        eng.step(int(np.ceil(duration / frac)))
        rec["answer"] = ("finished without error, energy ratio "
                         f"{(eng.kinetic_energy() + eng.elastic_energy()) / e0:.4g}")
    except GuardError as error:
        rec["answer"] = f"GuardError: {error}"[:400]
    return rec


def plot(records, path):
    """Measured limit per integrator and law (bars per case), with STABILITY_LIMIT marked."""
    plt = benchlib.pyplot()
    cases = sorted({r["case"] for r in records})
    laws = sorted({r["law"] for r in records})
    fig, axes = plt.subplots(1, len(INTEGRATORS), figsize=(4 * len(INTEGRATORS), 3.8), sharey=True)
    for ax, integ in zip(np.atleast_1d(axes), INTEGRATORS):
        width = 0.8 / max(1, len(cases))
        for k, case in enumerate(cases):
            vals = [next((r["limit_dt_over_tc"] or 0 for r in records if r["integrator"] == integ
                          and r["law"] == law and r["case"] == case), 0) for law in laws]
            ax.bar(np.arange(len(laws)) + k * width, vals, width, label=case)
        ax.axhline(STABILITY_LIMIT[integ], color="k", ls="--", lw=1, label="STABILITY_LIMIT")
        ax.set_xticks(np.arange(len(laws)) + 0.4 - width / 2)
        ax.set_xticklabels([law.replace("hertz_", "") for law in laws], fontsize=8)
        ax.set_yscale("log")
        ax.set_title(integ)
    np.atleast_1d(axes)[0].set_ylabel("largest stable dt / t_c")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    """Bisect every case, law and integrator; write the JSON and PNG files."""
    global ENERGY_GROWTH
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=["binary", "clamped", "bed"],
                   choices=["binary", "clamped", "bed"])
    p.add_argument("--laws", nargs="+", default=list(NORMAL_LAWS), choices=list(NORMAL_LAWS))
    p.add_argument("--integrators", nargs="+", default=list(INTEGRATORS), choices=list(INTEGRATORS))
    p.add_argument("--tol", type=float, default=0.02, help="relative width of the final bracket")
    p.add_argument("--energy-growth", type=float, default=ENERGY_GROWTH,
                   help="unstable when the energy (or, binary, the restitution) exceeds this "
                        "factor of its start value; 2 asks for runaway only")
    p.add_argument("--past-from", default=None,
                   help="JSON of an earlier run: redo only its past_the_limit part, in place")
    p.add_argument("--out", default="benchmarks")
    p.add_argument("--tag", default="")
    args = p.parse_args(argv)
    ENERGY_GROWTH = args.energy_growth
    records, measured = [], {}
    if args.past_from:
        with open(args.past_from) as f:
            old = json.load(f)
        measured = {(r["case"], r["law"], r["integrator"]): r["limit_dt_over_tc"]
                    for r in old["limits"]}
        old["past_the_limit"] = past_the_limit(measured)
        benchlib.write_json(old, args.past_from)
        return
    for case in args.cases:
        for law in args.laws:
            for integ in args.integrators:
                res = bisect(case, law, integ, args.tol)
                measured[(case, law, integ)] = res["limit_dt_over_tc"]
                system, t_c, _ = _system(case, law)
                records.append({"name": f"stability_{case}_{law}_{integ}", "case": case,
                                "law": law, "integrator": integ, "engine": "serial",
                                "device": benchlib.cpu_model(), "platform": "serial",
                                "precision": "double", "n_particles": int(system.n_media),
                                "n_boundary": int(system.n_boundary), "t_c": t_c,
                                "stability_limit_constant": STABILITY_LIMIT[integ],
                                "energy_growth_criterion": ENERGY_GROWTH, **res})
                print(f"{case:8s} {law:20s} {integ:10s} limit dt/t_c = {res['limit_dt_over_tc']} "
                      f"(STABILITY_LIMIT {STABILITY_LIMIT[integ]:.4f})", flush=True)
    out = {"limits": records, "past_the_limit": past_the_limit(measured)}
    benchlib.write_json(out, os.path.join(args.out, f"stability{args.tag}.json"))
    plot(records, os.path.join(args.out, f"stability{args.tag}.png"))


if __name__ == "__main__":
    main()
