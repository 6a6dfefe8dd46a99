"""scikit-learn's estimator checks on every estimator the package exports.

:class:`~sklearn_scenecrf.features.QuantileStumpBinner` takes 2-D arrays and
gets scikit-learn's whole suite.  The others take lists of scenes or scene
graphs, and their tags say so (``input_tags.two_d_array=False``), on which
scikit-learn 1.9 runs ``check_estimator_cloneable`` alone: it warns
``SkipTestWarning`` and yields no other check.  To hold them to the rest
anyway, the checks are collected as scikit-learn collects them for a 2-D
estimator of the same class (its ``__sklearn_tags__`` patched while the
decorator runs, at import) and then run on the estimator itself, with its
true tags.  The data-free API checks pass (parameters, cloning, repr, tags,
``NotFittedError`` before fit, sparse input refused by name); every check that
feeds a 2-D array is an expected failure whose reason says why it cannot
apply, strictly (a check that starts to pass fails the run, so that its
entry goes), and what it checks is checked on scenes below.
"""

import importlib
import inspect
import pickle
import re
import warnings
from unittest import mock

import joblib
import numpy as np
import pytest
from sklearn.base import BaseEstimator, clone
from sklearn.ensemble import RandomForestClassifier
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks
from sklearn.utils.validation import check_is_fitted

import sklearn_scenecrf
from sklearn_scenecrf import (
    EdgeGraphBuilder,
    NodeFeaturizer,
    ParsimoniousMRFClassifier,
    SceneGraphBinner,
    SceneGraphStacker,
    SceneSegmenter,
    make_indoor_scenes,
    make_scene_graphs,
)
from sklearn_scenecrf.features import QuantileStumpBinner

pytestmark = pytest.mark.filterwarnings(
    "ignore:the learner stopped:UserWarning", "ignore:the learner did not reach:UserWarning")

#: Estimators whose X is a list of Scene, and a list of SceneGraph.
ON_SCENES = (SceneSegmenter, NodeFeaturizer)
ON_GRAPHS = (EdgeGraphBuilder, SceneGraphBinner, SceneGraphStacker, ParsimoniousMRFClassifier)
ESTIMATORS = [QuantileStumpBinner()] + [cls() for cls in ON_SCENES + ON_GRAPHS]


# -- why the array checks cannot apply ------------------------------------------------
def _on_arrays(what):
    return (f"It {what} a 2-D numeric array, and X here is a list of {{x}}: the estimator "
            "refuses the array with a TypeError naming what it expects, so the check never "
            "gets to what it tests.")


