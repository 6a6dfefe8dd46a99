"""Model selection over scenes: scene_scorer and cross_val_predict_scenes."""

import pickle
import warnings

import joblib
import numpy as np
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.metrics import (
    accuracy_score,
    balanced_accuracy_score,
    check_scoring,
    f1_score,
    recall_score,
)
from sklearn.model_selection import (
    GridSearchCV,
    GroupKFold,
    KFold,
    ShuffleSplit,
    cross_val_predict,
    cross_validate,
)

from sklearn_scenecrf import (
    ParsimoniousMRFClassifier,
    SceneGraph,
    labelling_scores,
    make_indoor_scenes,
    make_scene_graphs,
    make_scene_pipeline,
)
from sklearn_scenecrf.model import cross_val_predict_scenes, scene_scorer


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(n_scenes=12, random_state=0)


@pytest.fixture(scope="module")
def groups():
    return np.arange(12) // 2  # two scans of every room


def node_only(**kw):
    return ParsimoniousMRFClassifier(potentials="node_only", **kw)


@pytest.fixture(scope="module")
def fitted(graphs):
    return node_only(C=0.1).fit(graphs[:6])


class FixedLabeller(ClassifierMixin, BaseEstimator):
    """Predicts what it is given, scene by scene; counts its predict calls."""

    def __init__(self, predictions=None):
        self.predictions = predictions

    def fit(self, X, y=None):
        self.classes_ = np.unique(np.concatenate([np.ravel(p) for p in self.predictions]))
        self.n_predict_ = 0
        return self

    def predict(self, X):
        self.n_predict_ += 1
        assert len(X) == len(self.predictions)
        return [np.asarray(p) for p in self.predictions]


class CentroidLabeller(ClassifierMixin, BaseEstimator):
    """Nearest class mean of the node features; decision_function per scene."""

    def fit(self, X, y=None):
        labels = np.concatenate([g.labels for g in X] if y is None else list(y))
        F = np.vstack([g.node_features for g in X])
        self.classes_ = np.unique(labels)
        self.means_ = np.array([F[labels == c].mean(0) for c in self.classes_])
        return self

    def decision_function(self, X):
        return [-((g.node_features[:, None, :] - self.means_) ** 2).sum(-1) for g in X]

    def predict(self, X):
        return [self.classes_[np.argmax(s, axis=1)] for s in self.decision_function(X)]


def flat(arrays):
    return np.concatenate([np.asarray(a) for a in arrays])


# -- why a plain string does not do (the claim of docs/user_guide/model_selection.rst) --

@pytest.mark.filterwarnings("ignore:F-score is ill-defined")
def test_plain_string_scorers_cannot_score_scenes(graphs):
    clf = node_only()
    # y=None: scikit-learn calls scorer(estimator, X_test), and a named scorer needs y_true
    with pytest.raises(TypeError, match="y_true"):
        cross_validate(clf, graphs[:6], cv=KFold(2), scoring="f1_macro", error_score="raise")
    # y per scene, scenes of different sizes: a ragged list is an "unknown" target
    assert len({g.n_nodes for g in graphs[:6]}) > 1
    with pytest.raises(ValueError, match="unknown"):
        cross_validate(clf, graphs[:6], [g.labels for g in graphs[:6]], cv=KFold(2),
                       scoring="f1_macro", error_score="raise")
    # as many segments in every scene: the list reads as one output per segment position,
    # and the figure is not the macro F1 of the segments
    equal = [SceneGraph(g.node_features[:4], labels=np.array([0, 1, 0, 1])) for g in graphs]
    preds = [np.array([0, 1, 1, 1])] * len(equal)
    est = FixedLabeller(preds[:6]).fit(equal[:6])
    y = [g.labels for g in equal[:6]]
    wrong = check_scoring(est, "f1_macro")(est, equal[:6], y)
    right = f1_score(flat(y), flat(preds[:6]), average="macro")
    assert wrong != pytest.approx(right)
    assert scene_scorer("f1_macro")(est, equal[:6]) == pytest.approx(right)
    # and cross_val_predict concatenates the folds' ragged predictions into one array
    with pytest.raises(ValueError):
        cross_val_predict(clf, graphs[:6], cv=KFold(2))


