"""Partial labels: segments without ground truth are context, add no loss, are not scored.

``ParsimoniousMRFClassifier(unlabelled="auto")`` reads true labels ``-1`` (numbers) and
``""`` (strings) as "no ground truth": such segments never enter ``classes_``, add no
loss term (the loss is the share of the *labelled* segments that are wrong), are left out
of ``score`` and of the metrics, and take part in learning through their edges, their
classes latent (the concave-convex procedure of the latent structural SVM).
"""

import warnings
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

import sklearn_scenecrf.model._training as training
from sklearn_scenecrf import (
    Energy,
    ParsimoniousMRFClassifier,
    SceneGraph,
    labelling_scores,
    make_scene_graphs,
)
from sklearn_scenecrf.model import scene_scorer

REFERENCE = Path(__file__).parent / "data" / "coef_before_partial_labels.npz"


def _quiet_fit(clf, X, y=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # uncertified short fits
        return clf.fit(X, y)


def _as_ints(graphs, names=None):
    """The graphs with class indices for labels ("" -> -1)."""
    if names is None:
        names = np.unique(np.concatenate([g.labels for g in graphs]))
        names = names[names != ""]
    out = []
    for g in graphs:
        idx = np.searchsorted(names, g.labels).clip(0, len(names) - 1)
        out.append(g.with_labels(np.where(names[idx] == g.labels, idx, -1)))
    return out


def _hide(graphs, share, seed, kind="str"):
    """A copy of ``graphs`` with about ``share`` of the segments unlabelled (never the
    first of a scene, so that every scene keeps a labelled one)."""
    rng = np.random.default_rng(seed)
    out = []
    for g in graphs:
        hide = rng.random(g.n_nodes) < share
        hide[0] = False
        out.append(g.with_labels(np.where(hide, "", g.labels)))
    return _as_ints(out) if kind == "int" else out


def _small_scenes(seed=0):
    """Scenes of one or two objects (2-4 segments): every backend is quick on them."""
    return make_scene_graphs(n_scenes=5, objects_per_scene=(1, 2), random_state=seed)


# -- no segment unlabelled: learning as before --------------------------------------------

def _reference_configs():
    """The configurations whose ``coef_`` the code before partial labels recorded
    (``REFERENCE``, on make_scene_graphs(n_scenes=6, random_state=0))."""
    graphs, parts = make_scene_graphs(n_scenes=6, random_state=0, return_object_parts=True)
    ints = _as_ints(graphs)
    return graphs, ints, {
        "default": (dict(C=10.0), graphs),
        "one_slack_qpbo": (dict(C=1.0, learner="one_slack", train_inference="qpbo"), graphs),
        "bcfw_assoc_lp": (dict(C=1.0, learner="bcfw", potentials="associative",
                               train_inference="lp", max_iter=30), graphs),
        "node_only_cs": (dict(C=1.0, potentials="node_only"), graphs),
        "node_only_one_slack": (dict(C=1.0, potentials="node_only", learner="one_slack"),
                                ints),
        "macro_nonassoc": (dict(C=1.0, loss="macro", potentials="non_associative"), ints),
        "int_default_parts": (dict(C=3.0, object_parts=parts), graphs),
        "dict_multi_plane": (dict(C=1.0, potentials={"associative": "object_associative",
                                                     "non_associative": "associative"},
                                  learner="multi_plane"), ints),
    }


@pytest.mark.parametrize("name", ["default", "one_slack_qpbo", "bcfw_assoc_lp", "node_only_cs",
                                  "node_only_one_slack", "macro_nonassoc", "int_default_parts",
                                  "dict_multi_plane"])
def test_without_unlabelled_segments_the_weights_are_those_of_before(name):
    _, _, configs = _reference_configs()
    params, X = configs[name]
    clf = _quiet_fit(ParsimoniousMRFClassifier(**params), X)
    before = np.load(REFERENCE)[name]
    # bit-identical on the machine that recorded them; a tolerance for other BLAS builds
    np.testing.assert_allclose(clf.coef_, before, rtol=1e-9, atol=1e-12)
    assert clf.n_latent_iter_ == 0 and clf.latent_history_ == []
    # and None (no marker at all) takes the very same path
    again = _quiet_fit(clone(clf).set_params(unlabelled=None), X)
    np.testing.assert_array_equal(again.coef_, clf.coef_)


# -- the loss ---------------------------------------------------------------------------

def _with_extra_unlabelled(g, n_extra, rng):
    """``g`` with ``n_extra`` unlabelled segments, each joined both ways to a labelled one."""
    n = g.n_nodes
    X = np.vstack([g.node_features, rng.normal(size=(n_extra, g.node_features.shape[1]))])
    new = np.arange(n, n + n_extra)
    to = rng.integers(0, n, n_extra)
    extra = np.r_[np.c_[new, to], np.c_[to, new]]
    edges = np.vstack([g.edges, extra])
    ef = {t: np.vstack([f, rng.normal(size=(len(extra), f.shape[1]))])
          for t, f in g.edge_features.items()}
    labels = np.r_[g.labels, np.full(n_extra, "")]
    return SceneGraph(X, edges, ef, labels)


@pytest.mark.parametrize("loss", ["micro", "macro"])
def test_adding_unlabelled_segments_changes_no_loss_term(loss):
    rng = np.random.default_rng(0)
    graphs = make_scene_graphs(n_scenes=4, random_state=1)
    more = [_with_extra_unlabelled(g, 3, rng) for g in graphs]
    clf = ParsimoniousMRFClassifier(loss=loss, max_iter=2)
    _quiet_fit(clf, graphs)
    K = len(clf.classes_)
    base_Y = clf._encode([g.labels for g in graphs])
    known = [g.labels != "" for g in more]
    # whatever the unlabelled rows hold (zeros, or any imputed classes), nothing changes
    for filler in (None, 0, K - 1):
        Ys = clf._encode([g.labels for g in more], known)
        if filler is not None:
            for Y, k in zip(Ys, known):
                Y[~k, filler] = 1.0
        lu_more, lc_more = clf._loss_terms(Ys, known)
        lu, lc = clf._loss_terms(base_Y)
        for a, b, k in zip(lu, lu_more, known):
            np.testing.assert_array_equal(b[k], a)  # the labelled segments' terms
            np.testing.assert_array_equal(b[~k], 0.0)  # none at the unlabelled ones
        np.testing.assert_allclose(lc_more, lc, rtol=1e-15)
    # so the loss of any labelling of the larger scenes is that of its labelled part,
    # and loss-augmented energies differ from plain ones at labelled segments only
    data = clf._training_set(more, Ys, known)
    w = rng.normal(size=clf.feature_map_.size)
    for i, (g, k) in enumerate(zip(more, known)):
        y = rng.integers(0, K, g.n_nodes)
        Yhat = np.eye(K)[y]
        loss_more = data.loss_const[i] + np.sum(data.loss_unary[i] * Yhat)
        loss_base = lc[i] + np.sum(lu[i] * Yhat[k])
        assert loss_more == pytest.approx(loss_base, abs=1e-15)
        wrong = np.mean(y[k] != np.argmax(base_Y[i], axis=1))
        if loss == "micro":  # the share of the labelled segments that are wrong
            assert loss_more == pytest.approx(wrong)
        plain = data.jfm.energy(data.preps[i], w)
        augmented = data.jfm.energy(data.preps[i], w, unary_extra=data.loss_unary[i])
        np.testing.assert_array_equal(augmented.unary[~k], plain.unary[~k])
        assert np.all(np.any(augmented.unary[k] != plain.unary[k], axis=1))


def test_isolated_and_unlabelled_only_parts_change_nothing():
    graphs = make_scene_graphs(n_scenes=6, random_state=0)
    rng = np.random.default_rng(1)
    grown = []
    for g in graphs:
        n, d = g.n_nodes, g.node_features.shape[1]
        # two isolated unlabelled segments and a pair joined only to each other
        X = np.vstack([g.node_features, rng.normal(size=(4, d))])
        pair = np.array([[n + 2, n + 3], [n + 3, n + 2]])
        ef = {t: np.vstack([f, rng.normal(size=(2, f.shape[1]))])
              for t, f in g.edge_features.items()}
        grown.append(SceneGraph(X, np.vstack([g.edges, pair]), ef,
                                np.r_[g.labels, np.full(4, "")]))
    for params in (dict(C=10.0), dict(learner="one_slack", train_inference="qpbo"),
                   dict(potentials="node_only")):
        a = _quiet_fit(ParsimoniousMRFClassifier(**params), graphs)
        b = _quiet_fit(ParsimoniousMRFClassifier(**params), grown)
        np.testing.assert_array_equal(b.coef_, a.coef_)  # dropped: they cannot matter
        assert b.edge_scale_ == a.edge_scale_ and b.n_latent_iter_ == 0


def test_node_only_models_simply_drop_unlabelled_segments():
    graphs = _hide(make_scene_graphs(n_scenes=6, random_state=0), 0.3, 0)
    kept = [g.subgraph(g.labels != "") for g in graphs]
    for learner in ("crammer_singer", "one_slack", "bcfw", "multi_plane"):
        clf = ParsimoniousMRFClassifier(potentials="node_only", learner=learner)
        a, b = _quiet_fit(clone(clf), graphs), _quiet_fit(clone(clf), kept)
        np.testing.assert_array_equal(a.coef_, b.coef_)
        assert a.n_latent_iter_ == 0


# -- learning with latent classes ---------------------------------------------------------

def _pair_scenes(n_scenes, n_pairs, rng, weak=0.5):
    """Segments u and v of one class, joined both ways: u's signal weak, v's strong; the
    v segments are unlabelled (-1)."""
    out = []
    for _ in range(n_scenes):
        c = rng.integers(0, 2, n_pairs)
        s = 2.0 * c - 1.0
        u = np.c_[weak * s + 0.5 * rng.normal(size=n_pairs), rng.normal(size=n_pairs)]
        v = np.c_[3.0 * s + 0.2 * rng.normal(size=n_pairs), rng.normal(size=n_pairs)]
        iu = np.arange(n_pairs)
        edges = np.r_[np.c_[iu, iu + n_pairs], np.c_[iu + n_pairs, iu]]
        out.append(SceneGraph(np.vstack([u, v]), edges,
                              {"associative": np.ones((len(edges), 1))},
                              np.r_[c, np.full(n_pairs, -1)]))
    return out


@pytest.mark.parametrize("params", [dict(), dict(potentials="associative"),
                                    dict(learner="one_slack", train_inference="qpbo")])
def test_the_model_learns_from_unlabelled_neighbours_through_the_edges(params):
    rng = np.random.default_rng(0)
    train, test = _pair_scenes(6, 6, rng), _pair_scenes(20, 6, rng)
    context = ParsimoniousMRFClassifier(**params).fit(train)
    alone = ParsimoniousMRFClassifier(**params).fit([g.subgraph(g.labels >= 0)
                                                     for g in train])
    assert context.classes_.tolist() == [0, 1]
    # the first imputation is right, so one round settles it
    assert context.n_latent_iter_ == 1 and context.latent_history_[-1]["changed"] == 0
    assert context.converged_
    assert not np.allclose(context.coef_, alone.coef_)
    # the u segments' own signal gets them ~78 % right; their v neighbours all of them
    assert alone.score(test) < 0.85
    assert context.score(test) > 0.97
    # u leans to class 0 on its own, its neighbour says 1 loudly: context follows it
    g = SceneGraph(np.array([[-0.3, 0.0], [3.0, 0.0]]), [[0, 1], [1, 0]],
                   {"associative": np.ones((2, 1))})
    assert alone.predict([g])[0][0] == 0
    assert context.predict([g])[0].tolist() == [1, 1]


_LEARNERS = ["auto", "one_slack", "bcfw", "multi_plane", "crammer_singer"]
_POTENTIALS = ["parsimonious", "associative", "non_associative", "node_only",
               {"associative": "object_associative", "non_associative": "associative"}]


@pytest.mark.parametrize("kind", ["str", "int"])
@pytest.mark.parametrize("learner", _LEARNERS)
@pytest.mark.parametrize("potentials", _POTENTIALS, ids=lambda p: p if isinstance(p, str)
                         else "dict")
def test_fit_with_unlabelled_segments_for_every_learner_and_potentials(kind, learner,
                                                                       potentials):
    graphs = _hide(_small_scenes(), 0.35, 1, kind)
    marker = "" if kind == "str" else -1
    clf = ParsimoniousMRFClassifier(learner=learner, potentials=potentials, max_iter=30)
    if learner == "crammer_singer" and potentials != "node_only":
        with pytest.raises(ValueError, match="crammer_singer.*node_only"):
            clf.fit(graphs)
        return
    _quiet_fit(clf, graphs)
    labelled = np.concatenate([g.labels[g.labels != marker] for g in graphs])
    assert clf.classes_.tolist() == np.unique(labelled).tolist()
    assert marker not in clf.classes_.tolist()
    pred = np.concatenate(clf.predict(graphs))
    assert np.isin(pred, clf.classes_).all()
    latent = potentials != "node_only"
    assert (clf.n_latent_iter_ >= 1) == latent
    assert 0.0 <= clf.score(graphs) <= 1.0


@pytest.mark.parametrize("train_inference", ["qpbo", "lp", "mplp", "expansion",
                                             "qpbo_complete"])
@pytest.mark.parametrize("inference", ["mip", "qpbo"])
def test_fit_with_unlabelled_segments_for_every_oracle(train_inference, inference):
    graphs = _hide(_small_scenes(), 0.35, 1)
    clf = _quiet_fit(ParsimoniousMRFClassifier(train_inference=train_inference,
                                               inference=inference, max_iter=30), graphs)
    assert "" not in clf.classes_ and clf.n_latent_iter_ >= 1
    assert np.isin(np.concatenate(clf.predict(graphs)),
                   np.append(clf.classes_, "unlabelled")).all()


def test_multilabel_mode_has_no_partial_labels(context_graphs):
    graphs, _ = context_graphs
    with pytest.raises(ValueError, match="unlabelled=-1: partial labels are for "
                                         "single-label"):
        ParsimoniousMRFClassifier(multilabel=True, unlabelled=-1).fit(graphs[:2])


def test_imputation_is_the_constrained_optimum():
    """Every latent segment's imputed class: the best completion, by brute force."""
    import itertools

    graphs = _hide(make_scene_graphs(n_scenes=4, objects_per_scene=(2, 3), random_state=3),
                   0.5, 2)
    clf = _quiet_fit(ParsimoniousMRFClassifier(max_iter=5), graphs)
    known = [g.labels != "" for g in graphs]
    Ys = clf._encode([g.labels for g in graphs], known)
    data = clf._training_set(graphs, Ys, known)
    fixed = [np.where(k, np.argmax(Y, axis=1), -1) for Y, k in zip(Ys, known)]
    w = np.random.default_rng(0).normal(size=clf.feature_map_.size)
    got = training._impute(clf, data, fixed, w, training._FailureLog())
    K = len(clf.classes_)
    for prep, fx, lab in zip(data.preps, fixed, got):
        energy = data.jfm.energy(prep, w)
        free = np.flatnonzero(fx < 0)
        np.testing.assert_array_equal(lab[fx >= 0], fx[fx >= 0])  # clamped
        best, arg = -np.inf, None
        for combo in itertools.product(range(K), repeat=len(free)):
            y = fx.copy()
            y[free] = combo
            if energy.score(y) > best + 1e-12:
                best, arg = energy.score(y), y
        assert energy.score(lab) == pytest.approx(best, abs=1e-9)
        assert arg is not None


def test_the_conditioned_energy_scores_every_completion():
    rng = np.random.default_rng(0)
    n, K = 6, 3
    edges = np.array([[0, 1], [1, 2], [2, 0], [3, 4], [4, 3], [5, 1], [2, 2], [4, 5]])
    e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))
    fixed = np.array([1, -1, 2, -1, -1, 0])
    free, const = e.condition(fixed)
    assert free.n_nodes == 3
    for _ in range(20):
        y = fixed.copy()
        y[fixed < 0] = rng.integers(0, K, 3)
        assert e.score(y) == pytest.approx(free.score(y[fixed < 0]) + const)
    none, c = e.condition(rng.integers(0, K, n))
    assert none is None
    with pytest.raises(ValueError, match="-1"):
        e.condition(np.full(n, K))
    with pytest.raises(ValueError, match="shape"):
        e.condition([0, 1])


