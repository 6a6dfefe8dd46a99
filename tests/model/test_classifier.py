import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, GroupKFold, cross_val_score

from sklearn_scenecrf import (
    SCORERS,
    Energy,
    ParsimoniousMRFClassifier,
    SceneGraph,
    get_inference,
    make_scene_graphs,
)
from sklearn_scenecrf.crf import HOME_ATTRIBUTES, attribute_matrix
from sklearn_scenecrf.inference import SINGLE_LABEL_ONLY as _SINGLE_LABEL_ONLY


def top_accuracy(graphs, preds):
    yt = np.concatenate([g.labels for g in graphs])
    yp = np.concatenate(preds)
    top = np.char.endswith(yt.astype(str), "_top")
    return np.mean(yt[top] == yp[top])


@pytest.fixture(scope="module")
def fitted(context_graphs):
    graphs, parts = context_graphs
    train = graphs[:16]
    models = {}
    for pot in ("node_only", "parsimonious", "non_associative"):
        models[pot] = ParsimoniousMRFClassifier(
            C=10.0, potentials=pot, object_parts=parts).fit(train)
    return models


def test_context_separates_what_node_features_cannot(context_graphs, fitted):
    graphs, _ = context_graphs
    test = graphs[16:]
    node = top_accuracy(test, fitted["node_only"].predict(test))
    pars = top_accuracy(test, fitted["parsimonious"].predict(test))
    nona = top_accuracy(test, fitted["non_associative"].predict(test))
    assert node < 0.75  # two look-alike top classes: near chance (0.5)
    assert pars > 0.95 and nona > 0.95
    assert fitted["parsimonious"].score(test) > 0.95
    assert fitted["parsimonious"].converged_


@pytest.mark.parametrize("inference", ["lp", "qpbo", "qpbo_complete", "mplp", "expansion"])
def test_other_backends_agree_on_an_easy_model(context_graphs, fitted, inference):
    graphs, _ = context_graphs
    test = graphs[16:]
    clf = fitted["parsimonious"]
    ref = clf.predict(test)
    pred = clf.predict(test, inference=inference)
    agree = np.mean(np.concatenate(ref) == np.concatenate(pred))
    assert agree > (0.6 if inference == "qpbo" else 0.95)


def test_qpbo_training_and_macro_loss(context_graphs):
    graphs, parts = context_graphs
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, train_inference="qpbo_complete",
                                    loss="macro").fit(graphs[:16])
    assert clf.score(graphs[16:]) > 0.9


def test_stabilised_roof_dual_training_learns_context(context_graphs):
    graphs, parts = context_graphs
    kw = dict(C=10.0, object_parts=parts, train_inference="qpbo", tol=0.01)
    plain = ParsimoniousMRFClassifier(**kw).fit(graphs[:16])
    stab = ParsimoniousMRFClassifier(stabilization=0.3, **kw).fit(graphs[:16])
    assert stab.converged_
    assert stab.training_history_[-1]["gap"] <= 10.0 * 0.01
    assert stab.score(graphs[16:]) > 0.9
    assert plain.score(graphs[16:]) > 0.9


def test_clone_pickle_and_same_predictions(context_graphs, fitted):
    graphs, _ = context_graphs
    clf = fitted["parsimonious"]
    again = pickle.loads(pickle.dumps(clf))
    for a, b in zip(clf.predict(graphs[16:]), again.predict(graphs[16:])):
        np.testing.assert_array_equal(a, b)
    c = clone(clf)
    assert not hasattr(c, "coef_")
    c.fit(graphs[:16])
    np.testing.assert_allclose(c.coef_, clf.coef_)


def test_fit_returns_self_and_y_can_be_passed(context_graphs):
    graphs, parts = context_graphs
    clf = ParsimoniousMRFClassifier(C=10.0, potentials="node_only")
    y = [g.labels for g in graphs[:8]]
    bare = [SceneGraph(g.node_features, g.edges, g.edge_features) for g in graphs[:8]]
    assert clf.fit(bare, y) is clf
    assert clf.classes_.tolist() == sorted(set(np.concatenate(y)))


def test_sklearn_api_checks(sklearn_api_checks):
    est = ParsimoniousMRFClassifier()
    sklearn_api_checks(est)
    assert "C=3" in repr(ParsimoniousMRFClassifier(C=3))
    tags = est.__sklearn_tags__()
    assert tags.input_tags.two_d_array is False