#: Checks of every estimator that feed arrays, with what each does with them.
_ARRAY_CHECKS = {
    "check_fit_score_takes_y": _on_arrays("calls fit and the other methods with (X, y) on"),
    "check_estimators_overwrite_params": _on_arrays("fits on"),
    "check_dont_overwrite_parameters": _on_arrays("fits on"),
    "check_estimators_fit_returns_self": _on_arrays("fits on"),
    "check_readonly_memmap_input": _on_arrays("fits on a read-only memory-mapped"),
    "check_positive_only_tag_during_fit": _on_arrays("fits on iris shifted to negative values,"),
    "check_estimators_dtypes": _on_arrays("fits on float32, int32 and int64 versions of"),
    "check_complex_data": _on_arrays("expects a ValueError naming complex data for"),
    "check_dtype_object": _on_arrays("fits on an object-dtype version of"),
    "check_estimators_empty_data_messages": _on_arrays(
        "expects the messages of zero samples or zero features for"),
    "check_pipeline_consistency": _on_arrays("fits a pipeline on"),
    "check_estimators_nan_inf": _on_arrays("expects a ValueError naming NaN or inf for"),
    "check_estimators_pickle": _on_arrays("fits on"),
    "check_f_contiguous_array_estimator": _on_arrays("fits on a Fortran-ordered"),
    "check_methods_sample_order_invariance": _on_arrays("permutes the rows of"),
    "check_methods_subset_invariance": _on_arrays("takes subsets of the rows of"),
    "check_fit2d_1sample": _on_arrays("fits on a one-row"),
    "check_fit2d_1feature": _on_arrays("fits on a one-column"),
    "check_dict_unchanged": _on_arrays("fits on"),
    "check_fit_idempotent": _on_arrays("fits twice on"),
    "check_fit_check_is_fitted": _on_arrays("fits on"),
    "check_n_features_in": _on_arrays("fits on"),
    "check_fit1d": _on_arrays("expects a ValueError for 1-D X instead of"),
    "check_fit2d_predict1d": _on_arrays("fits on"),
}
_TRANSFORMER_CHECKS = {
    "check_transformer_data_not_an_array": _on_arrays("transforms an array-like wrapper of"),
    "check_transformer_general": _on_arrays("fits and transforms"),
}
_STATELESS_CHECKS = {
    "check_transformers_unfitted_stateless": _on_arrays("transforms, unfitted,"),
}
_CLASSIFIER_CHECKS = {
    "check_classifier_data_not_an_array": _on_arrays("fits on an array-like wrapper of"),
    "check_classifiers_one_label": _on_arrays("fits with one class on"),
    "check_classifiers_classes": _on_arrays("fits with string and integer labels on"),
    "check_classifiers_train": _on_arrays("fits on blobs,"),
    "check_classifiers_regression_target": _on_arrays(
        "expects 'Unknown label type' for continuous y with"),
    "check_classifiers_multilabel_representation_invariance": _on_arrays(
        "fits multi-label indicators of"),
    "check_classifiers_multilabel_output_format_predict": _on_arrays(
        "fits multi-label indicators of"),
    "check_classifiers_multilabel_output_format_predict_proba": _on_arrays(
        "fits multi-label indicators of"),
    "check_classifiers_multilabel_output_format_decision_function": _on_arrays(
        "fits multi-label indicators of"),
    "check_supervised_y_no_nan": _on_arrays("expects a ValueError for a y with NaN after"),
    "check_supervised_y_2d": _on_arrays("fits with a column-vector y on"),
    "check_non_transformer_estimators_n_iter": _on_arrays("fits on iris,"),
}
def expected_failed_checks(estimator):
    """``{check name: why it cannot apply}`` for one estimator."""
    if isinstance(estimator, QuantileStumpBinner):
        return {"check_estimators_empty_data_messages":
                "An X without columns is allowed by design (an edge-feature type may have "
                "none) and gives an output without columns, where the check wants an error."}
    x = "Scene" if isinstance(estimator, ON_SCENES) else "SceneGraph"
    out = dict(_ARRAY_CHECKS)
    if hasattr(estimator, "transform"):
        out |= _TRANSFORMER_CHECKS
        if not estimator.__sklearn_tags__().requires_fit:
            out |= _STATELESS_CHECKS
    if isinstance(estimator, ParsimoniousMRFClassifier):
        out |= _CLASSIFIER_CHECKS
    return {name: reason.format(x=x) for name, reason in out.items()}


def _as_if_on_arrays(cls):
    """Patch ``cls`` while the checks are collected: its tags say X is a 2-D array."""
    original = cls.__sklearn_tags__

    def tags(self):
        t = original(self)
        t.input_tags.two_d_array = True
        return t

    return mock.patch.object(cls, "__sklearn_tags__", tags)


with warnings.catch_warnings(), _as_if_on_arrays(SceneSegmenter), \
        _as_if_on_arrays(NodeFeaturizer), _as_if_on_arrays(EdgeGraphBuilder), \
        _as_if_on_arrays(SceneGraphBinner), _as_if_on_arrays(SceneGraphStacker), \
        _as_if_on_arrays(ParsimoniousMRFClassifier):
    warnings.simplefilter("ignore")
    _CHECKS = parametrize_with_checks(ESTIMATORS, expected_failed_checks=expected_failed_checks,
                                      xfail_strict=True)


def _name(check):
    return getattr(check, "func", check).__name__


@_CHECKS
def test_sklearn_checks(estimator, check):
    try:
        check(estimator)
    except Exception as exc:
        if _name(check) not in expected_failed_checks(estimator):
            raise
        # an expected failure: its message alone (pytest takes half a second to render
        # the whole traceback of one, a hundred and more of them here)
        raise AssertionError(f"{type(exc).__name__}: {exc}") from None