def test_the_outer_loop_stops_at_max_latent_iter_and_says_so(monkeypatch):
    graphs = _hide(_small_scenes(), 0.35, 1)
    calls = []
    imputed = training._impute

    def flip_flop(clf, data, fixed, w, log):  # an imputation that never settles
        out = imputed(clf, data, fixed, w, log)
        calls.append(len(calls))
        if len(calls) % 2:
            return out
        return [np.where(f < 0, (o + 1) % len(clf.classes_), o) for o, f in zip(out, fixed)]

    monkeypatch.setattr(training, "_impute", flip_flop)
    clf = ParsimoniousMRFClassifier(learner="one_slack", train_inference="qpbo",
                                    max_latent_iter=3)
    with pytest.warns(UserWarning, match="max_latent_iter=3"):
        clf.fit(graphs)
    assert clf.n_latent_iter_ == 3 and len(calls) == 4  # the start, then one per round
    assert not clf.converged_
    assert [r["round"] for r in clf.latent_history_] == [0, 1, 2, 3]
    assert all(r["changed"] > 0 for r in clf.latent_history_)


def test_the_learning_is_deterministic():
    graphs = _hide(_small_scenes(), 0.35, 1)
    a = _quiet_fit(ParsimoniousMRFClassifier(learner="bcfw", random_state=3), graphs)
    b = _quiet_fit(ParsimoniousMRFClassifier(learner="bcfw", random_state=3), graphs)
    np.testing.assert_array_equal(a.coef_, b.coef_)


