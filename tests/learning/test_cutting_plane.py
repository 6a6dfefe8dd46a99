import numpy as np
import pytest

from sklearn_scenecrf.learning._cutting_plane import (
    _dual_pg,
    one_slack_cutting_plane,
    solve_dual_qp,
)


@pytest.mark.parametrize("C", [1e-4, 1.0, 1e4])
def test_dual_qp_matches_projected_gradient(C):
    rng = np.random.default_rng(0)
    g = rng.normal(size=(20, 40)) * 1e3
    G, b = g @ g.T, rng.random(20)
    a = solve_dual_qp(G, b, C)
    assert a.min() >= 0 and a.sum() <= C * (1 + 1e-9)
    s = G.diagonal().max()
    ref = _dual_pg(G / s, b, C * s, np.zeros(20), n_iter=200000) / s
    f = lambda x: x @ b - 0.5 * x @ G @ x  # noqa: E731
    assert f(a) >= f(ref) - 1e-9 * abs(f(ref))


def test_learns_a_separable_multiclass_problem():
    # a 3-class linear problem as a structured one: Psi(x, y) = e_y (x) x
    rng = np.random.default_rng(0)
    W = rng.normal(size=(3, 4))
    X = rng.normal(size=(60, 4))
    y = np.argmax(X @ W.T, axis=1)

    def psi(x, k):
        out = np.zeros(12)
        out[4 * k:4 * k + 4] = x
        return out

    psi_true = np.array([psi(x, k) for x, k in zip(X, y)])

    def oracle(w):
        scores = X @ w.reshape(3, 4).T + (np.arange(3)[None] != y[:, None])
        k = np.argmax(scores, axis=1)
        return np.array([psi(x, j) for x, j in zip(X, k)]), (k != y).astype(float)

    res = one_slack_cutting_plane(psi_true, oracle, C=100.0, tol=1e-4)
    assert res.converged
    pred = np.argmax(X @ res.w.reshape(3, 4).T, axis=1)
    assert np.mean(pred == y) > 0.95


def test_a_weak_oracle_hands_over_to_the_certifying_one():
    rng = np.random.default_rng(1)
    W = rng.normal(size=(3, 4))
    X = rng.normal(size=(40, 4))
    y = np.argmax(X @ W.T, axis=1)
    eye = np.eye(3)
    psi = lambda k: (eye[k][:, :, None] * X[:, None, :]).reshape(len(X), -1)  # noqa: E731
    psi_true = psi(y)

    def exact(w):
        k = np.argmax(X @ w.reshape(3, 4).T + (np.arange(3)[None] != y[:, None]), axis=1)
        return psi(k), (k != y).astype(float)

    def useless(w):  # never finds a violated constraint
        return psi_true, np.zeros(len(X))

    res = one_slack_cutting_plane(psi_true, [useless, exact], C=100.0, tol=1e-4)
    assert res.converged
    assert [h["oracle"] for h in res.history][:1] == [0]
    assert res.history[-1]["oracle"] == 1
    assert np.mean(np.argmax(X @ res.w.reshape(3, 4).T, axis=1) == y) > 0.95


def _noisy_multiclass(seed):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(4, 5))
    X = rng.normal(size=(80, 5))
    y = np.argmax(X @ W.T + rng.normal(scale=1.0, size=(80, 4)), axis=1)  # not separable
    eye = np.eye(4)
    psi = lambda k: (eye[k][:, :, None] * X[:, None, :]).reshape(len(X), -1)  # noqa: E731

    def oracle(w):
        k = np.argmax(X @ w.reshape(4, 5).T + (np.arange(4)[None] != y[:, None]), axis=1)
        return psi(k), (k != y).astype(float)

    def objective(w, C):
        psi_hat, loss = oracle(w)
        return 0.5 * w @ w + C * max(0.0, np.mean(loss) - np.mean(psi(y) - psi_hat, 0) @ w)

    return psi(y), oracle, objective


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_stabilised_queries_certify_the_objective(mu):
    psi_true, oracle, objective = _noisy_multiclass(3)
    C, tol = 10.0, 1e-3
    ref = one_slack_cutting_plane(psi_true, oracle, C, tol=1e-7, max_iter=2000)
    assert ref.converged
    res = one_slack_cutting_plane(psi_true, oracle, C, tol=tol, stabilization=mu)
    assert res.converged
    opt = objective(ref.w, C)
    # the returned weights are the best queried ones: their objective is
    # certified by the last working set's dual
    assert objective(res.w, C) <= opt + C * tol + 1e-9
    assert res.history[-1]["gap"] <= C * tol
    assert min(h["primal"] for h in res.history) == pytest.approx(objective(res.w, C))