# -- the acceptance case of issue 33 ------------------------------------------------------

def test_grid_search_over_C_with_f1_macro_gives_finite_scores_that_differ(graphs, groups):
    pipe = make_scene_pipeline(bins="passthrough", mrf__potentials="node_only")[3:]
    assert [name for name, _ in pipe.steps] == ["bins", "mrf"]
    search = GridSearchCV(pipe, {"mrf__C": [0.1, 1, 10]}, scoring=scene_scorer("f1_macro"),
                          cv=GroupKFold(3), error_score="raise")
    search.fit(graphs, groups=groups)
    scores = search.cv_results_["mean_test_score"]
    assert np.all(np.isfinite(scores)) and np.all((scores > 0) & (scores <= 1))
    assert len(set(np.round(scores, 6))) > 1  # C matters on these scenes
    assert search.best_params_ == {"mrf__C": [0.1, 1, 10][int(np.argmax(scores))]}
    assert search.best_score_ == pytest.approx(scores.max())
    # every split's figure is the macro F1 of that split's test segments, by hand
    for k, (train, test) in enumerate(GroupKFold(3).split(graphs, groups=groups)):
        model = clone(pipe).set_params(mrf__C=0.1).fit([graphs[i] for i in train])
        test_graphs = [graphs[i] for i in test]
        want = f1_score(flat(g.labels for g in test_graphs), flat(model.predict(test_graphs)),
                        average="macro")
        assert search.cv_results_[f"split{k}_test_score"][0] == pytest.approx(want)


# -- the figure is the metric of the flattened segments ------------------------------------

@pytest.mark.parametrize("name, metric", [
    ("accuracy", accuracy_score),
    ("balanced_accuracy", balanced_accuracy_score),
    ("f1_macro", lambda t, p: f1_score(t, p, average="macro")),
    ("f1_weighted", lambda t, p: f1_score(t, p, average="weighted")),
    ("recall_macro", lambda t, p: recall_score(t, p, average="macro")),
] + [(k, lambda t, p, k=k: labelling_scores(t, p)[k]) for k in (
    "micro_precision", "micro_recall", "macro_precision", "macro_recall")])
def test_scorer_equals_the_metric_of_all_test_segments(fitted, graphs, name, metric):
    test = graphs[6:]
    y_true, y_pred = flat(g.labels for g in test), flat(fitted.predict(test))
    assert (y_true != y_pred).any()  # not a perfect model: the figures differ
    assert scene_scorer(name)(fitted, test) == pytest.approx(metric(y_true, y_pred))


def test_metric_callable_with_kwargs_and_sign(fitted, graphs):
    test = graphs[6:]
    y_true, y_pred = flat(g.labels for g in test), flat(fitted.predict(test))
    want = f1_score(y_true, y_pred, average="micro")
    assert scene_scorer(f1_score, average="micro")(fitted, test) == pytest.approx(want)
    loss = scene_scorer(f1_score, greater_is_better=False, average="micro")
    assert loss(fitted, test) == pytest.approx(-want)
    assert repr(loss) == "scene_scorer(f1_score, greater_is_better=False, average='micro')"
    assert repr(scene_scorer("f1_macro")) == "scene_scorer('f1_macro')"


def test_scoring_none_is_the_estimators_micro_accuracy(fitted, graphs):
    own = check_scoring(fitted, None)(fitted, graphs[6:])
    assert own == pytest.approx(fitted.score(graphs[6:]))
    assert own == pytest.approx(scene_scorer("accuracy")(fitted, graphs[6:]))


def test_y_given_per_scene_or_read_from_the_graphs(fitted, graphs):
    test = graphs[6:]
    bare = [SceneGraph(g.node_features, g.edges, g.edge_features) for g in test]
    y = [g.labels for g in test]
    scorer = scene_scorer("balanced_accuracy")
    assert scorer(fitted, bare, y) == pytest.approx(scorer(fitted, test))
    with pytest.raises(ValueError, match="carries no labels"):
        scorer(fitted, bare)
    # a y that is not the truth changes the figure: y, not the graphs' labels, is used
    shifted = [np.roll(v, 1) for v in y]
    assert scorer(fitted, test, shifted) != pytest.approx(scorer(fitted, test))


