"""Exact resume, every group: a run interrupted after a checkpoint and resumed (``--resume``) ends
with every dataset of results.h5, the event log and every dataset of the trajectory bit for bit
those of the uninterrupted run, and with the same final checkpoint.

On the OpenMM engine the scene is a settled bed of 250 soft balls vibrating in a box: balls with
three and more contacts at once, whose force sums depend on the order of the plugin's Verlet list,
which a restored Context builds anew (``OpenMMEngine.step`` rebuilds it at every block so that the
run and its resume agree). Reference and CPU (the threads of the CPU platform) are checked; the
serial engine, whose checkpoint holds its neighbour list, on the small box of test_job. The run is
interrupted the way a kill after a checkpoint leaves it: the third block of the vibration raises
(KeyboardInterrupt) before it steps, the checkpoint of the second block stays.
"""

import dataclasses
import tomllib

import h5py
import numpy as np
import pytest

from test_job import BOX
from vibro_openmm import job
from vibro_openmm.checkpoint import read_checkpoint
from vibro_openmm.job import JobOptions, run_job
from vibro_openmm.scene import parse_scene

#: Steps between trajectory frames (blocks end there and at the field samples).
FRAME_STEPS = 100


def bed_scene():
    """250 balls settled (softened, then stiffened) in a 90 mm box vibrating by 0.8 mm at 60 Hz,
    event log on, about 2,000 steps."""
    doc = tomllib.loads(BOX)
    doc["media"]["count"] = 250
    doc["bodies"][0]["shape"].update(width_mm=90.0, height_mm=90.0)
    doc["bodies"][0]["motion"]["harmonics"][0]["amplitude_mm"] = [0.8, 0.8]
    doc["run"].update(duration_ms=6.0, settle=True, settle_max_ms=20.0, settle_softening=0.1)
    doc["output"]["event_log"] = True
    return parse_scene(doc)


def box_scene():
    """The small box of test_job (40 balls, no settling), event log on, 2 ms."""
    doc = tomllib.loads(BOX)
    doc["run"]["duration_ms"] = 2.0
    doc["output"]["event_log"] = True
    return parse_scene(doc)


CASES = {"Reference": (bed_scene, dict(platform="Reference")),
         "CPU": (bed_scene, dict(platform="CPU")),
         "serial": (box_scene, dict(engine="serial"))}


def contents(path):
    """Every dataset of an HDF5 file by its path, and every attribute as ``path@name``; of the
    provenance not the wall times and the time of writing."""
    out = {}

    def add(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[()]
        for key, value in obj.attrs.items():
            if not (name == "provenance" and ("wall" in key or key == "created")):
                out[f"{name}@{key}"] = value
    with h5py.File(path, "r") as f:
        add("", f)
        f.visititems(add)
    return out


def same(x, y):
    """Bit for bit the same value (NaN where NaN)."""
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")


def leaves(tree, prefix=""):
    """The leaves of a checkpoint tree, by path."""
    if isinstance(tree, dict):
        return {k: v for key, value in tree.items()
                for k, v in leaves(value, f"{prefix}/{key}").items()}
    if isinstance(tree, (list, tuple)):
        return {k: v for i, value in enumerate(tree)
                for k, v in leaves(value, f"{prefix}/{i}").items()}
    return {prefix: tree}


def interrupt_third_block(monkeypatch):
    """Make the vibration run raise KeyboardInterrupt as its third block starts."""
    run_blocks = job.run_blocks

    def cut(engine, *args, **kw):
        calls = []

        def step(steps):
            calls.append(steps)
            if len(calls) == 3:
                raise KeyboardInterrupt
            engine.step(steps)
        return run_blocks(engine, *args, **{**kw, "step": step})
    monkeypatch.setattr(job, "run_blocks", cut)
    return run_blocks


@pytest.mark.parametrize("case", list(CASES))
def test_a_resumed_run_equals_the_uninterrupted_one_in_every_dataset(case, tmp_path, monkeypatch):
    from vibro_openmm import report
    monkeypatch.setattr(report, "make_report", lambda paths, out: [])   # plots: test_job's
    scene, options = CASES[case]
    opts = JobOptions(progress="quiet", trajectory_interval=FRAME_STEPS, **options)
    whole = run_job(scene(), tmp_path / "whole", opts)
    run_blocks = interrupt_third_block(monkeypatch)
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_job(scene(), cut, opts)
    assert 0 < read_checkpoint(cut / job.CHECKPOINT)["steps"] <= 2 * FRAME_STEPS
    monkeypatch.setattr(job, "run_blocks", run_blocks)
    resumed = run_job(scene(), cut, dataclasses.replace(opts, resume=True))
    assert resumed.steps == whole.steps > 5 * FRAME_STEPS

    a, b = contents(whole.results), contents(resumed.results)
    assert sorted(a) == sorted(b)
    assert len(a["events"]) > 0 and {"segments/count", "bodies/count", "histograms/v_n/counts",
                                     "fields/density", "bins/arc/rate", "time_series/count",
                                     "technology@observation_start", "provenance@steps"} <= set(a)
    for name in a:
        assert same(a[name], b[name]), name
    ta, tb = contents(tmp_path / "whole" / "trajectory.h5"), contents(cut / "trajectory.h5")
    assert sorted(ta) == sorted(tb) and len(ta["time"]) == whole.steps // FRAME_STEPS + 1
    for name in ta:
        assert same(ta[name], tb[name]), name
    ca = leaves(read_checkpoint(tmp_path / "whole" / job.CHECKPOINT))
    cb = leaves(read_checkpoint(cut / job.CHECKPOINT))
    assert sorted(ca) == sorted(cb)
    for name in ca:
        if "wall" not in name:                      # wall times of the run and the settling
            assert same(ca[name], cb[name]), name
