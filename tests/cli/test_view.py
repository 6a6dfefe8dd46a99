"""``scenecrf view``: a labelled scan to one HTML page, end to end through ``cli.main``."""

import base64
import json
import os
import re

import numpy as np
import pytest

from sklearn_scenecrf import Scene
from sklearn_scenecrf.cli import main
from sklearn_scenecrf.pointcloud import read_scene, write_labelled_scene, write_scene

pytest.importorskip("plotly")

MODEL_CLASSES = ["chair", "floor", "table", "wall"]


def call(capsys, *args):
    """``main`` in this process; argparse's exits are returned as codes too."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err, *words):
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("scenecrf view: error: "), lines[0]
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]


def traces(page):
    """The page's traces: name, scene, number of points, colour."""
    text = page.read_text(encoding="utf-8")
    pos = text.index(",", text.index("Plotly.newPlot(")) + 1
    data, _ = json.JSONDecoder().raw_decode(text[pos:].lstrip())
    out = []
    for t in data:
        x = t["x"]
        n = len(base64.b64decode(x["bdata"])) // np.dtype(x["dtype"]).itemsize \
            if isinstance(x, dict) else len(x)
        out.append((t["name"], t.get("scene", "scene"), n, t["marker"]["color"]))
    return out


@pytest.fixture
def files(tmp_path):
    """A labelled scan (as `scenecrf label` writes it) and the scan it was labelled from."""
    rng = np.random.default_rng(0)
    n = 1200
    truth = rng.choice(["wall", "floor", "table", ""], n)
    scan = Scene(rng.random((n, 3)) * [4, 3, 2], labels=truth, segments=rng.integers(-1, 25, n))
    write_scene(scan, tmp_path / "scan.ply")
    pred = rng.choice(MODEL_CLASSES, n)
    write_labelled_scene(scan, tmp_path / "scan_labelled.ply", pred, classes=MODEL_CLASSES)
    return tmp_path / "scan_labelled.ply", tmp_path / "scan.ply", pred, truth


def test_view_writes_a_page_beside_its_input(capsys, files):
    labelled, _, pred, _ = files
    code, out, err = call(capsys, "view", labelled)
    assert code == 0, err
    page = labelled.with_suffix(".html")
    assert out.strip() == f"wrote {page}: 1200 of 1200 points, by their labels"
    got = traces(page)
    # one trace a class, in the model's class order (the file's), with its points
    assert [(name, n) for name, _, n, _ in got] == [(c, int(np.sum(pred == c)))
                                                  for c in MODEL_CLASSES]
    assert {s for _, s, _, _ in got} == {"scene"}
    text = page.read_text(encoding="utf-8")
    assert "<title>scan_labelled.ply</title>" in text
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)


def test_view_with_the_truth_file(capsys, files, tmp_path):
    labelled, scan, pred, truth = files
    page = tmp_path / "both.html"
    code, out, err = call(capsys, "view", labelled, "--truth", scan, "-o", page,
                          "--max-points", 500, "--title", "office 3")
    assert code == 0, err
    assert out.strip() == f"wrote {page}: 500 of 1200 points, by their labels beside the " \
                          f"truth of {scan}"
    got = traces(page)
    left = [t for t in got if t[1] == "scene"]
    right = [t for t in got if t[1] == "scene2"]
    assert [t[0] for t in left] == ["floor", "table", "wall", "unlabelled"]
    assert [t[0] for t in right] == MODEL_CLASSES
    assert sum(t[2] for t in left) == sum(t[2] for t in right) == 500
    colour = {name: c for name, _, _, c in right}
    assert all(colour[name] == c for name, _, _, c in left if name in colour)
    assert "<title>office 3</title>" in page.read_text(encoding="utf-8")


def test_view_with_a_truth_field_and_a_pcd(capsys, tmp_path):
    rng = np.random.default_rng(1)
    n = 300
    field = rng.choice([0, 3, 7], n)  # Cornell's 'label' convention: 0 is unlabelled
    scene = Scene(rng.random((n, 3)), labels=rng.choice(["a", "b"], n),
                  metadata={"extra_fields": {"label": field}})
    write_labelled_scene(scene, tmp_path / "s.pcd")
    assert "label" in read_scene(tmp_path / "s.pcd").metadata["extra_fields"]
    code, out, err = call(capsys, "view", tmp_path / "s.pcd", "--truth", "label", "-q")
    assert code == 0 and out == "", err
    got = traces(tmp_path / "s.html")
    left = {name: k for name, s, k, _ in got if s == "scene"}
    assert left == {"3": int(np.sum(field == 3)), "7": int(np.sum(field == 7)),
                    "unlabelled": int(np.sum(field == 0))}


def test_view_a_scan_without_labels(capsys, tmp_path):
    rng = np.random.default_rng(0)
    write_scene(Scene(rng.random((100, 3)), colors=rng.random((100, 3))), tmp_path / "raw.ply")
    code, out, err = call(capsys, "view", tmp_path / "raw.ply")
    assert code == 0, err
    assert "by their colours" in out
    assert [t[0] for t in traces(tmp_path / "raw.html")] == ["points"]


