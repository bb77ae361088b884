"""The start-up transient of a vibration run: the part's impact rate and the bed's kinetic energy
per vibration period (docs/technology.md section 7).

    python3 scripts/transient.py scenes/small_bed.toml --out runs/transient --platform CPU

runs the scene with the whole run observed (``technology.observe_from_ms = 0``), the event log
kept and a trajectory frame every 0.5 ms, then prints and writes (``transient.json`` in ``--out``)
per vibration period k (1 / the container's lowest harmonic frequency,
:func:`vibro_openmm.technology.window.vibration_period`): the impacts on the part per ms (events
on the part body with v_n of at least the run's impact threshold, contacts open at the start left
out), the bed's mean translational kinetic energy in the lab frame and relative to the container
(``MotionLaw.relative_velocity``), mJ, and each one relative to the mean of the periods after it.
``--analyse`` reads a run directory made so (with the event log and a trajectory) instead.

Units: ms, mJ, 1/ms.
"""

import argparse
import json
import tomllib
from pathlib import Path

import h5py
import numpy as np

from vibro_openmm.events import open_at_start
from vibro_openmm.job import JobOptions, run_job
from vibro_openmm.results import read_results
from vibro_openmm.scene import load_scene, parse_scene
from vibro_openmm.section import build_section
from vibro_openmm.technology.sections import part_body
from vibro_openmm.technology.window import container_body, vibration_period

#: Trajectory interval of the measurement, ms.
FRAME_MS = 0.5


def run(scene_path, out, platform):
    """Run the scene observed from the start, with the event log and a trajectory."""
    scene = load_scene(scene_path)
    doc = tomllib.loads(scene.to_toml())
    doc["technology"]["observe_from_ms"] = 0.0
    doc["output"]["event_log"] = True
    dt = build_section(scene).dt
    doc["output"]["trajectory_interval_steps"] = max(1, int(round(FRAME_MS / dt)))
    run_job(parse_scene(doc, str(scene_path)), out, JobOptions(platform=platform,
                                                               progress="bar"))


def analyse(out):
    """Per-period part impact rate and bed kinetic energies of a run directory.

    Returns
    -------
    dict
        period (ms), t0 (vibration start, ms), and per period: rate (1/ms), ke_lab, ke_container
        (mJ, mean over the period's frames), and each over the mean of the later periods.
    """
    out = Path(out)
    res = read_results(out / "results.h5")
    scene = parse_scene(tomllib.loads(res.scene_toml))
    period = vibration_period(scene)
    system = build_section(scene).system
    n, mass = system.n_media, system.mass[:system.n_media]
    law = scene.motion_laws()[container_body(scene.data["bodies"])]
    with h5py.File(out / "trajectory.h5") as f:
        time = f["time"][()].astype(float)
        xyz = f["coordinates"][:, :n, :2].astype(float)
        vel = f["velocities"][:, :n, :2].astype(float)
    t0 = time[0]                                         # the run's first frame: its start
    ev = res.events
    ev = ev[(ev["body"] == part_body(scene)) & (ev["v_n"] >= float(res.technology["min_speed"]))
            & ~open_at_start(ev, t0)]
    ke_lab = 0.5 * np.einsum("i,fij,fij->f", mass, vel, vel)
    rel = np.stack([law.relative_velocity(x, v, t) for x, v, t in zip(xyz, vel, time)])
    ke_rel = 0.5 * np.einsum("i,fij,fij->f", mass, rel, rel)
    periods = int(np.floor((float(res.provenance["simulated_time"]) - t0) / period + 1e-9))
    rows = []
    for k in range(periods):
        lo, hi = t0 + k * period, t0 + (k + 1) * period
        frames = (time >= lo) & (time < hi)
        rows.append({"period": k + 1, "t_from": lo, "t_to": hi,
                     "rate": int(np.sum((ev["t_start"] >= lo) & (ev["t_start"] < hi))) / period,
                     "ke_lab": float(ke_lab[frames].mean()),
                     "ke_container": float(ke_rel[frames].mean())})
    for name in ("rate", "ke_lab", "ke_container"):
        for k, row in enumerate(rows[:-1]):
            later = np.mean([r[name] for r in rows[k + 1:]])
            row[f"{name}_over_later"] = row[name] / later
    return {"period": period, "t0": t0, "periods": rows}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", help="scene file to run (omit with --analyse)")
    p.add_argument("--out", type=Path, required=True, help="run directory")
    p.add_argument("--platform", default=None, help="OpenMM platform (default: the fastest)")
    p.add_argument("--analyse", action="store_true", help="only analyse the run in --out")
    args = p.parse_args(argv)
    if not args.analyse:
        run(args.scene, args.out, args.platform)
    result = analyse(args.out)
    (args.out / "transient.json").write_text(json.dumps(result, indent=2))
    print(f"vibration period {result['period']:.4g} ms")
    print("period  t (ms)        part impacts/ms  (/later)  KE lab mJ  (/later)  "
          "KE container mJ  (/later)")
    for r in result["periods"]:
        def later(name):
            return f"{r[name + '_over_later']:.3f}" if name + "_over_later" in r else "  -  "
        print(f"{r['period']:6d}  {r['t_from']:5.1f}-{r['t_to']:5.1f}  {r['rate']:15.3f}  "
              f"{later('rate'):>8}  {r['ke_lab']:9.4g}  {later('ke_lab'):>8}  "
              f"{r['ke_container']:15.4g}  {later('ke_container'):>8}")


if __name__ == "__main__":
    main()