# -- what counts as unlabelled, and what is refused -----------------------------------------

def test_classes_never_hold_the_marker_and_other_markers_work():
    graphs = _hide(_small_scenes(), 0.35, 1, "int")
    # the same scenes with 99 (or "void") for the unlabelled segments
    as_99 = [g.with_labels(np.where(g.labels < 0, 99, g.labels)) for g in graphs]
    names = np.array(["a", "b", "c", "d"])
    as_void = [g.with_labels(np.where(g.labels < 0, "void", names[g.labels.clip(0)]))
               for g in graphs]
    ref = _quiet_fit(ParsimoniousMRFClassifier(learner="one_slack", train_inference="qpbo"),
                     graphs)
    n99 = _quiet_fit(clone(ref).set_params(unlabelled=99), as_99)
    void = _quiet_fit(clone(ref).set_params(unlabelled="void"), as_void)
    assert -1 not in ref.classes_ and 99 not in n99.classes_ and "void" not in void.classes_
    np.testing.assert_array_equal(n99.coef_, ref.coef_)
    np.testing.assert_array_equal(void.coef_, ref.coef_)
    # unlabelled=None: every label a class (the old reading of ""), -1 stays reserved
    strs = _hide(_small_scenes(), 0.35, 1)
    old = _quiet_fit(ParsimoniousMRFClassifier(unlabelled=None, potentials="node_only"), strs)
    assert "" in old.classes_
    with pytest.raises(ValueError, match="reserved"):
        ParsimoniousMRFClassifier(unlabelled=None).fit(graphs)


