import numpy as np
import pytest

from sklearn_scenecrf.metrics import (attribute_scores, fold_average, get_scorer,
                                      is_unlabelled, labelling_scores)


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
