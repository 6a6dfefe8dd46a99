"""The HTML viewer: one self-contained page, one trace a class, truth beside prediction."""

import base64
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from sklearn_scenecrf import Scene
from sklearn_scenecrf.plotting import class_palette, view_scene
from sklearn_scenecrf.plotting._viewer import _LINK_CAMERAS
from sklearn_scenecrf.pointcloud import UNLABELLED_COLOR

pytest.importorskip("plotly")

CLASSES = ["wall", "floor", "table", "chair"]


def read_page(path):
    """The traces and layout of a page as the browser gets them (typed arrays decoded)."""
    text = path.read_text(encoding="utf-8")
    start = text.index("Plotly.newPlot(")
    decoder = json.JSONDecoder()
    pos = text.index(",", start) + 1  # past the div id
    data, end = decoder.raw_decode(text[pos:].lstrip())
    pos = pos + (len(text[pos:]) - len(text[pos:].lstrip())) + end
    pos = text.index(",", pos) + 1
    layout, _ = decoder.raw_decode(text[pos:].lstrip())

    def decode(v):
        if isinstance(v, dict) and set(v) == {"dtype", "bdata"}:
            return np.frombuffer(base64.b64decode(v["bdata"]), dtype=v["dtype"])
        if isinstance(v, dict):
            return {k: decode(x) for k, x in v.items()}
        if isinstance(v, list):
            return [decode(x) for x in v]
        return v

    return decode(data), layout, text


def rgb255(color):
    return tuple(int(round(255 * c)) for c in color)


def trace_rgb(trace):
    return tuple(int(v) for v in re.fullmatch(r"rgb\((\d+),(\d+),(\d+)\)",
                                              trace["marker"]["color"]).groups())


@pytest.fixture
def scene():
    rng = np.random.default_rng(1)
    n = 3000
    truth = rng.choice(CLASSES[:3] + [""], n, p=[0.4, 0.3, 0.2, 0.1])
    return Scene(rng.random((n, 3)) * [5.0, 4.0, 2.5], labels=truth,
                 segments=rng.integers(-1, 40, n), name="office_007")


@pytest.fixture
def predicted(scene):
    rng = np.random.default_rng(2)
    return rng.choice(CLASSES, scene.n_points)


def test_the_page_is_written_and_self_contained(tmp_path, scene, predicted):
    import plotly.offline

    out = view_scene(scene, tmp_path / "scene.html", labels=predicted)
    assert out == tmp_path / "scene.html"
    data, layout, text = read_page(out)
    # the plotly.js bundle is in the page, and nothing is fetched from elsewhere
    assert f"plotly.js v{plotly.offline.get_plotlyjs_version()}" in text
    assert len(text) > 3_000_000
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?:", text, re.I)
    assert "<title>office_007</title>" in text
    assert layout["title"]["text"] == "office_007"
    assert all(t["type"] == "scatter3d" for t in data)


def test_one_trace_a_class_with_its_points(tmp_path, scene, predicted):
    data, layout, _ = read_page(view_scene(scene, tmp_path / "p.html", labels=predicted,
                                           classes=CLASSES))
    # every class in the legend, in the colour order of the class list; no unlabelled trace
    assert [t["name"] for t in data] == CLASSES
    assert all(t["showlegend"] for t in data)
    for t in data:
        rows = predicted == t["name"]
        assert len(t["x"]) == rows.sum() > 0
        # the trace's points are the class's points, with their segments to hover
        np.testing.assert_allclose(np.sort(t["x"]), np.sort(scene.points[rows, 0]), atol=1e-6)
        np.testing.assert_array_equal(np.sort(t["customdata"]), np.sort(scene.segments[rows]))
        assert "segment %{customdata}" in t["hovertemplate"]
        assert trace_rgb(t) == rgb255(class_palette(classes=CLASSES)[t["name"]])
    assert layout["scene"]["aspectmode"] == "manual"
    ratio = layout["scene"]["aspectratio"]
    np.testing.assert_allclose([ratio["x"], ratio["y"], ratio["z"]],
                               np.ptp(scene.points, axis=0) / np.ptp(scene.points, axis=0).max())
    assert "scene2" not in layout


