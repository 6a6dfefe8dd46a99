"""The structural-SVM learners against a brute-force solution of the same objective."""

import itertools

import numpy as np
import pytest

from sklearn_scenecrf.learning import (
    BCFWLearner,
    MultiPlaneLearner,
    OneSlackLearner,
    Oracle,
    OracleAnswer,
)


def tiny_problem(seed, n_scenes=5, n_nodes=3, K=3, d=3):
    """Scenes of a few nodes on a path, node and edge features: Psi and Delta of every labelling."""
    rng = np.random.default_rng(seed)
    edges = np.array([[j, j + 1] for j in range(n_nodes - 1)])
    labellings = np.array(list(itertools.product(range(K), repeat=n_nodes)))
    scenes = []
    for _ in range(n_scenes):
        X = rng.normal(size=(n_nodes, d))
        F = rng.normal(size=(len(edges), 2))
        y = rng.integers(0, K, size=n_nodes)

        def psi(lab, X=X, F=F):
            node = np.zeros((K, d))
            np.add.at(node, lab, X)
            pair = np.zeros((K, K, 2))
            np.add.at(pair, (lab[edges[:, 0]], lab[edges[:, 1]]), F)
            return np.concatenate([node.ravel(), pair.ravel()])

        Psi = np.array([psi(lab) for lab in labellings])
        loss = np.mean(labellings != y, axis=1)
        true = int(np.flatnonzero((labellings == y).all(axis=1))[0])
        scenes.append((Psi, loss, true))
    return scenes


def objective(scenes, w, C):
    hinge = [np.max(loss + Psi @ w) - Psi[t] @ w for Psi, loss, t in scenes]
    return 0.5 * w @ w + C * np.mean(hinge)


def brute_force(scenes, C):
    """The n-slack QP with every labelling a constraint, in HiGHS (independent of the learners)."""
    import highspy

    n, D = len(scenes), scenes[0][0].shape[1]
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    inf = highspy.kHighsInf
    h.addVars(D + n, np.r_[np.full(D, -inf), np.zeros(n)], np.full(D + n, inf))
    h.changeColsCost(D + n, np.arange(D + n, dtype=np.int32), np.r_[np.zeros(D), np.full(n, C / n)])
    for i, (Psi, loss, t) in enumerate(scenes):
        for Pk, lk in zip(Psi, loss):
            # xi_i + w . (Psi_t - Psi_k) >= loss_k
            coef = np.r_[Psi[t] - Pk, 1.0]
            idx = np.r_[np.arange(D), D + i].astype(np.int32)
            h.addRow(lk, inf, len(idx), idx, coef)
    h.passHessian(D + n, D, highspy.HessianFormat.kTriangular, np.r_[np.arange(D + 1),
                  np.full(n, D)].astype(np.int32), np.arange(D, dtype=np.int32), np.ones(D))
    h.setOptionValue("qp_iteration_limit", 100000)
    h.run()
    x = np.asarray(h.getSolution().col_value)
    return objective(scenes, x[:D], C)


class Enumerate(Oracle):
    """Exact loss-augmented inference by enumeration; ``exact=False`` makes it a stand-in
    for an approximate oracle (it then also proves nothing)."""

    def __init__(self, scenes, exact=True):
        super().__init__()
        self.scenes = scenes
        self.exact = exact
        self.name = "enumerate"

    def _solve(self, w, samples):
        idx = range(len(self.scenes)) if samples is None else samples
        psi, loss = [], []
        for i in idx:
            Psi, lo, _ = self.scenes[i]
            k = int(np.argmax(lo + Psi @ w))
            psi.append(Psi[k])
            loss.append(lo[k])
        return OracleAnswer(np.array(psi), np.array(loss), np.full(len(psi), self.exact))


@pytest.mark.parametrize("learner", [OneSlackLearner(tol=1e-4, max_iter=2000),
                                     OneSlackLearner(tol=1e-4, max_iter=2000, stabilization=0.3),
                                     # BCFW needs O(C / tol) passes: a looser tol
                                     BCFWLearner(tol=5e-3, max_iter=5000, random_state=0),
                                     BCFWLearner(tol=5e-3, max_iter=5000, n_planes=0,
                                                 random_state=0),
                                     MultiPlaneLearner(tol=1e-4, max_iter=500, random_state=0),
                                     # a full cache: planes are replaced
                                     MultiPlaneLearner(tol=1e-4, max_iter=2000, n_planes=6,
                                                       random_state=0)])