def test_grid_search_with_group_kfold(context_graphs):
    graphs, parts = context_graphs
    groups = np.arange(12) // 3
    gs = GridSearchCV(ParsimoniousMRFClassifier(object_parts=parts),
                      {"C": [0.1, 10.0], "potentials": ["node_only", "parsimonious"]},
                      cv=GroupKFold(4), scoring=SCORERS["micro_recall"])
    gs.fit(graphs[:12], groups=groups)
    assert gs.best_params_["potentials"] == "parsimonious"
    scores = cross_val_score(ParsimoniousMRFClassifier(C=10.0, object_parts=parts),
                             graphs[:12], cv=GroupKFold(3), groups=groups)
    assert scores.mean() > 0.9


def test_multilabel_attribute_mode():
    graphs = make_scene_graphs(12, random_state=1)
    # attributes: "is a top" and "belongs to object 0"
    for g in graphs:
        lab = np.asarray(g.labels)
        g.attributes = np.column_stack([np.char.endswith(lab, "_top"),
                                        np.char.startswith(lab, "obj0")]).astype(np.int8)
    clf = ParsimoniousMRFClassifier(C=10.0, multilabel=True, potentials="non_associative")
    clf.fit(graphs[:8])
    pred = clf.predict(graphs[8:])
    assert pred[0].shape == graphs[8].attributes.shape
    assert set(np.unique(np.concatenate(pred))) <= {0, 1}
    assert clf.score(graphs[8:]) > 0.9
    assert list(clf.classes_) == [0, 1]


def test_paper_attribute_map():
    assert len({a for attrs in HOME_ATTRIBUTES.values() for a in attrs}) >= 8
    A = attribute_matrix(["wall", "pillow"], "home")
    assert A.shape[0] == 2 and A[0].sum() >= 1


def test_graphs_without_edges_work_like_node_only(context_graphs):
    graphs, parts = context_graphs
    bare = [SceneGraph(g.node_features, labels=g.labels) for g in graphs[:10]]
    a = ParsimoniousMRFClassifier(C=10.0).fit(bare)
    b = ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(bare)
    for p, q in zip(a.predict(bare), b.predict(bare)):
        np.testing.assert_array_equal(p, q)


def test_edge_scale_balances_the_blocks_and_scales_the_pairwise_terms(context_graphs):
    graphs, parts = context_graphs
    train = graphs[:8]
    auto = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, max_iter=5, tol=1.0).fit(train)
    node = sum(np.sum(g.node_features ** 2) for g in train)
    edge = sum(np.sum(f ** 2) for g in train for f in g.edge_features.values())
    assert auto.edge_scale_ == pytest.approx(np.sqrt(node / edge))
    # the same weights under another scale: unary scores stay, pairwise ones
    # scale except for the class-pair priors (the constant feature)
    other = clone(auto).set_params(edge_scale=2 * auto.edge_scale_).fit(train)
    w = auto.coef_.copy()
    auto.coef_ = other.coef_ = w
    e1, e2 = auto.energies(graphs[8:9])[0], other.energies(graphs[8:9])[0]
    np.testing.assert_allclose(e2.unary, e1.unary)
    for part in auto.feature_map_.split(w)[1:]:
        part[:, -1] = 0.0  # no priors: the pairwise scores then double
    e1, e2 = auto.energies(graphs[8:9])[0], other.energies(graphs[8:9])[0]
    np.testing.assert_allclose(e2.pairwise, 2 * e1.pairwise)
    with pytest.raises(ValueError, match="edge_scale"):
        ParsimoniousMRFClassifier(edge_scale=0.0).fit(train)


def test_pairwise_scale_scales_the_pairwise_scores_in_prediction_only(context_graphs, fitted):
    graphs, parts = context_graphs
    test = graphs[16:]
    model = fitted["parsimonious"]
    e1, before = model.energies(test), model.predict(test)
    try:
        # set after fitting, it takes effect without a refit
        model.set_params(pairwise_scale=1.5)
        for a, b in zip(e1, model.energies(test)):
            np.testing.assert_allclose(b.unary, a.unary)
            np.testing.assert_allclose(b.pairwise, 1.5 * a.pairwise)
        model.set_params(pairwise_scale=0.0)  # the node scores alone
        for pred, e in zip(model.predict(test), e1):
            np.testing.assert_array_equal(pred, model.classes_[np.argmax(e.unary, axis=1)])
        model.set_params(pairwise_scale=-1.0)
        with pytest.raises(ValueError, match="pairwise_scale"):
            model.predict(test)
    finally:
        model.set_params(pairwise_scale=1.0)
    np.testing.assert_array_equal(np.concatenate(model.predict(test)), np.concatenate(before))
    # learning does not see it
    short = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, max_iter=5, tol=1.0)
    np.testing.assert_array_equal(clone(short).fit(graphs[:8]).coef_,
                                  short.set_params(pairwise_scale=1.5).fit(graphs[:8]).coef_)