def _refused_as_no_scenes(exc):
    """Whether ``exc`` comes from a TypeError that names Scene or SceneGraph as expected."""
    while exc is not None:
        if isinstance(exc, TypeError) and re.search(r"\bScene(Graph)?\b", str(exc)):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


_EXPECTED = [(est, check) for est, check in (getattr(p, "values", p) for p in _CHECKS.args[1])
             if _name(check) in expected_failed_checks(est)]


@pytest.mark.parametrize("estimator, check", _EXPECTED,
                         ids=[f"{type(e).__name__}-{_name(c)}" for e, c in _EXPECTED])
def test_the_expected_failures_fail_for_the_reason_given(estimator, check):
    # the xfail marks above take any exception: here each must be the one its reason names
    reason = expected_failed_checks(estimator)[_name(check)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(Exception) as info:
            check(estimator)
    if "refuses the array" in reason:
        assert _refused_as_no_scenes(info.value), info.value
    else:  # QuantileStumpBinner on an X without columns
        assert "does not raise" in str(info.value) or "Did not raise" in str(info.value)


def _exported_estimators():
    found = set()
    for module in [sklearn_scenecrf] + [importlib.import_module(f"sklearn_scenecrf.{s}")
                                        for s in sklearn_scenecrf._SUBPACKAGES if s != "cli"]:
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name)
            if inspect.isclass(obj) and issubclass(obj, BaseEstimator):
                found.add(obj)
    return found


def test_every_exported_estimator_is_checked():
    assert _exported_estimators() == {type(e) for e in ESTIMATORS}


def test_the_scene_estimators_tags_say_what_they_take():
    for est in ESTIMATORS[1:]:
        tags = est.__sklearn_tags__()
        assert not tags.input_tags.two_d_array and not tags.input_tags.sparse
        assert not tags.target_tags.required  # the graphs carry their labels
        if tags.transformer_tags is not None:
            assert tags.transformer_tags.preserves_dtype == []  # scenes or graphs out
    assert not SceneSegmenter().__sklearn_tags__().requires_fit  # stateless
    clf = ParsimoniousMRFClassifier().__sklearn_tags__()
    assert clf.estimator_type == "classifier" and clf.classifier_tags.multi_label
    assert QuantileStumpBinner().__sklearn_tags__().input_tags.two_d_array


def test_scikit_learn_alone_would_run_only_the_clone_check():
    # what the collection above works around; if scikit-learn starts running checks on
    # non-array estimators, the patching can go
    from sklearn.utils.estimator_checks import estimator_checks_generator

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for est in ESTIMATORS[1:]:
            names = [c.func.__name__ for _, c in estimator_checks_generator(est)]
            assert names == ["check_estimator_cloneable"]
    # and the patched collection gives them the rest
    collected = {(type(est).__name__, _name(check))
                 for est, check in (getattr(p, "values", p) for p in _CHECKS.args[1])}
    assert ("SceneSegmenter", "check_no_attributes_set_in_init") in collected
    assert ("ParsimoniousMRFClassifier", "check_estimators_unfitted") in collected
    assert len(collected) > 250


# -- the array checks' substance, on scenes ---------------------------------------------
@pytest.fixture(scope="module")
def cases():
    """Per estimator class: a fast instance and what it is fitted on."""
    scenes = make_indoor_scenes(3, kind="office", image_size=(48, 36), n_views=2,
                                random_state=0)
    seg = SceneSegmenter(radius=0.06, voxel_size=0.015, min_size=20)
    segmented = seg.fit_transform(scenes)
    nodes = NodeFeaturizer().fit_transform(segmented)
    edges = EdgeGraphBuilder(context_range=0.3).fit_transform(nodes)
    graphs = make_scene_graphs(n_scenes=4, random_state=0)
    return {
        SceneSegmenter: (seg, scenes),
        NodeFeaturizer: (NodeFeaturizer(), segmented),
        EdgeGraphBuilder: (EdgeGraphBuilder(context_range=0.3), nodes),
        SceneGraphBinner: (SceneGraphBinner(n_bins=3), edges),
        SceneGraphStacker: (SceneGraphStacker(RandomForestClassifier(n_estimators=5,
                                                                     random_state=0),
                                              cv=2), graphs),
        ParsimoniousMRFClassifier: (ParsimoniousMRFClassifier(
            C=1.0, train_inference="qpbo_complete", inference="qpbo_complete", tol=0.1,
            max_iter=15), graphs),
    }


