import numpy as np
import pytest

from sklearn_scenecrf.metrics import (
    attribute_scores,
    bootstrap_intervals,
    fold_average,
    get_scorer,
    is_unlabelled,
    labelling_scores,
)


def test_micro_precision_and_recall_with_unlabelled_segments():
    yt = [np.array(["a", "a", "b", "c"])]
    yp = [np.array(["a", "unlabelled", "b", "a"])]
    s = labelling_scores(yt, yp)
    assert s["micro_precision"] == pytest.approx(2 / 3)
    assert s["micro_recall"] == pytest.approx(2 / 4)
    assert s["coverage"] == pytest.approx(3 / 4)
    # classes a, b, c: precision 1/2, 1, 0 ; recall 1/2, 1, 0
    assert s["macro_precision"] == pytest.approx(0.5)
    assert s["macro_recall"] == pytest.approx(0.5)


def test_equal_micro_figures_when_everything_is_labelled():
    yt = [np.array([1, 2, 2]), np.array([3])]
    yp = [np.array([1, 2, 3]), np.array([3])]
    s = labelling_scores(yt, yp)
    assert s["micro_precision"] == s["micro_recall"] == pytest.approx(0.75)


def test_integer_unlabelled_marker():
    assert is_unlabelled(np.array([-1, 0, 2])).tolist() == [True, False, False]


def test_mismatched_inputs():
    with pytest.raises(ValueError, match="scenes"):
        labelling_scores([np.array([1])], [np.array([1]), np.array([2])])
    with pytest.raises(ValueError, match="shape"):
        labelling_scores([np.array([1, 2])], [np.array([1])])
    with pytest.raises(ValueError, match="unknown scorer"):
        get_scorer("f1")


def test_attribute_scores_count_attributes():
    Yt = [np.array([[1, 0], [1, 1]])]
    Yp = [np.array([[1, 1], [0, 1]])]
    s = attribute_scores(Yt, Yp)
    assert s["precision"] == pytest.approx(2 / 3)
    assert s["recall"] == pytest.approx(2 / 3)
    np.testing.assert_allclose(s["per_attribute_recall"], [0.5, 1.0])


def test_fold_average():
    assert fold_average([{"a": 1.0}, {"a": 3.0}]) == {"a": 2.0}


def _scenes(rng, n, n_nodes, hit):
    truth = [rng.integers(0, 3, n_nodes) for _ in range(n)]
    pred = [np.where(rng.random(n_nodes) < hit, t, (t + 1) % 3) for t in truth]
    return truth, pred


def test_bootstrap_intervals_hold_the_figure_and_narrow_with_more_scenes():
    rng = np.random.default_rng(0)
    widths = []
    for n in (4, 64):
        folds = [_scenes(rng, n, 20, 0.7) for _ in range(2)]
        truth, pred = [t for t, _ in folds], [p for _, p in folds]
        ci = bootstrap_intervals(truth, pred, n_resamples=300, random_state=0)
        point = fold_average([labelling_scores(t, p) for t, p in folds])
        assert set(ci) == set(point)
        for k in ("micro_recall", "macro_precision"):
            assert ci[k][0] <= point[k] <= ci[k][1]
        widths.append(ci["micro_recall"][1] - ci["micro_recall"][0])
    assert widths[1] < widths[0] / 2  # sixteen times the scenes: about a quarter the width
    # the seed decides the draws
    again = bootstrap_intervals(truth, pred, n_resamples=300, random_state=0)
    assert again == ci
    assert bootstrap_intervals(truth, pred, n_resamples=300, random_state=1) != ci


def test_bootstrap_intervals_of_perfect_labels_are_a_point():
    truth = [[np.array([0, 1, 1]), np.array([2, 0])]]
    ci = bootstrap_intervals(truth, truth, n_resamples=50, random_state=0)
    assert ci["micro_recall"] == (1.0, 1.0) and ci["macro_recall"] == (1.0, 1.0)


