"""Tests of vibro_openmm.report: plots of a small synthetic run show the part; summary; the HTML
page; CLI."""

import argparse
import base64
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib.image import imread

from vibro_openmm import report
from vibro_openmm.contact import MATERIALS
from vibro_openmm.events import EVENT_DTYPE
from vibro_openmm.results import from_statistics, write_results
from vibro_openmm.technology import models
from vibro_openmm.technology.fields import FieldAverager
from vibro_openmm.technology.segments import SegmentTable
from vibro_openmm.technology.stats import SegmentStatistics

SCENE = """[scene]
name = "synthetic"
[[bodies]]
name = "box"
role = "container"
[[bodies]]
name = "rib"
role = "part"
"""


#: Confirmed problem areas from this many impacts: the sparsely hit bottom has both kinds
#: (segments never hit, and one hit once, whose coverage extrapolates to about 0.7).
MIN_IMPACTS = 1


def _run_file(path, z, seed):
    """A container square (body 0) around a circular part (body 1) with top-heavy impacts."""
    rng = np.random.default_rng(seed)
    side = np.linspace(-20, 20, 14)[:-1] + 20 / 13
    box = np.concatenate([np.column_stack([side, np.full(13, -20)]),
                          np.column_stack([np.full(13, 20), side]),
                          np.column_stack([-side, np.full(13, 20)]),
                          np.column_stack([np.full(13, -20), -side])])
    box_n = np.repeat([[0, 1], [-1, 0], [0, -1], [1, 0]], 13, axis=0).astype(float)
    m = 40
    theta = 2 * np.pi * (np.arange(m) + 0.5) / m
    part = 8 * np.column_stack([np.cos(theta), np.sin(theta)])
    n_box = len(box)
    seg = SegmentTable(np.arange(n_box + m), np.r_[np.zeros(n_box), np.ones(m)],
                       np.r_[box, part], np.r_[box_n, part / 8], np.r_[np.arange(n_box) * 40 / 13,
                                                                       8 * theta],
                       np.r_[np.full(n_box, 40 / 13), np.full(m, 2 * np.pi * 8 / m)])
    n = 4000
    ev = np.zeros(n, EVENT_DTYPE)
    w = np.r_[np.full(n_box, 0.2), 1 + np.sin(theta) + 0.1 * z]   # few impacts at the bottom
    ev["segment"] = rng.choice(n_box + m, n, p=w / w.sum())
    ev["t_start"] = np.sort(rng.uniform(0, 100, n))
    ev["v_n"] = rng.uniform(0.1, 1.0, n)
    ev["v_t"] = rng.normal(0, 0.2, n)
    ev["f_max"] = 200 * ev["v_n"] ** 1.2
    ev["duration"] = 1e-2
    ev["w_n"] = 0.3 * 0.5 * 0.11 * ev["v_n"] ** 2
    ev["w_t"] = 1e-4
    st = SegmentStatistics(seg, 0.11, 1.5, series_dt=10.0)
    st.update(ev, t_now=100.0)
    inputs = models.TechnologyInputs(MATERIALS["aluminium_2024"], MATERIALS["steel"], 1.5,
                                     processing_time=6e4, initial_ra=3e-3, target_coverage=0.98,
                                     min_impacts=MIN_IMPACTS)
    tech = models.evaluate(st.segment_table(), st.duration, inputs)
    grid = np.linspace(-20, 20, 21)
    fa = FieldAverager(grid, grid, 3.0)
    for _ in range(3):
        p = rng.uniform(-19, 19, (300, 2))
        p = p[np.hypot(p[:, 0], p[:, 1]) > 9.5]
        fa.add(p, 0.05 * np.column_stack([-p[:, 1], p[:, 0]]) / 20, 0.11, 1.5)
    prov = {"platform": "serial", "precision": "double", "integrator": "abm4_pece", "dt": 1e-4,
            "simulated_time": 100.0, "wall_time": 3.0}
    res = from_statistics(st, SCENE, prov, tech, inputs, fields=fa.result(),
                          section={"origin": np.array([0, 0, z]), "axis_x": np.array([1.0, 0, 0]),
                                   "axis_y": np.array([0, 1.0, 0])})
    write_results(path, res)
    return tech


