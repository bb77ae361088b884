"""The verification cases (issue 2) and the ``validate`` command."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibro_openmm import cli, validation
from vibro_openmm.errors import UserError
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

    def fail(names, engine, platform=None, precision=None, integrator_impl="native"):
        return [Check("x", "q", 2.0, 1.0, tolerance=0.1)]
    monkeypatch.setattr(validation, "run_cases", fail)
    assert cli.main(["validate"]) == 1
    assert "[FAIL] x: q" in capsys.readouterr().out

    def user_error(names, engine, platform=None, precision=None, integrator_impl="native"):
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
    pytest.importorskip("vibro_openmm.engine.runner")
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
    cases = ["hertz_impact", "restitution", "oblique_impact", "vibrating_plate", "convergence"]
    checks = validation.run_cases(cases, "openmm", platform)
    failed = [c.as_dict() for c in checks if not c.passed]
    assert not failed, failed
    assert len(checks) >= 25


def test_cases_run_with_the_custom_integrator():
    """validate --integrator-impl custom: the CustomIntegrator passes the same cases."""
    pytest.importorskip("vibro_openmm.engine.runner")
    assert_all_pass(run_cases(["hertz_impact", "oblique_impact"], engine="openmm",
                              platform="CPU", integrator_impl="custom"))
    with pytest.raises(UserError, match="--integrator-impl go with --engine openmm"):
        run_cases(["hertz_impact"], engine="serial", integrator_impl="custom")
