"""``vibro-openmm inspect``: counts, gaps and estimates against what the section holds."""

import json

import numpy as np
import pytest

from vibro_openmm import contact
from vibro_openmm.cli import main

from test_job import BOX


def test_inspect_reports_counts_gap_time_step_and_picture(tmp_path, capsys):
    path = tmp_path / "box.toml"
    path.write_text(BOX)
    png = tmp_path / "scene.png"
    assert main(["inspect", str(path), "--json", "--picture", str(png)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["media"]["count"] == 40
    assert info["boundary_pseudo_particles"] == sum(b["segments"] + b["corners"]
                                                    for b in info["bodies"])
    assert [b["name"] for b in info["bodies"]] == ["box", "part"]
    # the arcs follow the scene's radii, drawn as chords: the box's 5 mm corners (concave), the
    # part's 0.5 mm edges (convex); no sharp corner
    box, part = info["bodies"]
    assert box["curvature_per_mm"][1] == pytest.approx(1 / 5.0, rel=0.25)
    assert part["curvature_per_mm"][0] == pytest.approx(-1 / 0.5, rel=0.25)
    assert box["corners"] == part["corners"] == 0
    # the grid placement keeps a gap of 0.1 diameter between balls (half of it to the walls)
    assert 0.0 < info["smallest_gap_mm"] <= 0.4 + 1e-9
    assert info["time_step_over_contact_time"] == pytest.approx(contact.DEFAULT_DT_FRACTION)
    assert any("DEMContactForce" in part for part in info["model_parts"])
    from matplotlib.image import imread
    image = imread(png)
    assert image.shape[0] > 300 and np.std(image[..., :3]) > 0.05