def test_bootstrap_intervals_refuse_bad_input():
    t = [[np.array([0, 1])]]
    for kw, msg in [({"n_resamples": 0}, "n_resamples must be an integer >= 1"),
                    ({"n_resamples": 2.0}, "n_resamples must be an integer >= 1"),
                    ({"confidence": 1.0}, "confidence must lie in"),
                    ({"confidence": 0}, "confidence must lie in")]:
        with pytest.raises(ValueError, match=msg):
            bootstrap_intervals(t, t, **kw)
    with pytest.raises(ValueError, match="same number"):
        bootstrap_intervals(t, t + t)
    with pytest.raises(ValueError, match="fold 0 has 1 true and 2 predicted"):
        bootstrap_intervals(t, [[np.array([0, 1]), np.array([1])]])
    with pytest.raises(ValueError, match="fold 0 has 0 true"):
        bootstrap_intervals([[]], [[]])
    with pytest.raises(ValueError):  # a scene whose sizes differ: labelling_scores says which
        bootstrap_intervals(t, [[np.array([0, 1, 1])]])


# -- segments without ground truth ----------------------------------------------------------

def test_true_labels_without_ground_truth():
    # predictions: only the backend's markers; true labels: "" too (segment_labels' own)
    assert is_unlabelled(["a", "", "unlabelled"]).tolist() == [False, False, True]
    assert is_unlabelled(["a", "", "unlabelled"], truth=True).tolist() == [False, True, True]
    assert is_unlabelled(np.array([2, -1, 0]), truth=True).tolist() == [False, True, False]
    assert is_unlabelled(np.array([2.0, -1.0]), truth=True).tolist() == [False, True]
    assert is_unlabelled(np.array([True, False]), truth=True).tolist() == [False, False]
    assert is_unlabelled(np.array(["a", "", 3, -1], dtype=object), truth=True).tolist() == \
        [False, True, False, True]
    # another marker, of the labels' own kind only
    assert is_unlabelled([0, 3, -1], truth=True, marker=0).tolist() == [True, False, False]
    assert is_unlabelled(["void", ""], truth=True, marker="void").tolist() == [True, False]
    assert is_unlabelled([0, 3], truth=True, marker="0").tolist() == [False, False]
    assert is_unlabelled(["-1"], truth=True, marker=-1).tolist() == [False]
    assert is_unlabelled(["", -1], truth=True, marker=None).tolist() == [False, False]
    with pytest.raises(ValueError, match="truth=True"):
        is_unlabelled([1], marker=0)
    with pytest.raises(TypeError, match="marker"):
        is_unlabelled([1], truth=True, marker=1.5)


@pytest.mark.parametrize("kind", ["str", "int"])
def test_segments_without_ground_truth_are_not_scored(kind):
    yt = [np.array([0, 0, 1, 2, -1]), np.array([-1, 1])]
    yp = [np.array([0, -1, 1, 0, 2]), np.array([0, 1])]
    kept_t, kept_p = [np.array([0, 0, 1, 2]), np.array([1])], [np.array([0, -1, 1, 0]),
                                                               np.array([1])]
    if kind == "str":
        names = np.array(["a", "b", "c"])
        none = lambda v, blank: np.where(v < 0, blank, names[v.clip(0)])  # noqa: E731
        yt = [none(yt[0], ""), none(yt[1], "unlabelled")]
        yp, kept_t, kept_p = ([none(v, "unlabelled") for v in yp],
                              [none(v, "") for v in kept_t],
                              [none(v, "unlabelled") for v in kept_p])
    s = labelling_scores(yt, yp)
    assert s == labelling_scores(kept_t, kept_p)
    # the predicted-unlabelled segment still counts against recall, not precision
    assert s["micro_recall"] == pytest.approx(3 / 5)
    assert s["micro_precision"] == pytest.approx(3 / 4)
    assert s["coverage"] == pytest.approx(4 / 5)
    # macro over the classes with a true label only (no class "-1" or "")
    assert s["macro_recall"] == pytest.approx(np.mean([1 / 2, 1, 0]))
    # the marker can be chosen, or switched off
    off = labelling_scores(yt, yp, unlabelled=None)
    assert off["micro_recall"] == pytest.approx(3 / 7)
    with pytest.raises(ValueError, match="none of the 2 segments has a true label"):
        labelling_scores([yt[1][:1]] * 2, [yp[1][:1]] * 2)


def test_a_chosen_marker_of_no_ground_truth():
    yt, yp = [np.array([5, 0, 1, 5])], [np.array([0, 0, 1, 1])]
    assert labelling_scores(yt, yp, unlabelled=5)["micro_recall"] == 1.0
    assert labelling_scores(yt, yp)["micro_recall"] == 0.5
