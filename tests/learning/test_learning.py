"""The classifier's learners and oracles: what is certified, and by whom."""

import warnings

import numpy as np
import pytest
from sklearn.svm import LinearSVC

from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
from sklearn_scenecrf.learning import BCFWLearner, OneSlackLearner
from sklearn_scenecrf.learning._crammer_singer import liblinear_problem


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(n_scenes=10, random_state=0)


@pytest.fixture(scope="module")
def optimum(graphs):
    """The exact objective on ``graphs[:6]`` (C=1) at a tightly certified fit: within 1e-5."""
    ref = ParsimoniousMRFClassifier(C=1.0, tol=1e-5, max_iter=3000,
                                    random_state=0).fit(graphs[:6])
    assert ref.converged_ and ref.duality_gap_ <= 1e-5
    return _primal(ref, graphs[:6]), ref.duality_gap_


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


@pytest.mark.parametrize("learner", ["auto", "multi_plane", "one_slack", "bcfw"])
def test_default_oracles_certify_the_exact_objective(graphs, optimum, learner):
    # BCFW needs many passes at a tight tol: a loose one here
    tol = 2e-2 if learner == "bcfw" else 1e-3
    clf = ParsimoniousMRFClassifier(C=1.0, learner=learner, tol=tol, max_iter=3000,
                                    random_state=0).fit(graphs[:6])
    assert clf.converged_
    assert clf.oracles_ == ["mplp (compiled, bounded)",
                            "mplp (compiled, bounded) + mip where its bound is loose"]
    if learner == "auto":
        assert type(clf.learner_).__name__ == "MultiPlaneLearner"
    # the certificate holds for the exact objective, computed independently (MIP on every
    # scene): P(w) - OPT <= gap, and OPT <= P(w_ref) of the tight fit, so P(w) - P(w_ref)
    # <= gap too; nothing is below OPT >= P(w_ref) - gap_ref
    p_ref, gap_ref = optimum
    p = _primal(clf, graphs[:6])
    slack = 1e-6 * max(1.0, abs(p_ref))  # the MIP's relative gap
    assert p - p_ref <= clf.duality_gap_ + slack
    assert p >= p_ref - gap_ref - slack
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