# -- segments without ground truth ----------------------------------------------------------

@pytest.mark.parametrize("kind", ["int", "str"])
def test_segments_without_true_label_are_left_out(kind):
    y = [np.array([0, 1, 2, -1, -1]), np.array([2, 2, -1])]
    pred = [np.array([0, 1, 1, 2, 2]), np.array([2, 0, 0])]
    if kind == "str":  # "" as segment_labels gives it, "unlabelled" is reserved
        names = np.array(["a", "b", "c"])
        y = [np.where(v < 0, "", names[v]).astype("<U10") for v in y]
        y[1][2] = "unlabelled"
        pred = [names[v] for v in pred]
    est = FixedLabeller(pred).fit(None)
    graphs = [SceneGraph(np.zeros((len(v), 1)), labels=v) for v in y]
    kept = [np.array([True, True, True, False, False]), np.array([True, True, False])]
    yt = flat(v[k] for v, k in zip(y, kept))
    yp = flat(v[k] for v, k in zip(pred, kept))
    assert len(yt) == 5
    for name, metric in (("accuracy", accuracy_score),
                         ("f1_macro", lambda t, p: f1_score(t, p, average="macro"))):
        got = scene_scorer(name)(est, graphs)
        assert got == pytest.approx(metric(yt, yp))
        assert got != pytest.approx(metric(flat(y), flat(pred)))  # not all segments
    with pytest.raises(ValueError, match="nothing to score"):
        scene_scorer("accuracy")(FixedLabeller(pred[1:]).fit(None), [
            SceneGraph(np.zeros((3, 1)), labels=np.full(3, -1 if kind == "int" else ""))])


def test_segments_the_backend_left_unlabelled_count_as_wrong():
    est = FixedLabeller([np.array([0, -1, 1, -1])]).fit(None)
    graphs = [SceneGraph(np.zeros((4, 1)), labels=[0, 1, 1, 0])]
    assert scene_scorer("accuracy")(est, graphs) == pytest.approx(0.5)
    # the paper's micro precision counts the labelled ones only
    assert scene_scorer("micro_precision")(est, graphs) == pytest.approx(1.0)
    assert scene_scorer("micro_recall")(est, graphs) == pytest.approx(0.5)


def test_attribute_matrices_are_stacked():
    A = [np.array([[1, 0], [1, 1]]), np.array([[0, 1]])]
    P = [np.array([[1, 0], [0, 1]]), np.array([[1, 1]])]
    est = FixedLabeller(P).fit(None)
    graphs = [SceneGraph(np.zeros((len(a), 1)), attributes=a) for a in A]
    want = f1_score(np.vstack(A), np.vstack(P), average="macro")
    assert scene_scorer("f1_macro")(est, graphs) == pytest.approx(want)


# -- several figures -------------------------------------------------------------------------

def test_multi_metric_scorer_predicts_once_and_matches_single_scorers(fitted, graphs):
    test = graphs[6:]
    pred = fitted.predict(test)
    est = FixedLabeller(pred).fit(None)
    both = scene_scorer(["accuracy", "f1_macro", "macro_recall"])
    got = both(est, test)
    assert est.n_predict_ == 1
    assert list(got) == ["accuracy", "f1_macro", "macro_recall"]
    for name, value in got.items():
        assert value == pytest.approx(scene_scorer(name)(fitted, test))
    named = scene_scorer({"f1": "f1_macro", "f1_micro": f1_score}, average="micro")
    got = named(fitted, test)
    assert got["f1"] == pytest.approx(scene_scorer("f1_macro")(fitted, test))
    assert got["f1_micro"] == pytest.approx(scene_scorer("accuracy")(fitted, test))
    # scikit-learn's own dict of scorers works too, predicting once per scorer
    multi = check_scoring(fitted, {"acc": scene_scorer("accuracy"),
                                   "f1": scene_scorer("f1_macro")})
    est = FixedLabeller(pred).fit(None)
    assert multi(est, test) == pytest.approx(
        {"acc": both(fitted, test)["accuracy"], "f1": both(fitted, test)["f1_macro"]})
    assert est.n_predict_ == 2


