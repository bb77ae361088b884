"""Scene files: checking, defaults, unit conversion, clear errors."""

import math
import tomllib

import pytest

from vibro_openmm import units
from vibro_openmm.errors import UserError
from vibro_openmm.scene import load_scene, parse_scene, scene_reference

WALL_SCENE = """
[scene]
name = "ball on a plate"

[materials.soft]
youngs_modulus_mpa = 100.0
poisson_ratio = 0.25
density_kg_m3 = 2000

[contact]
normal = "hertz_tsuji"
restitution = 0.7

[[contact.pairs]]
materials = ["steel", "soft"]
restitution = 0.5
friction = 0.2

[media]
diameter_mm = 2.0

[[media.particles]]
x_mm = 0.0
y_mm = 1.5
vy_m_s = -0.3

[[bodies]]
name = "plate"
material = "soft"

[[bodies.walls]]
start_mm = [-10.0, 0.0]
end_mm = [10.0, 0.0]

[bodies.motion]
harmonics = [{frequency_hz = 50.0, amplitude_mm = [0.0, 0.1], phase_deg = [0.0, 90.0]}]
"""


def test_values_are_converted_to_internal_units():
    s = parse_scene(tomllib.loads(WALL_SCENE))
    soft = s.material("soft")
    assert soft.density == pytest.approx(2000 * 1e-9 / 1e-3)  # g/mm^3
    law = s.motion_laws()[0]
    assert law.translation[0].frequency == pytest.approx(0.05)  # 1/ms
    assert law.translation[0].phase[1] == pytest.approx(math.pi / 2)
    assert law.peak_speed() == pytest.approx(0.1 * 2 * math.pi * 0.05)
    assert s.pair_properties("soft", "steel").restitution == 0.5
    assert s.pair_properties("steel", "steel").restitution == 0.7
    assert s.reference_speed() == 0.5
    assert s.data["environment"]["gravity_m_s2"][1] == pytest.approx(-units.STANDARD_GRAVITY * 1e3)


def test_checked_scene_round_trips_through_toml():
    s = parse_scene(tomllib.loads(WALL_SCENE))
    again = parse_scene(tomllib.loads(s.to_toml()))
    assert again.data == s.data


@pytest.mark.parametrize("edit, message", [
    (("media", "diamter_mm", 3.0), "unknown key 'media.diamter_mm': did you mean 'diameter_mm'"),
    (("contact", "normal", "hertz_tsuij"), "did you mean 'hertz_tsuji'"),
    (("media", "diameter_mm", -1.0), "media.diameter_mm = -1.0: a finite number > 0"),
    (("media", "count", 2.5), "media.count = 2.5: expected a int"),
    (("integrator", "scheme", "rk4"), "integrator.scheme = 'rk4'"),
    (("media", "material", "unobtainium"), "material 'unobtainium' is not defined"),
])
def test_bad_input_names_key_value_and_fix(edit, message):
    doc = tomllib.loads(WALL_SCENE)
    section, key, value = edit
    doc.setdefault(section, {})[key] = value
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_scene(doc)


def test_missing_required_key_and_missing_file():
    doc = tomllib.loads(WALL_SCENE)
    del doc["materials"]["soft"]["poisson_ratio"]
    with pytest.raises(UserError, match="missing key 'materials.soft.poisson_ratio'"):
        parse_scene(doc)
    with pytest.raises(UserError, match="not found"):
        load_scene("/nonexistent/scene.toml")


def test_docs_scene_reference_is_generated_from_the_schema():
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "docs" / "scene.md"
    assert path.read_text() == scene_reference(), "regenerate docs/scene.md from scene_reference()"


def test_motion_ramp_ms_reaches_the_motion_law():
    doc = tomllib.loads(WALL_SCENE)
    assert parse_scene(doc).motion_laws()[0].ramp == 0.0  # default: no ramp
    doc["bodies"][0]["motion"]["ramp_ms"] = 40.0
    law = parse_scene(doc).motion_laws()[0]
    assert law.ramp == 40.0
    assert law.velocity([[0.0, 0.0]], 0.0).tolist() == [[0.0, 0.0]]


@pytest.mark.parametrize("value", [-1.0, math.inf, math.nan])
def test_motion_ramp_ms_must_be_finite_and_non_negative(value):
    doc = tomllib.loads(WALL_SCENE)
    doc["bodies"][0]["motion"]["ramp_ms"] = value
    with pytest.raises(UserError, match=r"bodies\[0\]\.motion\.ramp_ms = .*: a finite number >= 0"):
        parse_scene(doc)