def _oracle_parts(graphs, C=1.0):
    clf = ParsimoniousMRFClassifier(C=C, max_iter=2, tol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clf.fit(graphs)
    jfm = clf.feature_map_
    preps = [jfm.prepare(g) for g in graphs]
    Ys = clf._encode([g.labels for g in graphs])
    lu, lc = clf._loss_terms(Ys)
    return clf, jfm, preps, lu, lc


def test_mplp_oracle_bounds_hold_and_meet_the_mip_where_it_says_optimal(graphs):
    from sklearn_scenecrf.inference import get_inference
    from sklearn_scenecrf.learning import MPLPOracle

    clf, jfm, preps, lu, lc = _oracle_parts(graphs[:6])
    rng = np.random.default_rng(0)
    mip = get_inference("mip")
    oracle = MPLPOracle(jfm, preps, lu, lc, atol=1e-9)
    for w in (clf.coef_, clf.coef_ + 0.05 * rng.normal(size=clf.coef_.shape)):
        a = oracle(w)
        value = a.loss + a.psi @ w
        for i, p in enumerate(preps):
            opt = mip(jfm.energy(p, w, unary_extra=lu[i])).objective + lc[i]
            assert value[i] <= opt + 1e-7 * max(1.0, abs(opt))
            assert a.upper[i] >= opt - 1e-7 * max(1.0, abs(opt))
            if a.optimal[i]:
                assert value[i] == pytest.approx(opt, abs=1e-7 * max(1.0, abs(opt)))


def test_certifying_oracle_asks_the_exact_one_only_where_the_bound_is_loose(graphs):
    from sklearn_scenecrf.learning import CertifyingOracle, MPLPOracle, Oracle, OracleAnswer

    clf, jfm, preps, lu, lc = _oracle_parts(graphs[:6])
    base = MPLPOracle(jfm, preps, lu, lc, atol=1e-9, max_sweeps=0)  # bounds of no sweeps

    class Spy(Oracle):
        name, exact = "spy", True
        asked = []

        def _solve(self, w, samples):
            self.asked.append(list(samples))
            a = base(w, samples)  # a stand-in: claims its answers optimal
            return OracleAnswer(a.psi, a.loss, np.ones(len(samples), dtype=bool))

    cert = CertifyingOracle(base, Spy(), atol=1e-6)
    w = clf.coef_
    ref = base(w)
    loose = np.flatnonzero(ref.upper - (ref.loss + ref.psi @ w) > 1e-6)
    out = cert(w)
    assert Spy.asked == ([loose.tolist()] if len(loose) else [])
    assert out.optimal[loose].all()
    assert cert.n_exact == len(loose)


def test_certifying_oracle_gives_up_on_scenes_the_exact_one_cannot_prove(graphs):
    from sklearn_scenecrf.learning import CertifyingOracle, MPLPOracle, Oracle, OracleAnswer

    clf, jfm, preps, lu, lc = _oracle_parts(graphs[:6])
    base = MPLPOracle(jfm, preps, lu, lc, atol=1e-9, max_sweeps=0)

    class TimedOut(Oracle):
        name, exact = "timed out", True
        asked = []

        def _solve(self, w, samples):
            self.asked.append(list(samples))
            a = base(w, samples)
            # proves nothing, but bounds the maximum by the MPLP bound plus 1
            return OracleAnswer(a.psi, a.loss, np.zeros(len(samples), dtype=bool),
                                a.upper + 1.0)

    cert = CertifyingOracle(base, TimedOut(), atol=1e-6)
    w = clf.coef_
    first = cert(w)
    if not TimedOut.asked:
        pytest.skip("every bound was tight: nothing to give up on")
    assert cert.gave_up == set(TimedOut.asked[0])
    # the looser bound of the stopped search is not taken; the scene keeps MPLP's
    ref = base(w)
    np.testing.assert_allclose(first.upper, np.maximum(ref.upper, ref.loss + ref.psi @ w))
    cert(w)
    assert len(TimedOut.asked) == 1  # not asked again


def test_certifying_oracle_first_tightens_the_loose_scenes_by_triangles(graphs):
    from sklearn_scenecrf.inference import get_inference
    from sklearn_scenecrf.learning import CertifyingOracle, MPLPOracle, Oracle, OracleAnswer

    clf, jfm, preps, lu, lc = _oracle_parts(graphs[:6])
    mip = get_inference("mip")
    w = clf.coef_
    asked = {}
    for tighten in (False, True):
        base = MPLPOracle(jfm, preps, lu, lc, atol=1e-9, max_sweeps=10)

        class Spy(Oracle):
            name, exact = "spy", True

            def _solve(self, w, samples, tighten=tighten, base=base):
                asked[tighten] = list(samples)
                a = base(w, samples)
                return OracleAnswer(a.psi, a.loss, np.zeros(len(samples), dtype=bool), a.upper)

        cert = CertifyingOracle(base, Spy(), atol=1e-6, deepen=20, tighten=tighten)
        out = cert(w)
        assert not base.triangles  # restored after the deeper call
        value = out.loss + out.psi @ w
        for i, p in enumerate(preps):
            opt = mip(jfm.energy(p, w, unary_extra=lu[i])).objective + lc[i]
            assert value[i] <= opt + 1e-7 * max(1.0, abs(opt))
            assert out.upper[i] >= opt - 1e-7 * max(1.0, abs(opt))
    if not asked.get(False):
        pytest.skip("every bound was tight: nothing to tighten")
    # the triangles leave the exact oracle fewer scenes than the plain relaxation
    assert set(asked.get(True, [])) < set(asked[False])


def _latent_primal(clf, graphs, w):
    """The latent SVM's objective at ``w``, exactly (the MIP): ``1/2 |w|^2 + C mean_i
    [max_y (Delta_i(y) + w.Psi(y)) - max_h w.Psi(y_i, h)]``, unlabelled segments ("")
    adding no loss and taking their best classes in the second maximum."""
    from sklearn_scenecrf.inference import get_inference

    jfm, mip = clf.feature_map_, get_inference("mip")
    known = [g.labels != "" for g in graphs]
    Ys = clf._encode([g.labels for g in graphs], known)
    lu, lc = clf._loss_terms(Ys, known)
    hinge = []
    for g, Y, k, u, c in zip(graphs, Ys, known, lu, lc):
        prep = jfm.prepare(g)
        augmented = mip(jfm.energy(prep, w, unary_extra=u)).objective + c
        free, const = jfm.energy(prep, w).condition(np.where(k, Y.argmax(axis=1), -1))
        hinge.append(augmented - const - (mip(free).objective if free is not None else 0.0))
    return 0.5 * w @ w + clf.C * np.mean(hinge), np.array(hinge)


def test_the_latent_objective_descends_from_its_start(graphs):
    """CCCP starts from the fit on the labelled sub-graphs and never goes uphill."""
    rng = np.random.default_rng(0)
    part = []
    for g in graphs[:6]:
        hide = rng.random(g.n_nodes) < 0.3
        hide[0] = False
        part.append(g.with_labels(np.where(hide, "", g.labels)))
    kw = dict(C=1.0, tol=1e-4, edge_scale=1.0)  # the exact oracle: the objective above
    clf = ParsimoniousMRFClassifier(**kw).fit(part)
    start = ParsimoniousMRFClassifier(**kw).fit([g.subgraph(g.labels != "") for g in part])
    assert clf.n_latent_iter_ >= 1 and clf.latent_history_[-1]["changed"] == 0
    end, hinge = _latent_primal(clf, part, clf.coef_)
    begin, _ = _latent_primal(clf, part, start.coef_)
    assert np.all(hinge >= -1e-9)  # the truth's best completion is one labelling
    assert end < begin - 1e-3  # learning from the context lowered it, clearly
