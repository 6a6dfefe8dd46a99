"""One palette: a class has the same colour in the labelled PLY, its PNG and its HTML page."""

import json
import re

import numpy as np
import pytest

from sklearn_scenecrf import Scene
from sklearn_scenecrf.plotting import class_palette, plot_labelled_scene, view_scene
from sklearn_scenecrf.pointcloud import (
    UNLABELLED_COLOR,
    class_colors,
    read_scene,
    write_labelled_scene,
    write_scene,
)

pytest.importorskip("plotly")

# the model's classes (sorted, as classes_ is), and a scan whose own class list runs the
# other way and holds a class the model does not know: the setting of `scenecrf label`
MODEL_CLASSES = ["chair", "floor", "monitor", "table", "wall"]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture
def labelled(tmp_path):
    rng = np.random.default_rng(0)
    n = 1500
    truth = rng.choice(["wall", "floor", "table", "sofa", ""], n)
    scan = Scene(rng.random((n, 3)) * [4, 3, 2], labels=truth, segments=rng.integers(0, 30, n),
                 metadata={"classes": ["wall", "table", "sofa", "floor"]})
    write_scene(scan, tmp_path / "scan.ply")
    scan = read_scene(tmp_path / "scan.ply")
    assert scan.metadata["classes"] == ["wall", "table", "sofa", "floor"]
    pred = rng.choice(["wall", "floor", "table", "chair", ""], n)
    return scan, pred


def ply_colours(path, labels):
    """The colour of each class in a labelled file read back (one colour a class)."""
    cloud = read_scene(path)
    out = {}
    for c in np.unique(labels):
        rows = cloud.colors[labels == c]
        assert np.ptp(rows, axis=0).max() == 0, c  # every point of the class alike
        out[str(c)] = tuple(rows[0])
    return out


def png_colours(fig):
    legend = {t.get_text(): tuple(h.get_facecolor()[:3]) for t, h in
              zip(fig.legends[0].get_texts(), fig.legends[0].legend_handles)}
    return legend


def html_colours(path):
    """The colour of each trace of a page, by name (one colour a name in all its scenes)."""
    text = path.read_text(encoding="utf-8")
    pos = text.index(",", text.index("Plotly.newPlot(")) + 1  # past the div id
    data, _ = json.JSONDecoder().raw_decode(text[pos:].lstrip())
    out = {}
    for t in data:
        rgb = tuple(map(int, re.fullmatch(r"rgb\((\d+),(\d+),(\d+)\)",
                                          t["marker"]["color"]).groups()))
        assert out.setdefault(t["name"], rgb) == rgb, t["name"]
    return out


def to255(rgb):
    return tuple(int(round(255 * v)) for v in rgb)


def test_the_label_command_setting_colours_a_class_alike_everywhere(tmp_path, labelled):
    scan, pred = labelled
    # what `scenecrf label` writes: the PLY and the PNG with the model's classes
    write_labelled_scene(scan, tmp_path / "out.ply", pred, classes=MODEL_CLASSES)
    fig = plot_labelled_scene(scan, pred, classes=MODEL_CLASSES, path=tmp_path / "out.png")
    # and `scenecrf view out.ply --truth scan.ply`: the class list the PLY holds
    page = view_scene(read_scene(tmp_path / "out.ply"), tmp_path / "out.html",
                      true_labels=scan.labels)

    ply = ply_colours(tmp_path / "out.ply", pred)
    png = png_colours(fig)
    html = html_colours(page)
    assert ply[""] == UNLABELLED_COLOR
    for c in ("wall", "floor", "table", "chair"):
        # class k of the model's classes: colour k, in the file, the picture and the page
        assert ply[c] == tuple(class_colors(MODEL_CLASSES)[MODEL_CLASSES.index(c)])
        assert png[c] == ply[c]
        assert html[c] == to255(ply[c])
    # the truth's class the model does not know follows the model's classes in both
    assert png["sofa"] == tuple(class_colors(6)[5]) and html["sofa"] == to255(png["sofa"])
    assert png["no segment / unlabelled"] == UNLABELLED_COLOR
    assert html["unlabelled"] == to255(UNLABELLED_COLOR)
    # the points drawn in the prediction panel have their class's colour (matplotlib
    # sorts them by depth when it draws: compare the colours with their counts)
    drawn = fig.axes[1].collections[0].get_facecolors()[:, :3]
    want = np.array([ply[c] for c in pred])
    for got, expected in zip(np.unique(drawn, axis=0, return_counts=True),
                             np.unique(want, axis=0, return_counts=True)):
        np.testing.assert_array_equal(got, expected)
    # the legend names the classes shown, in colour order, the model's first
    assert list(png) == ["chair", "floor", "table", "wall", "sofa", "no segment / unlabelled"]


def test_the_defaults_follow_the_file(tmp_path, labelled):
    scan, _ = labelled
    # no class list anywhere: the file's own (wall, table, sofa, floor) rules all three
    write_labelled_scene(scan, tmp_path / "truth.ply")
    back = read_scene(tmp_path / "truth.ply")
    fig = plot_labelled_scene(back)
    page = view_scene(back, tmp_path / "truth.html")
    ply = ply_colours(tmp_path / "truth.ply", scan.labels)
    png, html = png_colours(fig), html_colours(page)
    for k, c in enumerate(["wall", "table", "sofa", "floor"]):
        assert ply[c] == tuple(class_colors(4)[k]) == png[c]
        assert html[c] == to255(ply[c])


def test_class_palette_rule():
    palette = class_palette(np.array(["b", "", "z", "a"]), ["c"], classes=["z", "c"])
    assert list(palette) == ["z", "c", "a", "b"]
    assert [palette[c] for c in palette] == [tuple(v) for v in class_colors(4)]
    # integer labels: label k is colour k without a class list, its position with one
    assert class_palette(np.array([4, -1, 1]))[4] == tuple(class_colors(5)[4])
    assert list(class_palette(np.array([4, 1]), classes=[4, 9])) == [4, 9, 1]
    # integer labels among string classes are compared as strings; -1 stays unlabelled
    assert list(class_palette(np.array([2, -1]), classes=["wall"])) == ["wall", "2"]
    assert class_palette() == {}
    with pytest.raises(ValueError, match="1-D"):
        class_palette(np.zeros((2, 2), int))
    with pytest.raises(TypeError, match="ints or strings"):
        class_palette(np.array([True, False]))


def test_other_viewers_read_the_class_colours(tmp_path, labelled):
    """Open3D (as MeshLab and CloudCompare) reads the labelled PLY in the palette's colours."""
    o3d = pytest.importorskip("open3d")
    scan, pred = labelled
    for name in ("out.ply", "out.pcd"):
        write_labelled_scene(scan, tmp_path / name, pred, classes=MODEL_CLASSES)
        cloud = o3d.io.read_point_cloud(str(tmp_path / name))
        palette = class_palette(classes=MODEL_CLASSES)
        want = [palette.get(c, UNLABELLED_COLOR) for c in pred]
        np.testing.assert_allclose(np.asarray(cloud.colors), want, atol=0.5 / 255, err_msg=name)