def test_multi_metric_in_cross_validate_and_grid_search(graphs, groups):
    scoring = scene_scorer(["accuracy", "f1_macro"])
    res = cross_validate(node_only(), graphs, cv=GroupKFold(3), groups=groups,
                         scoring=scoring, error_score="raise")
    single = cross_validate(node_only(), graphs, cv=GroupKFold(3), groups=groups,
                            scoring=scene_scorer("f1_macro"), error_score="raise")
    np.testing.assert_allclose(res["test_f1_macro"], single["test_score"])
    own = cross_validate(node_only(), graphs, cv=GroupKFold(3), groups=groups)
    np.testing.assert_allclose(res["test_accuracy"], own["test_score"])
    search = GridSearchCV(node_only(), {"C": [0.1, 10]}, scoring=scoring, refit="f1_macro",
                          cv=GroupKFold(3))
    search.fit(graphs, groups=groups)
    f1 = search.cv_results_["mean_test_f1_macro"]
    assert np.all(np.isfinite(f1)) and np.all(np.isfinite(search.cv_results_[
        "mean_test_accuracy"]))
    assert search.best_params_ == {"C": [0.1, 10][int(np.argmax(f1))]}


def test_check_scoring_returns_the_scorer_which_pickles(fitted, graphs):
    scorer = scene_scorer("f1_macro")
    assert check_scoring(fitted, scorer) is scorer
    value = check_scoring(fitted, scorer)(fitted, graphs[6:])
    assert 0 < value < 1
    # worker processes of n_jobs receive the scorer pickled
    for s in (scorer, scene_scorer(["accuracy", "micro_recall"])):
        assert pickle.loads(pickle.dumps(s))(fitted, graphs[6:]) == pytest.approx(
            s(fitted, graphs[6:]))


# -- bad names and inputs --------------------------------------------------------------------

@pytest.mark.parametrize("scoring, kw, exc, match", [
    ("f1_macor", {}, ValueError, "unknown scoring 'f1_macor'"),
    ("roc_auc", {}, ValueError, "does not score predicted labels"),
    ("neg_log_loss", {}, ValueError, "does not score predicted labels"),
    ("accuracy", {"normalize": False}, TypeError, "takes none"),
    ("accuracy", {"greater_is_better": False}, ValueError, "fixed"),
    (f1_score, {"greater_is_better": "yes"}, TypeError, "True or False"),
    (3, {}, TypeError, "must be a scorer name"),
    (b"accuracy", {}, TypeError, "bytes"),
    ([], {}, ValueError, "empty"),
    (["accuracy", "accuracy"], {}, ValueError, "twice"),
    ([f1_score], {}, TypeError, "names only"),
    ({"a": 3}, {}, TypeError, r"scoring\['a'\]"),
    ({1: "accuracy"}, {}, TypeError, "keys"),
    (["accuracy"], {"average": "macro"}, TypeError, "names only"),
])
def test_bad_scoring_is_refused(scoring, kw, exc, match):
    with pytest.raises(exc, match=match):
        scene_scorer(scoring, **kw)


def test_bad_data_at_score_time(fitted, graphs):
    scorer = scene_scorer("accuracy")
    test = graphs[6:8]
    with pytest.raises(ValueError, match="y has 1 scenes but the estimator predicted 2"):
        scorer(fitted, test, [test[0].labels])
    with pytest.raises(ValueError, match="scene 1"):
        scorer(fitted, test, [test[0].labels, test[1].labels[:-1]])
    assert fitted.classes_.dtype.kind == "U"
    with pytest.raises(TypeError, match="number labels and the predictions string"):
        scorer(fitted, test, [np.zeros(g.n_nodes, int) for g in test])
    scenes = make_indoor_scenes(1, image_size=(40, 30), n_views=1, random_state=0)
    with pytest.raises(ValueError, match="receives a Scene"):
        scorer(FixedLabeller([np.zeros(3)]).fit(None), scenes)


# -- cross_val_predict_scenes ---------------------------------------------------------------

def by_hand(estimator, X, y, splits, method="predict"):
    out = [None] * len(X)
    for train, test in splits:
        model = clone(estimator).fit([X[i] for i in train],
                                     None if y is None else [y[i] for i in train])
        for i, p in zip(test, getattr(model, method)([X[i] for i in test])):
            out[i] = p
    return out