def test_error_cases(context_graphs):
    graphs, parts = context_graphs
    clf = ParsimoniousMRFClassifier(C=1.0)
    with pytest.raises(ValueError, match="3 graphs but y has 2"):
        clf.fit(graphs[:3], [g.labels for g in graphs[:2]])
    with pytest.raises(ValueError, match="shape"):
        clf.fit(graphs[:2], [g.labels[:-1] for g in graphs[:2]])
    with pytest.raises(ValueError, match="carry no labels"):
        clf.fit([SceneGraph(np.ones((3, 6)))])
    with pytest.warns(UserWarning, match="not in the training labels.*'nope'"):
        ParsimoniousMRFClassifier(object_parts=[["nope", "obj0_top"]],
                                  max_iter=2).fit(graphs[:3])
    # "unlabelled" is the marker of predictions: as a true label, no ground truth
    with pytest.raises(ValueError, match="none of the 1 training scenes has a labelled"):
        clf.fit([graphs[0].with_labels(np.array(["unlabelled"] * graphs[0].n_nodes))])
    with pytest.raises(ValueError, match="reserved"):  # unless another marker is chosen
        ParsimoniousMRFClassifier(unlabelled="void").fit(
            [graphs[0].with_labels(np.array(["unlabelled"] * graphs[0].n_nodes))])
    with pytest.raises(ValueError):
        ParsimoniousMRFClassifier(C=-1).fit(graphs[:2])
    with pytest.raises(ValueError):
        ParsimoniousMRFClassifier(potentials="bogus").fit(graphs[:2])
    fitted = ParsimoniousMRFClassifier(C=1.0, potentials="node_only").fit(graphs[:4])
    with pytest.raises(ValueError, match="node features"):
        fitted.predict([SceneGraph(np.ones((3, 2)))])
    with pytest.raises(ValueError, match="unknown to the classifier"):
        fitted._encode([np.array(["martian"])])
    with pytest.raises(TypeError):
        fitted.predict(np.ones((3, 6)))
    from sklearn.exceptions import NotFittedError
    with pytest.raises(NotFittedError):
        ParsimoniousMRFClassifier().predict(graphs[:1])


# -- every parameter, and the data at fit, predict and score time, refused clearly ----
_BAD_PARAMS = [
    ("C", 0), ("C", -1.0), ("C", "1"), ("C", np.inf), ("C", np.nan), ("C", None),
    ("potentials", "bogus"), ("potentials", 3), ("potentials", {"associative": "bogus"}),
    ("potentials", {1: "associative"}), ("potentials", {"nosuchtype": "associative"}),
    ("object_parts", "tableTop"), ("object_parts", 5), ("object_parts", ["a", "b"]),
    ("object_parts", [[]]), ("object_parts", [["obj0_top"], 3]),
    ("inference", "magic"), ("inference", 3), ("inference", "pulp:NOSUCH"),
    ("train_inference", "magic"), ("train_inference", None), ("train_inference", "mip:x"),
    ("learner", "magic"), ("learner", None), ("learner", 3),
    ("edge_scale", 0), ("edge_scale", -1.0), ("edge_scale", "big"), ("edge_scale", np.inf),
    ("loss", "hamming"), ("loss", None),
    # 3: a number while the labels are strings
    ("unlabelled", 1.5), ("unlabelled", True), ("unlabelled", [-1]), ("unlabelled", 3),
    ("max_latent_iter", 0), ("max_latent_iter", 1.5), ("max_latent_iter", None),
    ("multilabel", "yes"), ("multilabel", 2),
    ("tol", -1.0), ("tol", np.inf), ("tol", "x"),
    ("max_iter", 0), ("max_iter", 1.5), ("max_iter", "10"),
    ("stabilization", 0), ("stabilization", 1.5), ("stabilization", "x"),
    ("time_limit", 0), ("time_limit", -1.0), ("time_limit", "5"), ("time_limit", np.inf),
    ("pairwise_scale", -1.0), ("pairwise_scale", np.inf), ("pairwise_scale", np.nan),
    ("pairwise_scale", "x"),
    ("n_jobs", 0), ("n_jobs", "2"), ("n_jobs", 1.5),
    ("verbose", -1), ("verbose", "x"),
    ("random_state", "x"), ("random_state", 1.5),
]


def test_every_parameter_has_a_constraint():
    params = ParsimoniousMRFClassifier().get_params()
    assert set(ParsimoniousMRFClassifier._parameter_constraints) == set(params)
    assert {p for p, _ in _BAD_PARAMS} == set(params)  # the table tries every one


@pytest.mark.parametrize("param,value", _BAD_PARAMS,
                         ids=[f"{p}={v!r}" for p, v in _BAD_PARAMS])
