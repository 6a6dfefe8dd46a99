import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.model_selection import GridSearchCV, GroupKFold, KFold
from sklearn.pipeline import Pipeline
from sklearn.tree import DecisionTreeClassifier

from sklearn_scenecrf import ParsimoniousMRFClassifier, SceneGraph, SceneGraphStacker
from sklearn_scenecrf.experiments import stacked_scenes


def noise_graphs(n=8, nodes=20, d=3, classes=3, seed=0):
    """Labels that the features cannot predict: only memorising fits them."""
    rng = np.random.default_rng(seed)
    return [SceneGraph(rng.normal(size=(nodes, d)), edges=[[0, 1], [1, 0]],
                       edge_features={"associative": rng.normal(size=(2, 2))},
                       labels=rng.integers(classes, size=nodes), scene_id=f"s{k}")
            for k in range(n)]


def test_appends_one_probability_column_per_class_and_keeps_the_rest():
    graphs = noise_graphs()
    st = SceneGraphStacker(cv=4, random_state=0)
    out = st.fit_transform(graphs)
    assert st.classes_.tolist() == [0, 1, 2]
    for g, o in zip(graphs, out):
        assert o.node_features.shape == (g.n_nodes, 3 + 3)
        np.testing.assert_array_equal(o.node_features[:, :3], g.node_features)
        np.testing.assert_allclose(o.node_features[:, 3:].sum(axis=1), 1.0)
        np.testing.assert_array_equal(o.edges, g.edges)
        np.testing.assert_array_equal(o.edge_features["associative"],
                                      g.edge_features["associative"])
        np.testing.assert_array_equal(o.labels, g.labels)
        assert o.scene_id == g.scene_id
    t = st.transform(graphs)
    np.testing.assert_allclose(t[0].node_features[:, 3:],
                               st.estimator_.predict_proba(graphs[0].node_features))


def test_training_probabilities_are_cross_fitted():
    # a fully grown tree memorises noise labels: fitted in-sample its argmax is
    # always right, cross-fitted it is about chance (1 in 3)
    graphs = noise_graphs()
    st = SceneGraphStacker(DecisionTreeClassifier(random_state=0), cv=4)
    y = np.concatenate([g.labels for g in graphs])

    def acc(gs):
        return np.mean(np.concatenate([g.node_features[:, 3:].argmax(1) for g in gs]) == y)

    assert acc(st.fit(graphs).transform(graphs)) == 1.0
    assert acc(st.fit_transform(graphs)) < 0.5
    # each graph's columns come from the model fitted without its fold
    folds = list(GroupKFold(4).split(np.zeros((8, 1)), groups=np.arange(8)))
    out = st.fit_transform(graphs)
    for tr, te in folds:
        model = DecisionTreeClassifier(random_state=0).fit(
            np.vstack([graphs[i].node_features for i in tr]),
            np.concatenate([graphs[i].labels for i in tr]))
        for i in te:
            np.testing.assert_allclose(out[i].node_features[:, 3:],
                                       model.predict_proba(graphs[i].node_features))


def test_a_fold_without_a_class_gives_it_zero_probability():
    graphs = noise_graphs(n=4, classes=2)
    rare = graphs[0].labels.copy()
    rare[0] = 7  # only graph 0 has class 7: the model for graph 0's fold never saw it
    graphs[0] = SceneGraph(graphs[0].node_features, labels=rare)
    out = SceneGraphStacker(cv=4, random_state=0).fit_transform(graphs)
    assert out[0].node_features.shape[1] == 3 + 3
    assert np.all(out[0].node_features[:, -1] == 0)
    np.testing.assert_allclose(out[0].node_features[:, 3:].sum(axis=1), 1.0)


@pytest.mark.slow
def test_string_labels_y_argument_and_splitters():
    graphs = noise_graphs(n=6)
    names = np.array(["chair", "table", "wall"])
    y = [names[g.labels] for g in graphs]
    bare = [SceneGraph(g.node_features) for g in graphs]
    for cv in (3, KFold(2), GroupKFold(2)):
        st = SceneGraphStacker(cv=cv, random_state=0)
        out = st.fit_transform(bare, y)
        assert st.classes_.tolist() == ["chair", "table", "wall"]
        assert out[0].node_features.shape == (20, 6)
    # more folds than graphs: one graph per fold
    assert len(SceneGraphStacker(cv=50, random_state=0).fit_transform(bare, y)) == 6