def _check_png(path, size):
    img = imread(path)
    assert img.shape[1::-1] == size, path
    rgb = img[..., :3]
    nonwhite = (rgb.min(axis=-1) < 0.95).mean()
    assert nonwhite > 0.02, (path, nonwhite)
    return rgb


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    paths, techs = [], []
    for k, z in enumerate((0.0, 5.0, 10.0)):
        paths.append(d / f"section{k}.h5")
        techs.append(_run_file(paths[-1], z, k))
    return paths, techs


def test_single_file_report(files, tmp_path):
    paths, techs = files
    written = report.make_report(paths[:1], tmp_path)
    names = {p.name for p in written}
    for c in ("coverage", "ra", "residual_stress", "rate_density"):
        assert f"section_{c}.png" in names and f"arc_{c}.png" in names
    assert {"circulation.png", "histograms.png", "rates.png", "summary.md"} <= names
    for p in written:
        if p.suffix == ".png":
            size = {"histograms.png": (1200, 700)}.get(p.name)
            size = size or ((700, 600) if p.name.startswith(("section", "circ")) else (800, 400))
            _check_png(p, size)
    # the part's contour is drawn in colour (saturated pixels left of the colour bar)
    rgb = _check_png(tmp_path / "section_coverage.png", (700, 600))
    sat = rgb.max(axis=-1) - rgb.min(axis=-1)
    assert (sat[:, :420] > 0.3).sum() > 300
    text = (tmp_path / "summary.md").read_text()
    assert "extrapolated" in text and "Problem areas" in text
    res = report.read_results(paths[0])
    probs = report.problem_areas(res)
    unconfirmed = report.problem_areas(res, confirmed=False)
    assert probs and unconfirmed and all(p["body"] == 1 for p in probs + unconfirmed)
    # confirmed: below the target coverage on at least min_impacts impacts
    count = res.segments["count"][-40:]
    low = techs[0]["coverage"][-40:] < 0.98
    assert report.min_impacts(res) == MIN_IMPACTS
    assert [p["segment"] for p in probs] == \
        list(res.segments["segment"][-40:][low & (count >= MIN_IMPACTS)])
    assert [p["segment"] for p in unconfirmed] == \
        list(res.segments["segment"][-40:][low & (count < MIN_IMPACTS)])
    assert f"| {probs[0]['segment']} | 1 |" in text
    assert (f"{len(unconfirmed)} more part segments miss a target on fewer than {MIN_IMPACTS} "
            "impacts") in text
    assert all(p["y"] < 0 for p in probs)          # the sparsely hit bottom of the part


def test_three_sections_3d_and_cli(files, tmp_path):
    paths, _ = files
    parser = argparse.ArgumentParser()
    report.register(parser.add_subparsers())
    args = parser.parse_args(["report", *map(str, paths), "--out", str(tmp_path)])
    assert args.func(args) == 0
    for c in ("coverage", "ra"):
        _check_png(tmp_path / f"surface_{c}.png", (800, 700))
    assert (tmp_path / "section0_section_ra.png").exists()


def test_plots_name_the_bodies_as_the_scene_does():
    from types import SimpleNamespace
    from vibro_openmm.report import body_name
    res = SimpleNamespace(scene_toml='[[bodies]]\nname = "trough"\n[[bodies]]\nrole = "part"\n')
    assert [body_name(res, b) for b in (0, 1, 2)] == ["trough", "body 1", "body 2"]


class _Page(HTMLParser):
    """The headings, paragraphs, list items, tables (rows of cell texts) and images of a page, and
    every address it refers to."""

    def __init__(self):
        super().__init__()
        self.blocks, self.tables, self.images, self.refs = [], [], [], []
        self._text = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.refs += [attrs[k] for k in ("src", "href") if k in attrs]
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("h1", "h2", "p", "li", "td", "th"):
            self._text = []
        elif tag == "img":
            self.images.append((attrs["alt"], attrs["src"]))

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append("".join(self._text))
        elif tag in ("h1", "h2", "p", "li"):
            self.blocks.append("".join(self._text))
        if tag in ("h1", "h2", "p", "li", "td", "th"):
            self._text = None

    def handle_data(self, data):
        if self._text is not None:
            self._text.append(data)