def test_refusals_are_one_line_and_exit_2(capsys, files, tmp_path):
    labelled, scan, _, _ = files
    before = {p: p.read_bytes() for p in (labelled, scan)}
    os.link(labelled, tmp_path / "hard.html")
    (tmp_path / "link.html").symlink_to(scan)
    cases = [
        (["-o", labelled], ["refusing to write the page", "over the labelled scan"]),
        (["-o", tmp_path / "hard.html"], ["refusing", "labelled scan"]),
        (["--truth", scan, "-o", tmp_path / "link.html"], ["refusing", "over the truth scan"]),
        (["-o", tmp_path / "page.png"], ["must end in .html or .htm"]),
        (["-o", tmp_path / "missing" / "p.html"], ["directory", "missing", "does not exist"]),
        (["-o", tmp_path], ["is a directory"]),
        (["--truth", tmp_path / "nope.ply"], ["no such truth scan"]),
        (["--truth", "nofield"], ["--truth nofield: no such file, nor a field"]),
    ]
    for extra, words in cases:
        code, out, err = call(capsys, "view", labelled, *extra)
        assert code == 2, (extra, err)
        one_error_line(err, *words)
    assert {p: p.read_bytes() for p in before} == before  # the inputs are untouched
    assert not labelled.with_suffix(".html").exists()


def test_bad_inputs_are_one_line_and_exit_2(capsys, files, tmp_path):
    labelled, scan, _, _ = files
    rng = np.random.default_rng(5)
    write_scene(Scene(rng.random((10, 3)), labels=["a"] * 10), tmp_path / "small.ply")
    moved = read_scene(scan)
    write_scene(moved.replace(points=moved.points + 0.5), tmp_path / "moved.ply")
    write_scene(Scene(moved.points), tmp_path / "nolabels.ply")
    (tmp_path / "bad.ply").write_text("not a point cloud\n")
    cases = [
        ([tmp_path / "nope.ply"], ["no such labelled scan"]),
        ([tmp_path / "bad.ply"], ["cannot read the labelled scan"]),
        ([labelled, "--truth", tmp_path / "small.ply"], ["has 10 points but", "has 1200"]),
        ([labelled, "--truth", tmp_path / "moved.ply"], ["holds other points than"]),
        ([labelled, "--truth", tmp_path / "nolabels.ply"], ["has no per-point labels"]),
        ([tmp_path / "nolabels.ply", "--truth", scan], ["has no labels to draw beside"]),
    ]
    for args, words in cases:
        code, out, err = call(capsys, "view", *args)
        assert code == 2, (args, err)
        one_error_line(err, *words)


@pytest.mark.parametrize("option", [["--max-points", "0"], ["--point-size", "-1"],
                                    ["--random-state", "x"]])
def test_bad_options_are_argument_errors(capsys, files, option):
    code, _, err = call(capsys, "view", files[0], *option)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("scenecrf view: error: "), err


def test_the_parser_does_not_import_plotly(tmp_path, python_code):
    code = ("import sys\n"
            "from sklearn_scenecrf.cli import build_parser\n"
            "args = build_parser().parse_args(['view', 'x.ply'])\n"
            "print(args.command, 'plotly' in sys.modules)\n")
    res = python_code(code, tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["view", "False"]


# -- `scenecrf label` then `scenecrf view`: one colour a class in the PLY, PNG and HTML
@pytest.fixture(scope="module")
def model_and_scan(tmp_path_factory, small_office_model):
    model, scenes = small_office_model
    folder = tmp_path_factory.mktemp("label_view")
    test = scenes[2].replace(images=None, pixels=None, cameras=None, intrinsics=None)
    # the scan's own class list runs the other way from the model's (sorted) classes
    order = sorted(set(test.labels.tolist()) - {""}, reverse=True)
    write_scene(test.replace(metadata={"classes": order}), folder / "scan.ply")
    return model, folder / "scan.ply"


def test_label_then_view_colour_a_class_alike(capsys, tmp_path, model_and_scan, monkeypatch):
    import sklearn_scenecrf.plotting as plotting

    model, scan = model_and_scan
    figures = []
    draw = plotting.plot_labelled_scene
    monkeypatch.setattr(plotting, "plot_labelled_scene",
                        lambda *a, **k: figures.append(draw(*a, **k)) or figures[-1])
    code, _, err = call(capsys, "label", model, scan, "--out-dir", tmp_path, "-q")
    assert code == 0, err
    ply = tmp_path / "scan_labelled.ply"
    code, _, err = call(capsys, "view", ply, "--truth", scan)
    assert code == 0, err
    cloud = read_scene(ply)
    ply_rgb = {}
    for c in np.unique(cloud.labels):
        rows = cloud.colors[cloud.labels == c]
        assert np.ptp(rows, axis=0).max() == 0
        ply_rgb[str(c)] = tuple(int(round(255 * v)) for v in rows[0])
    legend = figures[0].legends[0]
    png_rgb = {t.get_text(): tuple(int(round(255 * v)) for v in h.get_facecolor()[:3])
               for t, h in zip(legend.get_texts(), legend.legend_handles)}
    html_rgb = {}
    for name, _, _, colour in traces(ply.with_suffix(".html")):
        rgb = tuple(int(v) for v in re.findall(r"\d+", colour))
        assert html_rgb.setdefault(name, rgb) == rgb
    predicted = [c for c in ply_rgb if c != ""]
    assert len(predicted) >= 2
    for c in predicted:
        assert png_rgb[c] == ply_rgb[c] == html_rgb[c], c
    # the truth's classes have one colour in the picture and the page as well
    for c in set(png_rgb) & set(html_rgb):
        assert png_rgb[c] == html_rgb[c], c
