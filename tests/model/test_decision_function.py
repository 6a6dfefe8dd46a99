"""``decision_function``: per segment and class, the score of changing that segment alone."""

import numpy as np
import pytest

from sklearn_scenecrf import (
    Energy,
    ParsimoniousMRFClassifier,
    make_indoor_scenes,
    make_scene_graphs,
    make_scene_pipeline,
)
from sklearn_scenecrf.crf import single_change_scores
from sklearn_scenecrf.search import local_margins


@pytest.fixture(scope="module")
def model():
    graphs = make_scene_graphs(10, random_state=3)
    # weak weights (small C): the pairwise terms matter, and the MAP differs from
    # each segment's best unary class on some segments
    clf = ParsimoniousMRFClassifier(C=0.3, potentials="non_associative").fit(graphs[:6])
    return clf, graphs[6:]


def _changed_scores(energy, y):
    """Brute force: score of y with segment i alone relabelled k, minus score of y."""
    base = energy.score(y)
    out = np.empty((energy.n_nodes, energy.n_classes))
    for i in range(energy.n_nodes):
        for k in range(energy.n_classes):
            z = np.array(y).copy()
            z[i] = k
            out[i, k] = energy.score(z) - base
    return out


def test_shape_class_order_and_argmax_give_predict(model):
    clf, test = model
    D, pred = clf.decision_function(test), clf.predict(test)
    assert len(D) == len(test)
    for g, d, p in zip(test, D, pred):
        assert d.shape == (g.n_nodes, len(clf.classes_))
        idx = np.searchsorted(clf.classes_, p)
        # the predicted class scores 0 (no change), every other class no more (MAP)
        assert np.array_equal(d[np.arange(g.n_nodes), idx], np.zeros(g.n_nodes))
        assert np.all(d <= 1e-9)
        assert np.array_equal(clf.classes_[np.argmax(d, axis=1)], p)


def test_scores_are_the_single_change_energies(model):
    # against the energy clf.energies() gives, scored labelling by labelling; with a
    # pairwise_scale set after fitting (predict's and decision_function's weights)
    clf, test = model
    clf.set_params(pairwise_scale=1.7)
    try:
        D, pred = clf.decision_function(test[:2]), clf.predict(test[:2])
        for e, d, p in zip(clf.energies(test[:2]), D, pred):
            y = np.searchsorted(clf.classes_, p)
            np.testing.assert_allclose(d, _changed_scores(e, y), atol=1e-9)
    finally:
        clf.set_params(pairwise_scale=1.0)


def test_the_context_moves_the_scores(model):
    # the scores are not the unary ones: dropping the pairwise terms changes them
    clf, test = model
    D = np.concatenate(clf.decision_function(test))
    clf.set_params(pairwise_scale=0.0)
    try:
        D0 = np.concatenate(clf.decision_function(test))
    finally:
        clf.set_params(pairwise_scale=1.0)
    assert not np.allclose(D, D0)


@pytest.mark.parametrize("inference", ["mplp", "expansion", "qpbo_complete"])
def test_local_moves_end_where_no_single_change_improves(model, inference):
    clf, test = model
    clf.set_params(inference=inference)
    try:
        for d, p in zip(clf.decision_function(test), clf.predict(test)):
            assert np.all(d <= 1e-9)
            assert np.array_equal(clf.classes_[np.argmax(d, axis=1)], p)
    finally:
        clf.set_params(inference="mip")


def test_margin_is_minus_the_runner_up(model):
    # the CLI's "score" column (search.local_margins) is the same definition
    clf, test = model
    for e, d, p in zip(clf.energies(test), clf.decision_function(test), clf.predict(test)):
        y = np.searchsorted(clf.classes_, p)
        runner_up = np.sort(d, axis=1)[:, -2]
        np.testing.assert_allclose(-runner_up, local_margins(e, y), atol=1e-9)


def test_unlabelled_segments_and_odd_edges():
    rng = np.random.default_rng(1)
    n, K = 7, 4
    # repeated, reversed and self-loop edges: as Energy.score counts them
    edges = np.array([[0, 1], [1, 0], [1, 2], [2, 3], [3, 3], [4, 5], [5, 6], [6, 0], [1, 2]])
    e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))
    y = rng.integers(0, K, n)
    y[4] = -1  # unlabelled: scores nothing, and gives its neighbours nothing
    got = single_change_scores(e, y)
    np.testing.assert_allclose(got, _changed_scores(e, y), atol=1e-12)
    assert np.all(got[4] != 0)  # no class of its own


def test_indicator_matrix_scores_switching_one_attribute():
    rng = np.random.default_rng(2)
    n, A = 6, 3
    edges = np.array([[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3]])
    e = Energy(rng.normal(size=(n, A)), edges, rng.normal(size=(len(edges), A, A)))
    Y = rng.integers(0, 2, (n, A))
    got = single_change_scores(e, Y)
    for i in range(n):
        for a in range(A):
            on, off = Y.copy(), Y.copy()
            on[i, a], off[i, a] = 1, 0
            assert got[i, a] == pytest.approx(e.score(on) - e.score(off), abs=1e-12)


def test_multilabel_scores_are_positive_where_predicted():
    graphs = make_scene_graphs(8, random_state=1)
    for g in graphs:
        lab = np.asarray(g.labels)
        g.attributes = np.column_stack([np.char.endswith(lab, "_top"),
                                        np.char.startswith(lab, "obj0")]).astype(np.int8)
    clf = ParsimoniousMRFClassifier(C=1.0, multilabel=True, potentials="non_associative",
                                    inference="mip").fit(graphs[:5])
    for g, d, p in zip(graphs[5:], clf.decision_function(graphs[5:]), clf.predict(graphs[5:])):
        assert d.shape == p.shape == (g.n_nodes, 2)
        # at the exact optimum no single switch improves: on where >= 0, off where <= 0
        assert np.all(d[p == 1] >= -1e-9) and np.all(d[p == 0] <= 1e-9)
        assert (p == 1).any() and (p == 0).any()  # both signs are tested


def test_single_change_scores_refuse_bad_labels():
    e = Energy(np.zeros((2, 2)), np.empty((0, 2), int), np.zeros((0, 2, 2)))
    with pytest.raises(ValueError, match="shape"):
        single_change_scores(e, [0])
    with pytest.raises(ValueError, match="-1..1"):
        single_change_scores(e, [0, 2])
    with pytest.raises(TypeError, match="ints"):
        single_change_scores(e, [0.0, 1.0])
    with pytest.raises(ValueError, match="0 and 1"):
        single_change_scores(e, [[0, 2], [1, 0]])
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        single_change_scores(e, np.zeros((2, 3)))


def test_unfitted_refuses():
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        ParsimoniousMRFClassifier().decision_function(make_scene_graphs(1, random_state=0))


def test_the_pipeline_gives_scores_per_scene():
    scenes = make_indoor_scenes(4, kind="office", image_size=(48, 36), n_views=2,
                                random_state=0)
    pipe = make_scene_pipeline(segment__min_size=20, edges__context_range=0.3,
                               bins__n_bins=3, mrf__train_inference="qpbo_complete",
                               mrf__inference="qpbo_complete", mrf__tol=0.1, mrf__max_iter=10)
    with pytest.warns(UserWarning):  # uncertified: a few rounds of an approximate oracle
        pipe.fit(scenes[:3])
    [d] = pipe.decision_function(scenes[3:])
    [p] = pipe.predict(scenes[3:])
    classes = pipe.named_steps["mrf"].classes_
    assert d.shape == (len(p), len(classes))
    assert np.array_equal(classes[np.argmax(d, axis=1)], p)