def test_random_state_makes_it_deterministic():
    graphs = noise_graphs()
    a = SceneGraphStacker(random_state=3).fit_transform(graphs)
    b = SceneGraphStacker(random_state=3).fit_transform(graphs)
    c = SceneGraphStacker(random_state=4).fit_transform(graphs)
    np.testing.assert_array_equal(a[2].node_features, b[2].node_features)
    assert not np.array_equal(a[2].node_features, c[2].node_features)


@pytest.mark.parametrize("call, err, msg", [
    (lambda g: SceneGraphStacker().fit([SceneGraph(g[0].node_features)]), ValueError,
     "carry no labels"),
    (lambda g: SceneGraphStacker().fit(g, [x.labels for x in g[:3]]), ValueError,
     "8 graphs but y has 3"),
    (lambda g: SceneGraphStacker().fit(g, [x.labels[:-1] for x in g]), ValueError,
     r"y\[0\] has shape \(19,\)"),
    (lambda g: SceneGraphStacker().fit_transform(g[:1]), ValueError, "at least 2 graphs"),
    (lambda g: SceneGraphStacker().fit(g).transform([SceneGraph(np.ones((2, 5)))]), ValueError,
     "5 node features, the stacker was fitted on 3"),
    (lambda g: SceneGraphStacker().transform(g), NotFittedError, "not fitted"),
    (lambda g: SceneGraphStacker(estimator=KFold()).fit(g), ValueError, "estimator"),
    (lambda g: SceneGraphStacker(cv=1).fit(g), ValueError, "cv"),
    (lambda g: SceneGraphStacker().fit([]), ValueError, "X is empty"),
    (lambda g: SceneGraphStacker().fit(g[0]), TypeError, "single SceneGraph"),
])
def test_errors(call, err, msg):
    with pytest.raises(err, match=msg):
        call(noise_graphs())


def test_sklearn_api_checks_clone_and_pickle(sklearn_api_checks):
    est = SceneGraphStacker()
    sklearn_api_checks(est)
    assert "cv=3" in repr(SceneGraphStacker(cv=3))
    assert est.__sklearn_tags__().input_tags.two_d_array is False
    graphs = noise_graphs()
    fitted = SceneGraphStacker(random_state=0).fit(graphs)
    again = pickle.loads(pickle.dumps(fitted))
    np.testing.assert_array_equal(again.transform(graphs)[1].node_features,
                                  fitted.transform(graphs)[1].node_features)
    twin = clone(fitted).fit(graphs)
    np.testing.assert_array_equal(twin.transform(graphs)[1].node_features,
                                  fitted.transform(graphs)[1].node_features)


@pytest.mark.slow
def test_in_a_pipeline_with_the_mrf_and_grid_search(context_graphs):
    graphs, parts = context_graphs
    pipe = Pipeline([("stack", SceneGraphStacker(cv=3, random_state=0)),
                     ("mrf", ParsimoniousMRFClassifier(C=1.0, object_parts=parts,
                                                       train_inference="qpbo", tol=0.05))])
    pipe.fit(graphs[:16])
    pred = pipe.predict(graphs[16:])
    assert [len(p) for p in pred] == [g.n_nodes for g in graphs[16:]]
    assert pipe.named_steps["mrf"].n_features_in_ == graphs[0].node_features.shape[1] + len(
        pipe.named_steps["stack"].classes_)
    search = GridSearchCV(pipe, {"stack__cv": [2, 3]}, cv=GroupKFold(2))
    search.fit(graphs[:16], groups=np.arange(16))
    # every candidate was fitted and scored (a failed fit scores NaN, with a warning only)
    scores = search.cv_results_["mean_test_score"]
    assert [p["stack__cv"] for p in search.cv_results_["params"]] == [2, 3]
    assert np.all(np.isfinite(scores)) and scores.min() > 0.5
    assert search.best_estimator_.named_steps["stack"].cv == search.best_params_["stack__cv"]


def test_stacked_scenes_of_the_table1_run():
    graphs = noise_graphs()
    tr, te = graphs[:6], graphs[6:]
    assert stacked_scenes({"node_stacking": "none"}, tr, te) == (tr, te)
    assert stacked_scenes({"C": 1.0}, tr, te) == (tr, te)
    a, b = stacked_scenes({"node_stacking": "forest"}, tr, te)
    assert a[0].node_features.shape == b[0].node_features.shape == (20, 6)
