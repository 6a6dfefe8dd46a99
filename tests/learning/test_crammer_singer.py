"""The exact Crammer-Singer solver: optimum, certificate, equivalence with liblinear."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import minimize

from sklearn_scenecrf.learning import _crammer_singer as cs
from sklearn_scenecrf.learning._crammer_singer import crammer_singer, liblinear_problem, objectives


def _problem(N=60, d=8, K=4, seed=0, density=0.4):
    rng = np.random.RandomState(seed)
    X = (rng.rand(N, d) < density) * rng.uniform(0.5, 2.0, (N, d))
    X[:, -1] = 1.0  # the constant feature
    y = np.arange(N) % K  # every class present
    rng.shuffle(y)
    margin = rng.uniform(0.05, 0.5, N)
    weight = rng.uniform(0.01, 0.2, N)
    return X, y, margin, weight, K


def _brute_force(X, y, margin, weight, K):
    """The primal with slacks, by SLSQP: min 1/2||W||^2 + sum c xi, xi_j >= hinge pieces."""
    N, d = X.shape
    nw = K * d

    def fun(z):
        return 0.5 * z[:nw] @ z[:nw] + weight @ z[nw:]

    def jac(z):
        return np.concatenate([z[:nw], weight])

    rows, rhs = [], []
    for j in range(N):
        for k in range(K):
            a = np.zeros(nw + N)
            a[nw + j] = 1.0  # xi_j - (w_k - w_y).x_j >= m_j [k != y_j]
            if k != y[j]:
                a[k * d:(k + 1) * d] -= X[j]
                a[y[j] * d:(y[j] + 1) * d] += X[j]
            rows.append(a)
            rhs.append(margin[j] * (k != y[j]))
    A, b = np.array(rows), np.array(rhs)
    z0 = np.concatenate([np.zeros(nw), margin])
    res = minimize(fun, z0, jac=jac, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda z: A @ z - b,
                                 "jac": lambda z: A}],
                   options={"ftol": 1e-14, "maxiter": 2000})
    assert res.success, res.message
    W = res.x[:nw].reshape(K, d)
    return W, objectives(X, y, margin, weight, W=W)[0]


def test_matches_linearsvc_on_rescaled_rows():
    from sklearn.svm import LinearSVC

    X, y, margin, weight, K = _problem()
    r = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-10, max_iter=200000,
                       random_state=0)
    assert r.converged and r.gap <= 1e-10
    Xs, ys, sw = liblinear_problem(X, y, margin, weight)
    svc = LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=1.0, tol=1e-10,
                    max_iter=200000, random_state=0).fit(Xs, ys, sample_weight=sw)
    p_svc = objectives(X, y, margin, weight, W=svc.coef_)[0]
    assert r.primal <= p_svc + 1e-9
    assert p_svc >= r.dual - 1e-12  # weak duality
    np.testing.assert_allclose(r.W, svc.coef_, atol=1e-4 * np.abs(r.W).max())
    # (the predictions may differ where two scores tie at the optimum)
    np.testing.assert_allclose(r.decision_function(X), X @ svc.coef_.T,
                               atol=1e-4 * np.abs(r.decision_function(X)).max())


def test_liblinear_problem_has_the_same_objective():
    X, y, margin, weight, K = _problem(seed=3)
    W = np.random.RandomState(1).randn(K, X.shape[1])
    Xs, ys, sw = liblinear_problem(X, y, margin, weight)
    # LinearSVC's objective: 1/2||W||^2 + sum sw_j max_k([k != y] + (w_k - w_y).x'_j)
    S = Xs @ W.T
    H = 1.0 + S - S[np.arange(len(ys)), ys][:, None]
    H[np.arange(len(ys)), ys] = 0.0
    p_liblinear = 0.5 * np.sum(W * W) + sw @ H.max(axis=1)
    assert objectives(X, y, margin, weight, W=W)[0] == pytest.approx(p_liblinear, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_brute_force_optimum_within_the_gap(seed):
    X, y, margin, weight, K = _problem(N=12, d=4, K=3, seed=seed)
    r = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-3, random_state=seed)
    assert r.converged
    W_bf, p_bf = _brute_force(X, y, margin, weight, K)
    # the certificate: dual <= optimum <= primal, primal - dual = gap <= tol_abs
    assert r.dual <= p_bf + 1e-9
    assert r.primal - p_bf <= r.gap + 1e-9
    assert r.gap <= r.tol_abs
    # and tightly solved, the same weights
    t = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-12, max_iter=10 ** 6,
                       random_state=seed)
    assert abs(t.primal - p_bf) <= 1e-7
    np.testing.assert_allclose(t.W, W_bf, atol=1e-4)


def test_gap_is_honest_and_decreases():
    X, y, margin, weight, K = _problem(N=80, seed=4)
    short = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-12, max_iter=1,
                           random_state=0)
    assert not short.converged and short.gap > short.tol_abs and short.n_iter == 1
    r = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-8, max_iter=100000,
                       check_every=3, random_state=0)
    assert r.converged and r.gap <= r.tol_abs == pytest.approx(1e-8)
    duals = [h["dual"] for h in r.history]
    gaps = [h["gap"] for h in r.history]
    assert np.all(np.diff(duals) >= -1e-12)  # exact block ascent never lowers the dual
    assert gaps[-1] < gaps[0] and all(g >= -1e-12 for g in gaps)
    assert [h["epoch"] for h in r.history] == sorted(h["epoch"] for h in r.history)
    # the reported figures are those of the returned W and alpha
    p, dual = objectives(X, y, margin, weight, W=r.W, alpha=r.alpha)
    assert p == pytest.approx(r.primal, rel=1e-10, abs=1e-12)
    assert dual == pytest.approx(r.dual, rel=1e-10, abs=1e-12)
    # alpha is feasible
    rows = np.arange(len(y))
    other = r.alpha.copy()
    other[rows, y] = 0
    assert np.all(other <= 0) and np.all(r.alpha[rows, y] <= weight + 1e-15)
    np.testing.assert_allclose(r.alpha.sum(axis=1), 0, atol=1e-12)


def test_rtol_is_a_relative_certificate():
    X, y, margin, weight, K = _problem(N=80, seed=5)
    r = crammer_singer(X, y, margin, weight, 100.0, n_classes=K, tol=1e-3, rtol=1e-4,
                       random_state=0)
    assert r.converged and r.gap <= 1e-4 * r.dual


def test_general_margins_and_weights():
    X, y, margin, weight, K = _problem(N=50, seed=6)
    kw = dict(n_classes=K, tol=1e-11, max_iter=10 ** 6, random_state=0)
    base = crammer_singer(X, y, margin, weight, 1.0, **kw)
    # scalar margin and weight broadcast
    r = crammer_singer(X, y, 0.2, 0.7, 1.0, **kw)
    assert r.converged
    np.testing.assert_allclose(r.W, crammer_singer(X, y, np.full(50, 0.2), np.full(50, 0.7),
                                                   1.0, **kw).W, atol=1e-6)
    # a zero weight drops the row
    w0 = weight.copy()
    w0[:10] = 0.0
    dropped = crammer_singer(X[10:], y[10:], margin[10:], weight[10:], 1.0, **kw)
    r = crammer_singer(X, y, margin, w0, 1.0, **kw)
    assert r.primal == pytest.approx(dropped.primal, abs=1e-9)
    np.testing.assert_allclose(r.W, dropped.W, atol=1e-4)
    # a zero row and a zero margin: still solved, the gap closes
    Xz = X.copy()
    Xz[0] = 0.0
    mz = margin.copy()
    mz[1] = 0.0
    r = crammer_singer(Xz, y, mz, weight, 1.0, **kw)
    assert r.converged
    assert r.primal >= weight[0] * margin[0]  # the zero row pays its margin whatever W
    assert base.primal != pytest.approx(r.primal)
    # doubling the weights and halving margins scale-covary with the liblinear form
    Xs, ys, sw = liblinear_problem(X, y, margin, weight)
    r2 = crammer_singer(Xs, ys, 1.0, sw, 1.0, **kw)
    np.testing.assert_allclose(r2.W, base.W, atol=1e-5)


def test_dense_and_sparse_give_the_same_W():
    X, y, margin, weight, K = _problem(N=70, seed=7)
    a = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, random_state=3)
    b = crammer_singer(sp.csr_matrix(X), y, margin, weight, 1.0, n_classes=K, random_state=3)
    c = crammer_singer(sp.csc_matrix(X), y, margin, weight, 1.0, n_classes=K, random_state=3)
    np.testing.assert_array_equal(a.W, b.W)
    np.testing.assert_array_equal(a.W, c.W)
    assert a.n_iter == b.n_iter and a.gap == b.gap


def test_deterministic_with_random_state():
    X, y, margin, weight, K = _problem(N=70, seed=8)
    runs = [crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-4, random_state=s)
            for s in (5, 5, 6)]
    np.testing.assert_array_equal(runs[0].W, runs[1].W)
    np.testing.assert_array_equal(runs[0].alpha, runs[1].alpha)
    assert [h["gap"] for h in runs[0].history] == [h["gap"] for h in runs[1].history]
    # another order, the same optimum to within the certified gaps
    assert abs(runs[0].primal - runs[2].primal) <= runs[0].gap + runs[2].gap


def test_warm_start_along_a_grid_of_C():
    X, y, margin, weight, K = _problem(N=80, seed=9)
    unit = weight / 1.0
    first = crammer_singer(X, y, margin, unit, 1.0, n_classes=K, tol=1e-4, random_state=0)
    cold = crammer_singer(X, y, margin, 2.0 * unit, 2.0, n_classes=K, tol=1e-4,
                          random_state=0)
    warm = crammer_singer(X, y, margin, 2.0 * unit, 2.0, n_classes=K, tol=1e-4,
                          alpha0=first.alpha * 2.0, random_state=0)
    assert warm.converged and cold.converged
    assert warm.history[0]["dual"] > cold.history[0]["dual"]
    assert abs(warm.primal - cold.primal) <= warm.gap + cold.gap
    # an infeasible alpha0 is projected, W0 gives a feasible start too
    bad = crammer_singer(X, y, margin, 2.0 * unit, 2.0, n_classes=K, tol=1e-4,
                         alpha0=np.random.RandomState(0).randn(80, K), random_state=0)
    fromw = crammer_singer(X, y, margin, 2.0 * unit, 2.0, n_classes=K, tol=1e-4,
                           W0=cold.W, random_state=0)
    for r in (bad, fromw):
        assert r.converged and abs(r.primal - cold.primal) <= r.gap + cold.gap
    assert fromw.history[0]["dual"] >= 0.0


def test_numpy_fallback_agrees(monkeypatch):
    X, y, margin, weight, K = _problem(N=40, seed=10)
    r = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-8, max_iter=20000,
                       random_state=0)
    monkeypatch.setattr(cs, "HAVE_NUMBA", False)
    with pytest.warns(RuntimeWarning, match="numba is not installed"):
        f = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-8, max_iter=20000,
                           random_state=0)
    assert f.solver == "numpy" and f.converged
    assert abs(f.primal - r.primal) <= f.gap + r.gap
    np.testing.assert_allclose(f.W, r.W, atol=1e-3)


def test_liblinear_delegate_reports_an_honest_bound():
    X, y, margin, weight, K = _problem(N=40, seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, solver="liblinear",
                           random_state=0)
    exact = crammer_singer(X, y, margin, weight, 1.0, n_classes=K, tol=1e-10,
                           max_iter=10 ** 6, random_state=0)
    assert r.solver == "liblinear" and r.alpha is None
    assert r.dual <= exact.primal + 1e-9 and r.primal >= exact.dual - 1e-9
    assert r.converged == (r.gap <= r.tol_abs)


def test_two_classes_and_validation():
    X, y, margin, weight, _ = _problem(N=30, K=2, seed=12)
    r = crammer_singer(X, y, margin, weight, 1.0, tol=1e-9, max_iter=10 ** 6, random_state=0)
    assert r.W.shape == (2, X.shape[1]) and r.converged
    np.testing.assert_allclose(r.W.sum(axis=0), 0.0, atol=1e-12)  # sum_k alpha_jk = 0
    # C defaults to the objective at W = 0, sum_j c_j m_j
    r = crammer_singer(X, y, margin, weight, tol=1e-3)
    assert r.tol_abs == pytest.approx(1e-3 * np.sum(weight * margin))
    assert r.history[0]["primal"] == pytest.approx(np.sum(weight * margin))
    with pytest.raises(ValueError, match="margin"):
        crammer_singer(X, y, -1.0, weight, 1.0)
    with pytest.raises(ValueError, match="y must lie"):
        crammer_singer(X, y, margin, weight, 1.0, n_classes=1)
    with pytest.raises(ValueError, match="unknown solver"):
        crammer_singer(X, y, margin, weight, 1.0, solver="nope")