def test_a_bad_parameter_value_is_refused_naming_it(context_graphs, param, value):
    graphs, _ = context_graphs
    clf = ParsimoniousMRFClassifier(**{param: value})
    if param != "max_iter":
        clf.set_params(max_iter=3)
    name = "potentials" if param == "potentials" and isinstance(value, dict) else param
    with pytest.raises((ValueError, TypeError), match=name):
        clf.fit(graphs[:3])


def test_bad_labels_at_fit_predict_and_score_time(context_graphs):
    graphs, _ = context_graphs
    g = graphs[:3]
    n = [x.n_nodes for x in g]
    fit_cases = [
        ([g[0].labels.astype(str)] + [np.arange(k) for k in n[1:]], TypeError, "mixes"),
        ([np.array([None] * k) for k in n], TypeError, "NoneType"),
        ([np.full(k, 0.5) for k in n], ValueError, "non-integer"),
        ([np.full(k, "same") for k in n], ValueError, "two classes"),
        ([x.labels for x in g[:2]], ValueError, "3 graphs but y has 2"),
        (np.zeros(sum(n)), ValueError, "flat array"),
    ]
    for y, exc, match in fit_cases:
        with pytest.raises(exc, match=match):
            ParsimoniousMRFClassifier(potentials="node_only", max_iter=3).fit(g, y)
    clf = ParsimoniousMRFClassifier(potentials="node_only").fit(g)
    # classes unseen in training (a small CV fold) count as errors, with a warning ...
    some = [np.where(np.arange(k) == 0, "martian", x.labels) for k, x in zip(n, g)]
    with pytest.warns(UserWarning, match=r"not trained on: \['martian'\] \(3 of"):
        acc = clf.score(g, some)
    assert acc == np.mean(np.concatenate(some) == np.concatenate(clf.predict(g)))
    # ... but labels of which none is known are a wrong label map
    with pytest.raises(ValueError, match="no label the classifier knows.*'martian'"):
        clf.score(g, [np.full(k, "martian") for k in n])
    with pytest.raises(TypeError, match="numeric labels.*string classes"):
        clf.score(g, [np.zeros(k, int) for k in n])
    with pytest.raises(ValueError, match="unknown inference method"):
        clf.predict(g, inference="magic")
    with pytest.raises(ValueError, match="single-label"):
        ParsimoniousMRFClassifier(multilabel=True, train_inference="qpbo_complete").fit(
            g, [np.zeros((k, 2), int) for k in n])
    with pytest.raises(ValueError, match="0/1 attribute"):
        ParsimoniousMRFClassifier(multilabel=True).fit(g, [np.full((k, 2), 3) for k in n])
    from sklearn.exceptions import NotFittedError
    with pytest.raises(NotFittedError):
        ParsimoniousMRFClassifier().score(g)


def test_qpbo_training_maximises_the_roof_dual_of_the_energy_itself(context_graphs,
                                                                  monkeypatch):
    # the authors' oracle: the relaxation of the loss-augmented energy as it is;
    # prediction's "qpbo" re-parametrises first, which changes the relaxed optimum
    from sklearn_scenecrf.inference import _registry as inference
    from sklearn_scenecrf.inference import solve_qpbo

    graphs, parts = context_graphs
    seen = []
    roof = inference._FALLBACK_BACKENDS["qpbo (roof dual)"]

    def spy(energy, **kw):
        res = roof(energy, **kw)
        seen.append((energy, res))
        return res

    monkeypatch.setitem(inference._FALLBACK_BACKENDS, "qpbo (roof dual)", spy)
    monkeypatch.setitem(inference._BACKENDS, "qpbo", None)  # never the prediction backend
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, train_inference="qpbo",
                                    inference="qpbo_complete").fit(graphs[:16])
    assert clf.converged_ and len(seen) == clf.n_iter_ * 16
    energy, res = seen[-1]
    # the relaxed optimum of the energy itself (the oracle may pick another
    # optimum where there are ties)
    assert res.objective == pytest.approx(solve_qpbo(energy, multilabel=True).objective)
    assert np.isin(res.Y, [0.0, 0.5, 1.0]).all()
    assert clf.score(graphs[16:]) > 0.9


@pytest.mark.parametrize("name", _SINGLE_LABEL_ONLY)
def test_single_label_backends_refuse_multilabel_as_backend_and_classifier_option(name):
    e = Energy(np.zeros((2, 2)), [[0, 1]], np.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match="single-label"):
        get_inference(name)(e, multilabel=True)
    g = SceneGraph(np.eye(2), [[0, 1]], {"a": np.ones((1, 1))},
                   attributes=np.array([[1], [0]]))
    with pytest.raises(ValueError, match=f"'{name}' is for single-label"):
        ParsimoniousMRFClassifier(multilabel=True, inference=name).fit([g])