@pytest.mark.parametrize("C", [0.3, 10.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_learner_reaches_the_brute_force_optimum_within_its_certificate(learner, C, seed):
    scenes = tiny_problem(seed)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    res = learner.fit(psi_true, [Enumerate(scenes)], C)
    best = brute_force(scenes, C)
    got = objective(scenes, res.w, C)
    assert res.converged
    assert got >= best - 1e-6 * max(1.0, best)  # the QP's optimum is optimal
    # the certificate holds: the true suboptimality is within the reported gap <= C tol
    assert got - best <= res.duality_gap + 1e-6 * max(1.0, best)
    assert res.duality_gap <= C * learner.tol + 1e-12
    assert all("objective" in h and "seconds" in h for h in res.history)


@pytest.mark.parametrize("learner", [OneSlackLearner(tol=1e-4), BCFWLearner(tol=1e-4,
                                                                            random_state=0),
                                     MultiPlaneLearner(tol=1e-4, random_state=0)])
def test_an_approximate_oracle_certifies_nothing(learner):
    scenes = tiny_problem(2)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    res = learner.fit(psi_true, [Enumerate(scenes, exact=False)], 1.0)
    assert not res.converged


@pytest.mark.parametrize("learner", [OneSlackLearner(tol=1e-6, max_iter=2),
                                     BCFWLearner(tol=1e-6, max_iter=2, random_state=0),
                                     MultiPlaneLearner(tol=1e-6, max_iter=2, random_state=0)])
def test_stopped_by_max_iter_is_not_converged(learner):
    scenes = tiny_problem(3)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    res = learner.fit(psi_true, [Enumerate(scenes)], 10.0)
    assert not res.converged and res.n_iter == 2


def test_cheap_oracle_first_then_the_exact_one_certifies():
    scenes = tiny_problem(4)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    cheap, exact = Enumerate(scenes, exact=False), Enumerate(scenes)
    for learner in (OneSlackLearner(tol=1e-4, max_iter=2000),
                    BCFWLearner(tol=1e-3, max_iter=5000, random_state=0),
                    MultiPlaneLearner(tol=1e-4, max_iter=500, random_state=0)):
        res = learner.fit(psi_true, [cheap, exact], 1.0)
        assert res.converged
        assert objective(scenes, res.w, 1.0) - brute_force(scenes, 1.0) <= learner.tol + 1e-9
        assert {h["oracle"] for h in res.history} == {0, 1}


@pytest.mark.parametrize("make", [lambda: BCFWLearner(tol=1e-3, random_state=3),
                                  lambda: MultiPlaneLearner(tol=1e-4, random_state=3)])
def test_is_deterministic_under_random_state(make):
    scenes = tiny_problem(5)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    a = make().fit(psi_true, [Enumerate(scenes)], 1.0)
    b = make().fit(psi_true, [Enumerate(scenes)], 1.0)
    np.testing.assert_array_equal(a.w, b.w)


class Bounded(Enumerate):
    """Approximate answers (the second-best labelling where it is close) with valid bounds.

    Not exact and never optimal where it answers the second best: only its
    bounds can certify.
    """

    def __init__(self, scenes, slack):
        super().__init__(scenes, exact=False)
        self.slack = slack

    def _solve(self, w, samples):
        idx = range(len(self.scenes)) if samples is None else samples
        psi, loss, upper = [], [], []
        for i in idx:
            Psi, lo, _ = self.scenes[i]
            v = lo + Psi @ w
            order = np.argsort(v)[::-1]
            # the runner-up when it is within the slack of the best: a near miss
            k = order[1] if v[order[0]] - v[order[1]] <= self.slack else order[0]
            psi.append(Psi[k])
            loss.append(lo[k])
            upper.append(v[order[0]] + self.slack)  # a valid but loose bound
        return OracleAnswer(np.array(psi), np.array(loss), np.zeros(len(psi), dtype=bool),
                            np.array(upper))


@pytest.mark.parametrize("make", [lambda tol: OneSlackLearner(tol=tol, max_iter=2000),
                                  lambda tol: MultiPlaneLearner(tol=tol, max_iter=500,
                                                                random_state=0),
                                  lambda tol: BCFWLearner(tol=tol, max_iter=5000,
                                                          random_state=0)])
def test_bounds_certify_an_approximate_oracle_and_loose_ones_do_not(make):
    scenes = tiny_problem(6)
    psi_true = np.array([Psi[t] for Psi, _, t in scenes])
    C = 1.0
    best = brute_force(scenes, C)
    tight = make(2e-2).fit(psi_true, [Bounded(scenes, slack=1e-3)], C)
    assert tight.converged
    got = objective(scenes, tight.w, C)
    assert got - best <= tight.duality_gap + 1e-6 and tight.duality_gap <= C * 2e-2
    # bounds looser than the tolerance: never certified
    loose = make(1e-3).fit(psi_true, [Bounded(scenes, slack=5e-2)], C)
    assert not loose.converged