def test_scenes_without_a_labelled_segment_are_refused():
    graphs = _hide(_small_scenes(), 0.35, 1)
    blank = graphs[2].with_labels(np.full(graphs[2].n_nodes, ""))
    with pytest.raises(ValueError, match=r"X\[2\].*no labelled segment"):
        ParsimoniousMRFClassifier().fit(graphs[:2] + [blank] + graphs[3:])
    ints = _as_ints(graphs)
    with pytest.raises(ValueError, match="none of the 5 training scenes has a labelled"):
        ParsimoniousMRFClassifier().fit([g.with_labels(np.full(g.n_nodes, -1))
                                         for g in ints])
    with pytest.raises(TypeError, match="unlabelled='void' is a string but the labels are "
                                        "numbers"):
        ParsimoniousMRFClassifier(unlabelled="void").fit(ints)
    with pytest.raises(TypeError, match="unlabelled=0 is a number but the labels are strings"):
        ParsimoniousMRFClassifier(unlabelled=0).fit(graphs)


# -- scoring skips them -------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["str", "int"])
def test_score_and_the_metrics_skip_segments_without_truth(kind):
    graphs = _hide(make_scene_graphs(n_scenes=8, random_state=2), 0.4, 3, kind)
    clf = _quiet_fit(ParsimoniousMRFClassifier(learner="one_slack", train_inference="qpbo",
                                               inference="qpbo"), graphs)
    marker = "" if kind == "str" else -1
    pred = clf.predict(graphs)
    truth = [g.labels != marker for g in graphs]
    yt = np.concatenate([g.labels[t] for g, t in zip(graphs, truth)])
    yp = np.concatenate([p[t] for p, t in zip(pred, truth)])
    want = np.mean(yt == yp)
    assert clf.score(graphs) == pytest.approx(want)
    assert labelling_scores([g.labels for g in graphs], pred)["micro_recall"] == \
        pytest.approx(want)
    assert scene_scorer("accuracy")(clf, graphs) == pytest.approx(want)
    assert scene_scorer("micro_recall")(clf, graphs) == pytest.approx(want)
    # what is predicted for them does not matter
    odd = [np.where(t, p, clf.classes_[0]) for p, t in zip(pred, truth)]
    assert labelling_scores([g.labels for g in graphs], odd) == \
        labelling_scores([g.labels for g in graphs], pred)
    # none with a true label: nothing to score
    blank = [g.with_labels(np.full(g.n_nodes, marker)) for g in graphs]
    with pytest.raises(ValueError, match="nothing to score"):
        clf.score(blank)