def test_truth_beside_prediction_in_two_linked_scenes(tmp_path, scene, predicted):
    data, layout, text = read_page(view_scene(scene, tmp_path / "p.html", labels=predicted,
                                              true_labels=scene.labels, classes=CLASSES))
    assert "scene" in layout and "scene2" in layout and "scene3" not in layout
    truth = [t for t in data if t.get("scene", "scene") == "scene"]
    pred = [t for t in data if t.get("scene") == "scene2"]
    assert [t["name"] for t in truth] == ["wall", "floor", "table", "unlabelled"]
    assert [t["name"] for t in pred] == CLASSES
    assert sum(len(t["x"]) for t in truth) == sum(len(t["x"]) for t in pred) == scene.n_points
    unl = truth[-1]
    assert len(unl["x"]) == np.sum(scene.labels == "") and trace_rgb(unl) == rgb255(
        UNLABELLED_COLOR)
    # a class is one legend entry, toggling it in both scenes, with one colour in both
    shown = [t["name"] for t in data if t["showlegend"]]
    assert sorted(shown) == sorted(CLASSES + ["unlabelled"])
    for t in pred:
        twin = [u for u in truth if u["name"] == t["name"]]
        assert all(u["legendgroup"] == t["legendgroup"] and trace_rgb(u) == trace_rgb(t)
                   for u in twin)
    assert [a["text"] for a in layout["annotations"]] == ["<b>ground truth</b>",
                                                         "<b>prediction</b>"]
    assert layout["scene"]["camera"] == layout["scene2"]["camera"]
    assert "copyCamera" in text and "scene2.camera" in text


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_the_cameras_follow_each_other_without_echo(tmp_path):
    # the page's script on a stand-in for plotly: a move of scene 1 is copied to scene 2
    # (twice, in order), and the copies' own relayout events are not copied back
    harness = """
var handlers = {}, calls = [];
var gd = {on: function (name, f) { handlers[name] = f; }};
var document = {getElementById: function () { return gd; }};
var Plotly = {relayout: function (g, update) {
  calls.push(update); handlers['plotly_relayout'](update); return Promise.resolve(); }};
""" + _LINK_CAMERAS.replace("{plot_id}", "x") + """
handlers['plotly_relayouting']({'scene.camera': {eye: {x: 1, y: 2, z: 3}}});
handlers['plotly_relayouting']({'scene.camera': {eye: {x: 4, y: 5, z: 6}}});
handlers['plotly_relayout']({'xaxis.range': [0, 1]});
setTimeout(function () {
  handlers['plotly_relayout']({'scene2.camera': {eye: {x: 7, y: 8, z: 9}}});
  setTimeout(function () { console.log(JSON.stringify(calls)); }, 20);
}, 20);
"""
    script = tmp_path / "link.js"
    script.write_text(harness)
    done = subprocess.run(["node", str(script)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == [
        {"scene2.camera": {"eye": {"x": 1, "y": 2, "z": 3}}},
        {"scene2.camera": {"eye": {"x": 4, "y": 5, "z": 6}}},
        {"scene.camera": {"eye": {"x": 7, "y": 8, "z": 9}}}]


def test_subsampling_is_capped_shared_and_seeded(scene, predicted):
    def drawn(fig, panel):
        return np.vstack([np.column_stack([t.x, t.y, t.z]) for t in fig.data
                          if (t.scene or "scene") == panel])

    fig = view_scene(scene, labels=predicted, true_labels=scene.labels, max_points=500,
                     random_state=3)
    a, b = drawn(fig, "scene"), drawn(fig, "scene2")
    assert len(a) == len(b) == 500
    # the same points in both scenes, each a point of the scan
    np.testing.assert_array_equal(np.unique(a, axis=0), np.unique(b, axis=0))
    assert np.isin(a[:, 0], scene.points[:, 0].astype(np.float32)).all()
    again = view_scene(scene, labels=predicted, true_labels=scene.labels, max_points=500,
                       random_state=3)
    np.testing.assert_array_equal(drawn(again, "scene"), a)
    other = view_scene(scene, labels=predicted, true_labels=scene.labels, max_points=500,
                       random_state=4)
    assert not np.array_equal(np.unique(drawn(other, "scene"), axis=0), np.unique(a, axis=0))
    assert fig.layout.meta["n_drawn"] == 500 and fig.layout.meta["n_points"] == scene.n_points


def test_default_labels_and_classes_come_from_the_scene(scene):
    fig = view_scene(scene.replace(metadata={"classes": ["table", "wall", "floor"]}))
    # the file's class list is the colour order (as write_labelled_scene's default)
    assert [t.name for t in fig.data] == ["table", "wall", "floor", "unlabelled"]
    palette = class_palette(classes=["table", "wall", "floor"])
    assert [trace_rgb(t.to_plotly_json()) for t in fig.data[:3]] == [
        rgb255(palette[c]) for c in ("table", "wall", "floor")]
    assert fig.layout.title.text == "office_007"


def test_integer_labels_take_their_own_colours():
    from sklearn_scenecrf.pointcloud import class_colors

    rng = np.random.default_rng(0)
    labels = rng.choice([-1, 2, 5], 400)
    fig = view_scene(Scene(rng.random((400, 3)), labels=labels))
    assert [t.name for t in fig.data] == ["2", "5", "unlabelled"]
    assert trace_rgb(fig.data[1].to_plotly_json()) == rgb255(class_colors(6)[5])


def test_a_scan_without_labels_keeps_its_colours():
    rng = np.random.default_rng(0)
    colors = rng.random((50, 3))
    fig = view_scene(Scene(rng.random((50, 3)), colors=colors))
    assert len(fig.data) == 1 and fig.data[0].name == "points"
    assert list(fig.data[0].marker.color) == [
        "rgb({},{},{})".format(*rgb255(c)) for c in colors]
    assert fig.data[0].customdata is None


def test_names_are_escaped_and_cannot_end_the_script(tmp_path):
    rng = np.random.default_rng(0)
    labels = rng.choice(["</script><b>x", "a & b"], 200)
    out = view_scene(Scene(rng.random((200, 3)), labels=labels), tmp_path / "p.html",
                     title="</script>")
    data, _, text = read_page(out)
    assert sorted(t["name"] for t in data) == ["&lt;/script&gt;&lt;b&gt;x", "a &amp; b"]
    assert text.count("</script>") == text.count("<script")


@pytest.mark.parametrize("kwargs, error, match", [
    ({"labels": ["wall"] * 3}, ValueError, "labels has 3 labels for 3000 points"),
    ({"true_labels": ["wall"] * 3}, ValueError, "true_labels has 3 labels for 3000 points"),
    ({"labels": np.zeros((3000, 2), int)}, ValueError, "labels must be a 1-D array"),
    ({"labels": np.full(3000, 0.5)}, ValueError, "labels must be ints or strings"),
    ({"labels": np.full(3000, True)}, TypeError, "labels must be ints or strings"),
    ({"max_points": 0}, ValueError, "max_points must be >= 1"),
    ({"max_points": 2.5}, TypeError, "max_points must be an integer"),
    ({"point_size": -1}, ValueError, "point_size must be >= 0"),
    ({"point_size": 0}, ValueError, "point_size must be > 0"),
    ({"random_state": "seed"}, TypeError, "random_state must be an int"),
    ({"random_state": -1}, ValueError, "random_state must be >= 0"),
    ({"title": 3}, TypeError, "title must be a str"),
    ({"classes": "wall"}, TypeError, "classes must be a sequence"),
    ({"classes": ["wall", "wall"]}, ValueError, r"classes names \['wall'\] more than once"),
])
def test_bad_arguments_are_named(scene, kwargs, error, match):
    with pytest.raises(error, match=match):
        view_scene(scene, **kwargs)


def test_true_labels_need_labels_to_compare_with(scene):
    with pytest.raises(ValueError, match="nothing to compare them with"):
        view_scene(scene.replace(labels=None), true_labels=scene.labels)
    with pytest.raises(TypeError, match="scene must be a Scene"):
        view_scene(scene.points)


def test_bad_paths_are_refused_before_any_work(tmp_path, scene):
    with pytest.raises(FileNotFoundError, match="directory .*missing does not exist"):
        view_scene(scene, tmp_path / "missing" / "p.html")
    with pytest.raises(ValueError, match=r"must end in \.html or \.htm"):
        view_scene(scene, tmp_path / "scan.ply")
    (tmp_path / "d.html").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        view_scene(scene, tmp_path / "d.html")
    with pytest.raises(TypeError, match="path must be a str or path-like"):
        view_scene(scene, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.html"]  # nothing written


def test_page_size_of_a_20k_point_scene(tmp_path):
    """Two scenes of 20 000 points: the data is a small part of the page (float32, base64)."""
    import plotly.offline

    rng = np.random.default_rng(0)
    n = 20_000
    truth = rng.choice(CLASSES, n)
    scene = Scene(rng.random((n, 3)) * 4, labels=truth, segments=rng.integers(0, 200, n))
    out = view_scene(scene, tmp_path / "p.html", labels=rng.choice(CLASSES, n),
                     true_labels=truth)
    bundle = len(plotly.offline.get_plotlyjs())
    data_bytes = out.stat().st_size - bundle
    # 2 scenes x 20 000 points x (3 float32 + 1 int32), base64: ~0.85 MB, plus the layout
    assert 800_000 < data_bytes < 1_100_000, data_bytes


def test_importing_the_package_does_not_import_plotly():
    import os
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = ("import sys\nimport sklearn_scenecrf.plotting as p\n"
            "assert callable(p.view_scene)\nprint('plotly' in sys.modules)\n")
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]
