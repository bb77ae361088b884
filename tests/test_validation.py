"""The verification cases (each against its closed-form value and tolerance) and the ``validate`` command."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibro_openmm import cli, validation
from vibro_openmm.errors import UserError
from vibro_openmm.serial import SerialEngine
from vibro_openmm.validation import CASES, Check, linear_clamped, run_cases


def assert_all_pass(checks):
    failed = [line for c, line in zip(checks, validation.format_table(checks)) if not c.passed]
    assert checks and not failed, "\n".join(failed)


@pytest.mark.parametrize("name", [n for n in CASES if n != "energy"])
def test_case_passes(name):
    assert_all_pass(CASES[name]())


@pytest.mark.slow
def test_energy_case_passes():
    assert_all_pass(CASES["energy"]())


def test_impact_speed_recording_by_scheme():
    """PEC and Verlet sample a contact before its force acts: the free-flight speed exactly; PECE
    samples the corrected state, which the contact has slowed: low by about 0.1% at t_c/50 and
    about 3 times less at t_c/100 (the Hertz force's delta^(3/2) onset over one step: order 2.5
    at most, 1.6 measured over this pair of steps)."""
    speeds = {}
    for integrator in ("abm4_pece", "abm4_pec", "verlet"):
        for fraction in (1 / 50, 1 / 100):
            recorded, v, count = validation.recorded_impact_speeds(SerialEngine, integrator,
                                                                   fraction, n=50)
            assert count == 50
            speeds[integrator, fraction] = recorded.mean() / v.mean() - 1.0
    assert speeds["abm4_pec", 1 / 50] == speeds["verlet", 1 / 50] == 0.0
    assert -2e-3 < speeds["abm4_pece", 1 / 50] < -5e-4
    assert 2.5 < speeds["abm4_pece", 1 / 50] / speeds["abm4_pece", 1 / 100] < 4.5


def test_linear_clamped_against_direct_integration():
    zeta, omega0 = 0.2, 3.0

    def rhs(_, y):
        return [y[1], -max(omega0 ** 2 * y[0] + 2 * zeta * omega0 * y[1], 0.0)]

    def apart(_, y):
        return y[0]
    apart.terminal, apart.direction = True, -1
    sol = solve_ivp(rhs, (0, 10), [0.0, 1.0], events=apart, rtol=1e-12, atol=1e-14, max_step=1e-3)
    e, t = linear_clamped(zeta, omega0)
    assert e == pytest.approx(-sol.y_events[0][0][1], rel=1e-8)
    assert t == pytest.approx(sol.t_events[0][0], rel=1e-8)
    assert linear_clamped(0.0, omega0) == pytest.approx((1.0, np.pi / omega0))


def test_check_relations():
    assert Check("c", "q", 1.004, 1.0, tolerance=5e-3).passed
    assert not Check("c", "q", 1.006, 1.0, tolerance=5e-3).passed
    assert Check("c", "q", 0.5, 1.0, relation="<=").passed
    assert not Check("c", "q", 0.5, 1.0, relation=">=").passed
    assert Check("c", "q", 0.5, 1.0, relation=">=").error is None


def test_validate_command_json(capsys):
    assert cli.main(["validate", "--case", "hertz_impact", "--json"]) == 0
    records = json.loads(capsys.readouterr().out)
    assert len(records) == 6 and all(r["passed"] for r in records)
    assert {"case", "quantity", "measured", "expected", "error", "tolerance", "passed"} <= set(records[0])


def test_validate_exit_codes(monkeypatch, capsys):
    assert cli.main(["validate", "--case", "vibrating_plate"]) == 0
    out = capsys.readouterr().out
    assert "[PASS] vibrating_plate" in out and "checks passed" in out

    def fail(names, engine, platform=None, precision=None, integrator_impl="native", **kw):
        return [Check("x", "q", 2.0, 1.0, tolerance=0.1)]
    monkeypatch.setattr(validation, "run_cases", fail)
    assert cli.main(["validate"]) == 1
    assert "[FAIL] x: q" in capsys.readouterr().out

    def user_error(names, engine, platform=None, precision=None, integrator_impl="native",
                   **kw):
        raise UserError("--case = 'nope' is not a validation case")
    monkeypatch.setattr(validation, "run_cases", user_error)
    assert cli.main(["validate"]) == 2
    assert "nope" in capsys.readouterr().err


def test_unknown_case_and_engine_are_user_errors():
    with pytest.raises(UserError, match="nope"):
        run_cases(["nope"])
    with pytest.raises(UserError, match="lammps"):
        run_cases(["hertz_impact"], engine="lammps")


def test_cases_run_on_the_openmm_engine():
    assert_all_pass(run_cases(["hertz_impact", "oblique_impact"], engine="openmm"))


def _platforms():
    import openmm
    names = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]
    from vibro_openmm import plugin
    opencl = "OpenCL" in names and any("OpenCL" in p for p in plugin.KERNEL_LIBRARIES)
    return ["CPU", pytest.param("OpenCL", marks=pytest.mark.skipif(
        not opencl, reason="no OpenCL platform with the plugin's OpenCL kernel"))]


@pytest.mark.parametrize("platform", _platforms())
def test_validation_cases_pass_on_the_openmm_engine(platform):
    """Every case but the long energy bed (run on CPU by `vibro-openmm validate --engine openmm
    --platform CPU`: all 32 checks pass, benchmarks/validation_openmm_cpu.json)."""
    cases = ["hertz_impact", "restitution", "oblique_impact", "vibrating_plate", "impact_speed",
             "convergence"]
    checks = validation.run_cases(cases, "openmm", platform)
    failed = [c.as_dict() for c in checks if not c.passed]
    assert not failed, failed
    assert len(checks) >= 28


def test_cases_run_with_the_custom_integrator():
    """validate --integrator-impl custom: the CustomIntegrator passes the same cases."""
    assert_all_pass(run_cases(["hertz_impact", "oblique_impact"], engine="openmm",
                              platform="CPU", integrator_impl="custom"))
    with pytest.raises(UserError, match="--integrator-impl go with --engine openmm"):
        run_cases(["hertz_impact"], engine="serial", integrator_impl="custom")


# ------------------------------------------------------------------------------------------------
# convergence order above the rounding floor


def _floored_sweep(p=2.5, floor=1e-5, steps=8):
    """err = C dt^p + floor at dt = t_c/6.25 halved ``steps - 1`` times (1e-2 at the largest)."""
    dt = 2.0 ** -np.arange(steps) / 6.25
    return dt, 1e-2 * (dt / dt[0]) ** p + floor


def test_fit_order_drops_the_plateau_of_a_floored_sweep():
    """err = C dt^p + F: the plain fit over every point is far below p; fit_order drops the
    points within a factor 3 of the smallest-step error (C dt^p < 2 F) and gets p back to the
    bias of F on the points kept (log(1 + F / (C dt^p)) <= log 1.5 at the last one kept)."""
    dt, err = _floored_sweep()
    assert np.polyfit(np.log(dt), np.log(err), 1)[0] < 1.5
    fit = validation.fit_order(dt, err)
    assert fit.enough and fit.order == pytest.approx(2.5, abs=0.1)
    assert fit.used.tolist() == (1e-2 * (dt / dt[0]) ** 2.5 > 2e-5).tolist()
    assert fit.plateau == err[-1] and fit.plateau_points == 4


def test_fit_order_without_a_floor_uses_every_point():
    """A pure power law (double precision's case): no plateau, every point, the exact order."""
    dt = 2.0 ** -np.arange(4) / 25
    fit = validation.fit_order(dt, 3e-2 * dt ** 2.55)
    assert fit.used.all() and fit.plateau_points == 0 and fit.plateau == 0.0
    assert fit.order == pytest.approx(2.55, rel=1e-12)


def test_fit_order_stated_floor_and_too_few_points():
    """A noisy floor whose smallest-step error is small by chance shows no plateau; the stated
    floor drops those points. Fewer than three points left: no order."""
    dt = 2.0 ** -np.arange(6) / 6.25
    err = 1e-2 * (dt / dt[0]) ** 2.5 + np.array([0, 0, 0, 0, 0.8e-5, 0.1e-5])
    assert validation.fit_order(dt, err).plateau_points == 0
    fit = validation.fit_order(dt, err, floor=2e-5)
    assert fit.used.tolist() == [True, True, True, True, False, False]
    assert fit.order == pytest.approx(2.5, rel=1e-12)
    few = validation.fit_order(dt[3:], err[3:], floor=2e-5)
    assert not few.enough and np.isnan(few.order) and few.used.tolist() == [True, False, False]


def test_exit_velocity_floor():
    """1.5 u 2R / (delta_max sqrt(n)): u = 2^-24 in single, delta_max of the Hertz impact."""
    _, d_max = validation.hertz_binary_impact(0.5)
    assert d_max == pytest.approx(1.7566e-3, rel=1e-3)   # the hertz_impact case checks it
    single = validation.exit_velocity_floor("single", 1 / 100)
    assert single == pytest.approx(1.5 * 2.0 ** -24 * 3.0 / d_max / 10.0)
    assert validation.exit_velocity_floor("double", 1 / 100) == pytest.approx(single * 2.0 ** -29)


def test_flagged_check(monkeypatch, capsys):
    flagged = Check("convergence", "order", float("nan"), 2.0, relation=">=", flag="too few")
    assert flagged.passed is None and flagged.error is None
    assert flagged.as_dict()["measured"] is None and flagged.as_dict()["flag"] == "too few"
    assert validation.format_table([flagged]) == ["[FLAG] convergence: order: too few"]

    def one_flagged(names, engine, platform=None, precision=None, integrator_impl="native",
                    **kw):
        return [Check("x", "q", 1.0, 1.0, tolerance=0.1), flagged]
    monkeypatch.setattr(validation, "run_cases", one_flagged)
    assert cli.main(["validate"]) == 0
    assert "1 of 2 checks passed, 1 flagged" in capsys.readouterr().out


def _opencl():
    import openmm
    from vibro_openmm import plugin
    names = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]
    return "OpenCL" in names and any("OpenCL" in p for p in plugin.KERNEL_LIBRARIES)


def test_force_precision():
    assert validation.exit_velocity_error("verlet", 1 / 25)[1] == "double"
    assert validation.exit_velocity_error("verlet", 1 / 25, "openmm")[1] == "double"


@pytest.mark.skipif(not _opencl(), reason="no OpenCL platform with the plugin's OpenCL kernel")
def test_convergence_in_mixed_precision_is_flagged_not_failed():
    """Single-precision forces floor the exit-velocity error near 1e-5 (measured on PoCL: 5e-6 to
    2e-5 at t_c/50..t_c/200, where double gives 5e-7 to 1.6e-5): the plain fit gave orders of 1.0
    to 1.3 and failed. Above the floor at most two of the four steps are left, so each scheme's
    check is flagged with the advice to run in double, and none fails."""
    checks = run_cases(["convergence"], "openmm", "OpenCL", "mixed")
    assert len(checks) == 3
    for c in checks:
        assert c.passed is None, c.as_dict()
        assert "single-precision forces" in c.quantity and "--precision double" in c.flag