def test_score_uses_the_classifiers_own_marker():
    graphs = _as_ints(_hide(_small_scenes(), 0.35, 1))
    as_7 = [g.with_labels(np.where(g.labels < 0, 7, g.labels)) for g in graphs]
    clf = _quiet_fit(ParsimoniousMRFClassifier(unlabelled=7, potentials="node_only"), as_7)
    ref = _quiet_fit(ParsimoniousMRFClassifier(potentials="node_only"), graphs)
    assert clf.score(as_7) == pytest.approx(ref.score(graphs))
    assert scene_scorer("accuracy")(clf, as_7) == pytest.approx(ref.score(graphs))
    from sklearn_scenecrf import SCORERS

    assert SCORERS["micro_recall"](clf, as_7) == pytest.approx(ref.score(graphs))


def test_the_pairwise_flag_matches_the_feature_map():
    graphs = _small_scenes()
    types = {t: f.shape[1] for t, f in graphs[0].edge_features.items()}
    for potentials in _POTENTIALS + [{}]:
        clf = _quiet_fit(ParsimoniousMRFClassifier(potentials=potentials, max_iter=2), graphs)
        assert clf._pairwise(types) == bool(clf.feature_map_.blocks)
        assert not clf._pairwise({})


def test_models_pickled_before_partial_labels_keep_their_classes():
    graphs = _small_scenes()
    clf = _quiet_fit(ParsimoniousMRFClassifier(potentials="node_only", unlabelled=None),
                     [g.with_labels(np.where(np.arange(g.n_nodes) == 1, "", g.labels))
                      for g in graphs])
    state = clf.__getstate__()
    for key in ("unlabelled", "max_latent_iter"):
        del state[key]
    old = ParsimoniousMRFClassifier.__new__(ParsimoniousMRFClassifier)
    old.__setstate__(state)
    assert old.unlabelled is None and old.max_latent_iter == 5  # "" was a class there
    state["classes_"] = np.array(["a", "b"])
    old.__setstate__(state)
    assert old.unlabelled == "auto"
