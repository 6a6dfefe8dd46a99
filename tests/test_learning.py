"""The classifier's learners and oracles: what is certified, and by whom."""

import warnings

import numpy as np
import pytest
from sklearn.svm import LinearSVC

from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
from sklearn_scenecrf._crammer_singer import liblinear_problem
from sklearn_scenecrf.learners import BCFWLearner, OneSlackLearner


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(n_scenes=10, random_state=0)


def _primal(clf, graphs):
    """``1/2 |w|^2 + C mean_i H_i(w)`` with exact loss-augmented inference (the MIP)."""
    from sklearn_scenecrf.inference import get_inference

    jfm = clf.feature_map_
    mip = get_inference("mip")
    Ys = clf._encode([g.labels for g in graphs])
    lu, lc = clf._loss_terms(Ys)
    hinge = []
    for g, Y, u, c in zip(graphs, Ys, lu, lc):
        prep = jfm.prepare(g)
        res = mip(jfm.energy(prep, clf.coef_, unary_extra=u))
        hinge.append(res.objective + c - clf.coef_ @ jfm.psi(prep, Y))
    return 0.5 * clf.coef_ @ clf.coef_ + clf.C * np.mean(hinge)


def test_node_only_is_the_crammer_singer_svm_solved_exactly(graphs):
    train = graphs[:7]
    clf = ParsimoniousMRFClassifier(potentials="node_only", C=1.0, tol=1e-4).fit(train)
    assert clf.learner_ == "crammer_singer"
    assert clf.converged_ and clf.duality_gap_ <= clf.C * clf.tol
    # liblinear on the same problem (rows rescaled by the margins, weighted)
    X = np.vstack([np.hstack([g.node_features, np.ones((g.n_nodes, 1))]) for g in train])
    y = np.searchsorted(clf.classes_, np.concatenate([g.labels for g in train]))
    margin = np.concatenate([np.full(g.n_nodes, 1.0 / g.n_nodes) for g in train])
    Xs, ys, sw = liblinear_problem(X, y, margin, np.full(len(y), clf.C / len(train)))
    ref = LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=1.0, tol=1e-8,
                    max_iter=100000).fit(Xs, ys, sample_weight=sw)
    test = graphs[7:]
    Xt = np.vstack([np.hstack([g.node_features, np.ones((g.n_nodes, 1))]) for g in test])
    pred = np.concatenate(clf.predict(test))
    assert np.mean(clf.classes_[ref.predict(Xt)] == pred) > 0.98


def test_node_only_c_grid_gives_different_models(graphs):
    coefs = [ParsimoniousMRFClassifier(potentials="node_only", C=C).fit(graphs[:7]).coef_
             for C in (0.01, 1.0)]
    assert not np.allclose(coefs[0], coefs[1])


@pytest.mark.parametrize("learner", ["one_slack", "bcfw"])
def test_default_oracles_certify_the_exact_objective(graphs, learner):
    # BCFW needs many passes at a tight tol: a loose one here
    tol = 1e-3 if learner == "one_slack" else 2e-2
    clf = ParsimoniousMRFClassifier(C=1.0, learner=learner, tol=tol, max_iter=3000,
                                    random_state=0).fit(graphs[:6])
    assert clf.converged_
    assert clf.oracles_[-1] == "mip"
    assert 0 <= clf.duality_gap_ <= clf.C * tol
    assert all({"objective", "gap", "seconds"} <= set(h) for h in clf.training_history_)


def test_learners_agree_on_the_optimum(graphs):
    a = ParsimoniousMRFClassifier(C=1.0, tol=1e-4).fit(graphs[:6])
    b = ParsimoniousMRFClassifier(C=1.0, learner=BCFWLearner(tol=1e-2, max_iter=3000,
                                                             random_state=0)).fit(graphs[:6])
    pa, pb = _primal(a, graphs[:6]), _primal(b, graphs[:6])
    # each within its certified gap of the optimum, so within the sum of each other
    assert abs(pa - pb) <= a.duality_gap_ + b.duality_gap_ + 1e-9


def test_an_approximate_oracle_is_not_reported_as_converged(graphs):
    with pytest.warns(UserWarning, match="nothing is certified"):
        clf = ParsimoniousMRFClassifier(C=1.0, train_inference="expansion").fit(graphs[:6])
    assert not clf.converged_


def test_a_learner_object_is_used_as_it_is(graphs):
    learner = OneSlackLearner(tol=1e-2, max_iter=50)
    clf = ParsimoniousMRFClassifier(C=1.0, learner=learner).fit(graphs[:5])
    assert clf.learner_ is learner and clf.converged_


def test_crammer_singer_needs_a_node_only_model(graphs):
    with pytest.raises(ValueError, match="node-only"):
        ParsimoniousMRFClassifier(learner="crammer_singer").fit(graphs[:4])


def test_lp_oracle_certifies_the_relaxation(graphs):
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        clf = ParsimoniousMRFClassifier(C=1.0, train_inference="lp").fit(graphs[:6])
    assert clf.converged_ and clf.oracles_ == ["expansion (batched)", "lp"]