def _output(est, X):
    """What the fitted estimator gives for X, comparable with joblib.hash."""
    out = est.predict(X) if hasattr(est, "predict") else est.transform(X)
    return [joblib.hash(o) for o in out]


SCENE_ESTIMATORS = ON_SCENES + ON_GRAPHS


@pytest.mark.parametrize("cls", SCENE_ESTIMATORS, ids=lambda c: c.__name__)
def test_fit_returns_self_and_touches_no_parameter(cases, cls):
    # check_estimators_fit_returns_self, _overwrite_params, _dont_overwrite_parameters
    est, X = cases[cls]
    est = clone(est)
    before = joblib.hash(est.get_params())
    public = {k for k in vars(est) if not k.startswith("_")}
    assert est.fit(X) is est
    assert joblib.hash(est.get_params()) == before
    added = {k for k in vars(est) if not k.startswith("_")} - public
    assert added and all(k.endswith("_") for k in added), added
    check_is_fitted(est)  # check_fit_check_is_fitted


@pytest.mark.parametrize("cls", SCENE_ESTIMATORS, ids=lambda c: c.__name__)
def test_unfitted_clone_refuses_or_is_stateless(cases, cls):
    est, X = cases[cls]
    method = "predict" if hasattr(est, "predict") else "transform"
    if est.__sklearn_tags__().requires_fit:
        with pytest.raises(NotFittedError):
            getattr(clone(est), method)(X)
    else:  # check_transformers_unfitted_stateless
        assert _output(clone(est), X) == _output(clone(est).fit(X), X)


@pytest.mark.parametrize("cls", SCENE_ESTIMATORS, ids=lambda c: c.__name__)
def test_refit_pickle_and_subsets_give_the_same_output(cases, cls):
    # check_fit_idempotent, check_estimators_pickle, check_methods_subset_invariance,
    # check_methods_sample_order_invariance, check_dict_unchanged
    est, X = cases[cls]
    a = clone(est).fit(X)
    state = joblib.hash(vars(a))
    want = _output(a, X)
    assert joblib.hash(vars(a)) == state  # predicting or transforming changed nothing
    assert _output(a, X) == want
    assert _output(clone(est).fit(X), X) == want
    assert _output(pickle.loads(pickle.dumps(a)), X) == want
    assert [_output(a, [x])[0] for x in X] == want  # scene by scene
    assert _output(a, X[::-1]) == want[::-1]


@pytest.mark.parametrize("cls", [SceneGraphBinner, SceneGraphStacker,
                                 ParsimoniousMRFClassifier], ids=lambda c: c.__name__)
def test_n_features_in_is_the_node_features_and_is_enforced(cases, cls):
    # check_n_features_in and check_n_features_in_after_fitting, for scene graphs
    est, X = cases[cls]
    est = clone(est).fit(X)
    d = X[0].node_features.shape[1]
    assert est.n_features_in_ == d
    fewer = [g.__class__(g.node_features[:, :-1], edges=g.edges, edge_features=g.edge_features,
                         labels=g.labels) for g in X]
    method = est.predict if hasattr(est, "predict") else est.transform
    with pytest.raises(ValueError, match=f"{d - 1}.*{d}"):
        method(fewer)


@pytest.mark.parametrize("cls", SCENE_ESTIMATORS, ids=lambda c: c.__name__)
def test_an_array_is_refused_by_name(cases, cls):
    est, _ = cases[cls]
    what = "Scene" if cls in ON_SCENES else "SceneGraph"
    with pytest.raises(TypeError, match=f"must be a list of {what}"):
        clone(est).fit(np.ones((10, 3)))
