"""Point accuracy, per-class IoU and mIoU."""
import numpy as np
import pytest
from sklearn.metrics import accuracy_score, jaccard_score

from sklearn_scenecrf.metrics import mean_iou, per_class_iou, point_accuracy, point_scores


def _random_labels(rng, n, classes, missing):
    y = rng.choice(classes, n)
    y[rng.random(n) < 0.1] = missing
    return y


@pytest.mark.parametrize("kind", ["int", "str"])
def test_iou_equals_jaccard_over_labelled_points(kind):
    rng = np.random.default_rng(0)
    classes = [0, 1, 2, 3] if kind == "int" else ["wall", "floor", "table", "cup"]
    missing = -1 if kind == "int" else ""
    yt = _random_labels(rng, 2000, classes, missing)
    yp = _random_labels(rng, 2000, classes, missing)  # some points without a prediction
    s = point_scores(yt, yp)
    keep = yt != missing
    labels = np.unique(np.concatenate([yt[keep], yp[keep & (yp != missing)]]))
    np.testing.assert_array_equal(s["labels"], labels)
    ref = jaccard_score(yt[keep], yp[keep], labels=labels, average=None, zero_division=0)
    np.testing.assert_allclose(s["iou"], ref)
    assert s["mIoU"] == pytest.approx(ref.mean())
    assert s["accuracy"] == pytest.approx(accuracy_score(yt[keep], yp[keep]))
    assert s["n_points"] == keep.sum()
    assert point_accuracy(yt, yp) == s["accuracy"]
    assert mean_iou(yt, yp) == s["mIoU"]


def test_per_scene_lists_equal_the_concatenation():
    rng = np.random.default_rng(1)
    yt = [rng.integers(-1, 3, n) for n in (50, 70, 30)]
    yp = [rng.integers(-1, 3, n) for n in (50, 70, 30)]
    a = point_scores(yt, yp)
    b = point_scores(np.concatenate(yt), np.concatenate(yp))
    np.testing.assert_array_equal(a["iou"], b["iou"])
    assert a["accuracy"] == b["accuracy"]


def test_no_prediction_is_a_miss_and_no_false_positive():
    # the last two table points have no prediction: two misses of "table",
    # and "cup" gains no false positive from them
    yt = np.array(["table"] * 4 + ["cup"] * 2)
    yp = np.array(["table", "table", "unlabelled", ""] + ["cup"] * 2)
    iou, labels = per_class_iou(yt, yp)
    assert labels.tolist() == ["cup", "table"]
    assert iou.tolist() == [1.0, 0.5]


def test_unlabelled_true_points_are_not_scored():
    yt = np.array([0, 0, -1, -1])
    assert point_accuracy(yt, [0, 0, 1, 1]) == 1.0
    assert point_accuracy(yt, [0, 1, 0, 0]) == 0.5


def test_given_labels_order_and_absent_class():
    s = point_scores([0, 0, 1], [0, 1, 1], labels=[1, 0, 5])
    assert s["labels"].tolist() == [1, 0, 5]
    assert s["iou"][:2].tolist() == [0.5, 0.5] and np.isnan(s["iou"][2])
    assert s["mIoU"] == 0.5
    assert s["confusion"].tolist() == [[1, 0, 0], [1, 1, 0], [0, 0, 0]]


@pytest.mark.parametrize("yt, yp, error, match", [
    ([0, 1], [0], ValueError, "shape"),
    ([[0, 1]], [[0, 1, 1]], ValueError, "scene 0"),
    ([-1, -1], [0, 1], ValueError, "no point has a true label"),
    (["a", "b"], [0, 1], TypeError, "string"),
    (np.zeros((2, 2)), np.zeros((2, 2)), ValueError, "one label per point"),
])
def test_bad_input_is_named(yt, yp, error, match):
    with pytest.raises(error, match=match):
        point_scores(yt, yp)


def test_bad_labels_argument():
    with pytest.raises(ValueError, match="twice"):
        point_scores([0, 1], [0, 1], labels=[0, 0])
    with pytest.raises(TypeError, match="same kind"):
        point_scores([0, 1], [0, 1], labels=["a"])