def _markdown(text):
    """Text blocks (markup removed), tables and linked file names of summary.md."""
    blocks, tables, links = [], [], []
    previous = ""
    for line in text.splitlines():
        if line.startswith("|"):
            if not previous.startswith("|"):
                tables.append([])
            if not line.startswith("| ---"):
                tables[-1].append([c.strip() for c in line.strip().strip("|").split(" | ")])
        elif line.startswith("- ["):
            links.append(line[3:line.index("]")])
        elif line:
            blocks.append(line.lstrip("#- ").replace("`", "").replace("**", ""))
        previous = line
    return blocks, tables, links


def test_report_html_holds_the_summary_and_every_plot(files, tmp_path):
    paths, _ = files
    written = report.make_report(paths[:1], tmp_path)
    assert tmp_path / "report.html" in written
    page = _Page()
    page.feed((tmp_path / "report.html").read_text(encoding="utf-8"))
    page.close()
    blocks, tables, links = _markdown((tmp_path / "summary.md").read_text())
    assert len(tables) >= 4 and any(len(t) > 2 for t in tables)      # the problem areas too
    assert page.tables == tables
    assert page.blocks == blocks and "Problem areas" in page.blocks
    assert any(">=" in b for b in page.blocks)          # escaped in the page, read back as text
    # every plot of summary.md, embedded: the data URI holds the PNG file's bytes
    assert [alt for alt, _ in page.images] == links
    assert len(links) == sum(p.suffix == ".png" for p in written)
    for alt, src in page.images:
        head, data = src.split(",", 1)
        assert head == "data:image/png;base64"
        assert base64.b64decode(data) == (tmp_path / alt).read_bytes()
    assert all(ref.startswith("data:") for ref in page.refs)        # no server, no other file


def test_a_section_maps_colour_scale_ignores_one_outlier():
    """The colour scale runs between the 1st and 99th percentiles: one segment 100 times faster
    than the rest leaves the others spread over the scale, and the bar says so."""
    from vibro_openmm.report import colour_norm
    values = np.concatenate([np.linspace(0.1, 0.2, 199), [20.0], [np.nan]])
    norm, note = colour_norm(values)
    assert norm.vmax < 0.25 and norm.vmin == pytest.approx(np.percentile(values[:-1], 1.0))
    assert "percentile" in note
    norm, note = colour_norm(np.linspace(0.1, 0.2, 50))
    assert (norm.vmin, norm.vmax) == pytest.approx((0.101, 0.199)) and "percentile" in note
    assert colour_norm([np.nan])[1] == ""


def test_arc_plots_draw_one_line_per_contour():
    """A body of two contours (an outer one and a hole) gives two runs, each in order of s: the
    hole is not joined into the outer contour."""
    from vibro_openmm.report import contour_runs
    seg = {"body": np.array([0, 0, 0, 0, 1, 0]), "contour": np.array([0, 1, 0, 1, 0, 0]),
           "s": np.array([3.0, 2.0, 1.0, 0.5, 9.0, 2.0])}
    runs = contour_runs(seg, 0)
    assert [r.tolist() for r in runs] == [[2, 5, 0], [3, 1]]


@pytest.mark.parametrize("command", ["report", "animate", "export", "run", "demo", "validate",
                                     "study", "inspect"])
def test_help_texts_are_plain_text(command, capsys):
    """No reStructuredText markup (double back-quotes, :func: roles) in a subcommand's help."""
    from vibro_openmm.cli import main
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "usage:" in text and "``" not in text and ":func:" not in text


def test_a_study_comparison_says_no_data_where_a_regime_has_none(tmp_path):
    """Regimes without a value (NaN) get a "no data" label instead of an empty panel."""
    from vibro_openmm.study.summary import COMPARED, plot_comparison
    import matplotlib.figure
    comparison = {"regime": ["a", "b"], **{col: [1.0, np.nan] for col, *_ in COMPARED}}
    texts = []
    original = matplotlib.axes.Axes.text

    def spy(self, x, y, s, *args, **kwargs):
        texts.append(s)
        return original(self, x, y, s, *args, **kwargs)
    matplotlib.axes.Axes.text = spy
    try:
        plot_comparison(comparison, tmp_path / "comparison.png")
    finally:
        matplotlib.axes.Axes.text = original
    assert texts.count("no data") == len(COMPARED) and (tmp_path / "comparison.png").is_file()
