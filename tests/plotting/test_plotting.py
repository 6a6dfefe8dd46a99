"""Pictures: confusion matrices, objects found, labelled clouds (headless)."""

import numpy as np
import pytest

from sklearn_scenecrf import Scene
from sklearn_scenecrf.plotting._plots import (
    _colours,
    plot_confusion_matrix,
    plot_labelled_scene,
    plot_objects,
)
from sklearn_scenecrf.pointcloud import UNLABELLED_COLOR
from sklearn_scenecrf.search import LocatedObject

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


def per_scene():
    y_true = [np.array(["wall", "floor", "wall", "table"]), np.array(["table", "wall"])]
    y_pred = [np.array(["wall", "wall", "wall", "table"]), np.array(["floor", "wall"])]
    return y_true, y_pred


def test_confusion_matrix_writes_a_png(tmp_path):
    fig = plot_confusion_matrix(*per_scene(), path=tmp_path / "cm.png", title="office")
    data = (tmp_path / "cm.png").read_bytes()
    assert data[:8] == PNG and len(data) > 5_000
    assert fig.axes[0].get_title() == "office"


def test_per_scene_lists_are_flattened():
    y_true, y_pred = per_scene()
    cm = plot_confusion_matrix(y_true, y_pred).confusion_display.confusion_matrix
    # classes sorted: floor, table, wall; rows true, columns predicted
    np.testing.assert_array_equal(cm, [[0, 0, 1], [1, 1, 0], [0, 0, 3]])
    flat = plot_confusion_matrix(np.concatenate(y_true), np.concatenate(y_pred))
    np.testing.assert_array_equal(flat.confusion_display.confusion_matrix, cm)


def test_normalize_and_label_order():
    y_true, y_pred = per_scene()
    fig = plot_confusion_matrix(y_true, y_pred, normalize="true", labels=["wall", "table"])
    cm = fig.confusion_display.confusion_matrix
    # as in sklearn, the table segment predicted floor is left out with the floor class
    np.testing.assert_allclose(cm, [[1.0, 0.0], [0.0, 1.0]])
    ticks = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert ticks == ["wall", "table"]


def test_integer_labels_and_unlabelled_predictions():
    y_true = [np.array([1, 2, 2]), np.array([3])]
    y_pred = [np.array([1, -1, 2]), np.array([3])]
    cm = plot_confusion_matrix(y_true, y_pred).confusion_display.confusion_matrix
    assert cm.shape == (4, 4) and cm.sum() == 4  # -1 gets its own column


@pytest.mark.parametrize("bad, match", [
    (([np.array(["a", "b"])], [np.array(["a"])]), "scene 0: 2 true labels but 1 predicted"),
    (([np.array(["a"])], [np.array(["a"]), np.array(["b"])]), "1 scenes but y_pred has 2"),
    ((np.array(["a", "b"]), np.array(["a"])), "2 labels but y_pred has 1"),
])
def test_mismatched_labels_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        plot_confusion_matrix(*bad)


def test_bad_arguments_raise():
    y_true, y_pred = per_scene()
    with pytest.raises(ValueError, match="normalize"):
        plot_confusion_matrix(y_true, y_pred, normalize="rows")
    with pytest.raises(ValueError, match="none of the classes"):
        plot_confusion_matrix(y_true, y_pred, labels=["sofa"])
    with pytest.raises(TypeError, match="label array"):
        plot_confusion_matrix("wall", "wall")
    with pytest.raises(ValueError, match="1-D"):
        plot_confusion_matrix([np.zeros((2, 2))], [np.zeros((2, 2))])


def test_plot_objects_writes_a_png(tmp_path):
    rng = np.random.default_rng(0)
    scene = Scene(rng.random((2000, 3)) * [4, 3, 2])
    inside = np.flatnonzero(np.all(scene.points < 1, axis=1))
    obj = LocatedObject("keyboard", ("keyboard",), np.array([3]), scene.points[inside].mean(0),
                        scene.points[inside].min(0), scene.points[inside].max(0), len(inside),
                        0.5, inside)
    fig = plot_objects(scene, [obj, obj], path=tmp_path / "o.png", title="keyboard",
                       labels=np.full(scene.n_points, "wall"))
    assert (tmp_path / "o.png").read_bytes()[:8] == PNG
    assert fig.axes[0].get_title() == "keyboard"
    assert [t.get_text() for t in fig.legends[0].get_texts()][0].startswith("1: keyboard")
    with pytest.raises(ValueError, match="labels has 3 entries"):
        plot_objects(scene, [obj], labels=["a", "b", "c"])
    empty = plot_objects(scene, [])  # nothing found: just the cloud, no boxes, no legend
    assert len(empty.axes[0].collections) == 1 and not empty.axes[0].lines
    assert not empty.legends
    # the two objects: the cloud and one point set each, twelve box edges each
    assert len(fig.axes[0].collections) == 3 and len(fig.axes[0].lines) == 24


def test_labelled_scene_colours_are_looked_up_per_class(tmp_path):
    palette = {"wall": (1.0, 0.0, 0.0), "floor": (0.0, 1.0, 0.0)}
    got = _colours(np.array(["wall", "floor", "wall", "other"]), palette)
    # a label in no class (unlabelled) takes the labelled files' unlabelled colour
    np.testing.assert_array_equal(got, [[1, 0, 0], [0, 1, 0], [1, 0, 0], UNLABELLED_COLOR])
    rng = np.random.default_rng(0)
    scene = Scene(rng.random((300, 3)), labels=np.where(rng.random(300) < 0.5, "wall", "floor"))
    fig = plot_labelled_scene(scene, np.full(300, "wall"), path=tmp_path / "s.png")
    assert len(fig.axes) == 2 and (tmp_path / "s.png").read_bytes()[:8] == PNG
