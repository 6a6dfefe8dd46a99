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