def test_cross_val_predict_scenes_equals_folds_fitted_by_hand(graphs, groups):
    cv = GroupKFold(3)
    got = cross_val_predict_scenes(node_only(), graphs, cv=cv, groups=groups)
    want = by_hand(node_only(), graphs, None, list(cv.split(graphs, groups=groups)))
    assert len(got) == len(graphs)
    for g, p, w in zip(graphs, got, want):
        assert p.shape == (g.n_nodes,)
        np.testing.assert_array_equal(p, w)
    # a scene predicted by a model that saw it would be labelled better than this
    seen = node_only().fit(graphs).predict(graphs)
    assert not all(np.array_equal(a, b) for a, b in zip(got, seen))
    # y given, parallel folds, shuffled splits: the same per-scene outputs in X's order
    y = [g.labels for g in graphs]
    bare = [SceneGraph(g.node_features, g.edges, g.edge_features) for g in graphs]
    with joblib.parallel_config(backend="threading"):  # the parallel path, without processes
        par = cross_val_predict_scenes(node_only(), bare, y, cv=cv, groups=groups, n_jobs=2)
    for p, w in zip(par, got):
        np.testing.assert_array_equal(p, w)
    shuffled = KFold(4, shuffle=True, random_state=0)
    got = cross_val_predict_scenes(node_only(), graphs, cv=shuffled)
    want = by_hand(node_only(), graphs, None, list(shuffled.split(graphs)))
    for p, w in zip(got, want):
        np.testing.assert_array_equal(p, w)


def test_cross_val_predict_scenes_passes_fit_params():
    class Recorder(BaseEstimator):
        def fit(self, X, y=None, scene_weight=None, tag=None):
            self.weight_, self.tag_ = sum(scene_weight), tag
            return self

        def predict(self, X):
            return [np.full(g.n_nodes, self.weight_) for g in X]

    X = [SceneGraph(np.zeros((1, 1)), labels=[0]) for _ in range(4)]
    splits = [([0, 1, 2], [3]), ([3], [0, 1, 2])]
    out = cross_val_predict_scenes(Recorder(), X, cv=splits,
                                   params={"scene_weight": [10, 11, 12, 13], "tag": "t"})
    # per-scene values indexed by the training scenes of each fold
    assert [int(o[0]) for o in out] == [13, 13, 13, 33]


def test_cross_val_predict_scenes_refuses_what_is_no_partition(graphs):
    with pytest.raises(ValueError, match="partition the scenes"):
        cross_val_predict_scenes(node_only(), graphs,
                                 cv=ShuffleSplit(2, test_size=0.25, random_state=0))
    overlapping = [(np.arange(6, 12), np.arange(0, 7)), (np.arange(0, 6), np.arange(6, 12))]
    with pytest.raises(ValueError, match=r"0 scene\(s\) are in no test set \[\] and 1 in "
                                         r"several \[6\]"):
        cross_val_predict_scenes(node_only(), graphs, cv=overlapping)
    # twelve test entries for twelve scenes, still no partition: 5 twice, 11 never
    swapped = [(np.arange(6, 12), np.array([0, 1, 2, 3, 4, 5, 5])),
               (np.arange(6), np.arange(6, 11))]
    with pytest.raises(ValueError, match=r"1 scene\(s\) are in no test set \[11\] and 1 in"):
        cross_val_predict_scenes(node_only(), graphs, cv=swapped)
    with pytest.raises(ValueError, match="method must be one of"):
        cross_val_predict_scenes(node_only(), graphs, method="predict_proba")
    with pytest.raises(ValueError, match="has no decision_function"):
        cross_val_predict_scenes(FixedLabeller(), graphs, method="decision_function")
    with pytest.raises(ValueError, match="y has 2 label arrays"):
        cross_val_predict_scenes(node_only(), graphs, [g.labels for g in graphs[:2]])
    with pytest.raises(ValueError, match="flat array"):
        cross_val_predict_scenes(node_only(), graphs, np.zeros(40, int))
    with pytest.raises(ValueError, match="groups has 3"):
        cross_val_predict_scenes(node_only(), graphs, groups=[0, 1, 2])
    with pytest.raises(TypeError, match="sequence of scenes"):
        cross_val_predict_scenes(node_only(), iter(graphs))
    with pytest.raises(TypeError, match="params must be a dict"):
        cross_val_predict_scenes(node_only(), graphs, params=[1])


