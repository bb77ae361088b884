"""The Reference/CPU DEMContactForce kernel's Verlet list: reused while particles move, rebuilt when
they have moved far enough, with the open boundary contacts kept across rebuilds.

The forces are compared with the brute-force NumPy evaluation of plugin_cases (every pair, no
neighbour search) at every configuration of a moving scene, and the event of an impact during which
the list is rebuilt at every evaluation with the NumPy transcription of docs/model.md section 7.
Units: mm, ms, g.
"""

import numpy as np
import pytest

from vibro_openmm.events import EVENT_FIELDS
from vibro_openmm.plugin import DEMContactForce, drain_events

from plugin_cases import (contact_cutoff, evaluate, make_force, make_table, numpy_forces,
                          random_scene, relative_error, set_state)
from test_plugin import TOLERANCE, expected_events, impact_scene, impact_table, make_context


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_forces_follow_moving_particles(platform):
    """40 configurations, each medium moving 0.05 mm per configuration in its own direction (2 mm
    in all, about ten list skins), the rotating wall turning, and once a medium jumping across the
    scene onto another one."""
    scene = random_scene(16, 10, seed=7)
    table = make_table("hertz_kuwabara_kono", "coulomb", "constant")
    media = ~scene["is_boundary"]
    rng = np.random.default_rng(8)
    heading = rng.normal(size=(len(media), 2))
    heading /= np.linalg.norm(heading, axis=1)[:, None]
    scenes = []
    for k in range(40):
        s = dict(scene, pos=scene["pos"].copy(), angle=scene["angle"] + 0.002 * k)
        s["pos"][media] += 0.05 * k * heading[media]
        if k >= 30:  # medium 0 jumps onto the last medium (0.3 mm overlap) and moves with it
            s["pos"][0] = s["pos"][scene["n_media"] - 1] + [1.7, 0.0]
        scenes.append(s)
    cutoff = max(contact_cutoff(s, numpy_forces(s, table)[3]) for s in scenes)
    context = make_context(scenes[0], make_force(scenes[0], table, cutoff), platform)
    touching = set()
    for s in scenes:
        forces, torques, energy, pairs = numpy_forces(s, table)
        touching.update(zip(pairs[0].tolist(), pairs[1].tolist()))
        set_state(context, s)
        f, m, e = evaluate(context)
        assert relative_error(f, forces) < TOLERANCE[platform]
        assert relative_error(m, torques) < TOLERANCE[platform]
        assert abs(e - energy) < TOLERANCE[platform] * abs(energy)
    # pairs come into and go out of contact over the run (the list must follow them)
    first = set(zip(*(a.tolist() for a in numpy_forces(scenes[0], table)[3][:2])))
    last = set(zip(*(a.tolist() for a in numpy_forces(scenes[-1], table)[3][:2])))
    assert len(last - first) > 20 and len(first - last) > 20 and len(touching) > len(first) + 40


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_event_across_list_rebuilds(platform):
    """An impact while a spectator ball far from it jumps 10 mm at every evaluation (a list rebuild
    at every evaluation) gives the one event of the NumPy transcription."""
    base = impact_scene()
    r = base["radius"][0]
    scene = {name: np.concatenate([value, value[:1]]) if isinstance(value, np.ndarray) else value
             for name, value in base.items()}
    scene["pos"][-1] = [20.0, 20.0]
    scene["vel"][-1] = 0.0
    scene["omega"][-1] = 0.0
    table = impact_table("hertz_kuwabara_kono")
    force = make_force(scene, table, 2.5)
    context = make_context(scene, force, platform)
    dt, steps = 1e-4, 300
    inv_m = 1.0 / scene["mass"][0]
    inertia = 0.4 * scene["mass"][0] * r ** 2
    samples, times = [], []
    for step in range(steps):
        t = step * dt
        f, m, _, pairs = numpy_forces(scene, table)
        scene["pos"][-1, 0] = 20.0 + 10.0 * (step % 2)
        set_state(context, scene)
        context.setParameter(DEMContactForce.sampleTimeParameter(), t)
        evaluate(context)
        samples.append(pairs)
        times.append(t)
        # velocity Verlet for the falling ball (boundary fixed, the spectator at rest)
        scene["vel"][0] += 0.5 * dt * f[0] * inv_m
        scene["omega"][0] += 0.5 * dt * m[0] / inertia
        scene["pos"][0] += dt * scene["vel"][0]
        f, m, _, _ = numpy_forces(scene, table)
        scene["vel"][0] += 0.5 * dt * f[0] * inv_m
        scene["omega"][0] += 0.5 * dt * m[0] / inertia
    events = drain_events(force, context)
    expected = expected_events(samples, times)
    assert len(expected) == 1 and len(events) == 1
    (j, i), e = expected[0]
    assert e["n"] > 20
    ev = events[0]
    assert (ev["segment"], ev["body"], ev["particle"]) == (8, 0, i) and j == 2
    for name in EVENT_FIELDS[3:]:
        assert ev[name] == pytest.approx(e[name], rel=1e-6, abs=1e-14), name