def test_decision_function_columns_are_matched_across_folds():
    rng = np.random.default_rng(0)
    graphs = [SceneGraph(rng.normal(size=(3, 2)) + k, labels=np.full(3, k)) for k in range(3)]
    graphs += [SceneGraph(rng.normal(size=(3, 2)) + k, labels=np.full(3, k)) for k in range(3)]
    groups = [0, 1, 2, 0, 1, 2]  # every fold's training scenes lack one class
    cv = GroupKFold(3)
    with pytest.warns(RuntimeWarning, match="lack classes"):
        got = cross_val_predict_scenes(CentroidLabeller(), graphs, cv=cv, groups=groups,
                                       method="decision_function")
    lowest = np.finfo(float).min
    for train, test in cv.split(graphs, groups=groups):
        model = CentroidLabeller().fit([graphs[i] for i in train])
        for i in test:
            [want] = model.decision_function([graphs[i]])
            absent = np.setdiff1d([0, 1, 2], model.classes_)
            assert got[i].shape == (3, 3)
            np.testing.assert_array_equal(got[i][:, model.classes_], want)
            assert np.all(got[i][:, absent] == lowest)
    # every class in every training fold: the matrices as the folds gave them, no warning
    graphs2 = graphs[:3] * 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        got = cross_val_predict_scenes(CentroidLabeller(), graphs2, cv=[
            ([0, 1, 2], [3, 4, 5]), ([3, 4, 5], [0, 1, 2])], method="decision_function")
    want = by_hand(CentroidLabeller(), graphs2, None,
                   [([0, 1, 2], [3, 4, 5]), ([3, 4, 5], [0, 1, 2])], "decision_function")
    for p, w in zip(got, want):
        np.testing.assert_array_equal(p, w)


@pytest.mark.skipif(not hasattr(ParsimoniousMRFClassifier, "decision_function"),
                    reason="ParsimoniousMRFClassifier has no decision_function yet")
def test_decision_function_of_the_classifier(graphs, groups):
    cv = GroupKFold(3)
    got = cross_val_predict_scenes(node_only(), graphs, cv=cv, groups=groups,
                                   method="decision_function")
    want = by_hand(node_only(), graphs, None, list(cv.split(graphs, groups=groups)),
                   "decision_function")
    for g, p, w in zip(graphs, got, want):
        assert len(p) == g.n_nodes
        np.testing.assert_allclose(p, w)


# -- the whole product, from point clouds ----------------------------------------------------

def test_scans_through_the_pipeline():
    scenes = make_indoor_scenes(6, kind="office", image_size=(80, 60), n_views=4,
                                random_state=0)
    pipe = make_scene_pipeline(segment__min_size=50, edges__context_range=0.3,
                               bins__n_bins=5, mrf__potentials="node_only")
    rooms = np.arange(6) // 3
    cv = GroupKFold(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # classes a training fold lacks
        res = cross_validate(pipe, scenes, cv=cv, groups=rooms,
                             scoring=scene_scorer(["accuracy", "f1_macro"]),
                             error_score="raise", return_estimator=True)
        pred = cross_val_predict_scenes(pipe, scenes, cv=cv, groups=rooms)
        for k, ((_, test), model) in enumerate(zip(cv.split(scenes, groups=rooms),
                                                   res["estimator"])):
            test_scenes = [scenes[i] for i in test]
            # the segments' labels come from the front end, as the pipeline's score has them
            assert res["test_accuracy"][k] == pytest.approx(model.score(test_scenes))
            graphs = model[:-1].transform(test_scenes)
            for i, g, p in zip(test, graphs, model.predict(test_scenes)):
                assert pred[i].shape == (g.n_nodes,)
                np.testing.assert_array_equal(pred[i], p)
            want = f1_score(flat(g.labels for g in graphs), flat(pred[i] for i in test),
                            average="macro")
            assert 0 < want < 1
            assert res["test_f1_macro"][k] == pytest.approx(want)
