"""Exact Crammer-Singer multi-class SVM by dual coordinate descent, with a duality gap.

Solves, for rows ``x_j`` (``N x d``), classes ``y_j`` in ``0..K-1``,
margins ``m_j >= 0`` and weights ``c_j >= 0``,

    min_W  P(W) = 1/2 ||W||_F^2 + sum_j c_j max_k ( m_j [k != y_j] + (w_k - w_{y_j}) . x_j )

(``W`` of shape ``(K, d)``; the ``k = y_j`` term of the max is 0, so every
hinge is >= 0).  This is the node-only objective of
:class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` with the constant feature
appended to ``x_j``, ``c_j = C / n`` (``n`` scenes) and ``m_j = 1 / N_i``
(``loss="micro"``) or ``cw[y_j] / N_i`` (``loss="macro"``).

The dual (Keerthi et al. 2008, "A sequential dual method for large scale
multi-class linear SVMs") has one block ``alpha_j`` in ``R^K`` a row::

    max_alpha  D(alpha) = -1/2 ||W(alpha)||^2 - sum_j m_j sum_{k != y_j} alpha_jk
    s.t.       sum_k alpha_jk = 0,  alpha_jk <= 0 (k != y_j),  alpha_{j y_j} <= c_j,

with ``w_k(alpha) = sum_j alpha_jk x_j``.  It is solved block by block, each
block exactly (the sorting sub-problem of Crammer & Singer), in random order,
with liblinear's shrinking (``Solver_MCSVM_CS``), compiled with numba.  Every
so many epochs (and whenever liblinear's own stopping rule is met) the weights
are recomputed from ``alpha`` and both objectives are evaluated exactly:
``D(alpha)`` is a lower bound on the optimum and ``P(W(alpha))`` an upper
bound, so ``gap = P - D`` bounds how far the returned ``W`` is from optimal.

Stopping rule: ``converged`` is True only when ``P(W) - D(alpha) <= tol_abs``
with ``tol_abs = C * tol``; ``C`` defaults to ``sum_j c_j m_j``, the objective
at ``W = 0``, which for the classifier's weights ``c_j = C / n`` and micro
margins is ``C`` itself, so ``tol`` is the gap relative to that trivial
objective (the cutting plane's unit, a share of segments).  ``C`` enters
nowhere else: the objective uses ``weight`` as given.  On separable data the
optimum stops growing with ``C`` (the hard-margin SVM) while ``C * tol`` grows:
at large ``C`` that certificate is loose, and ``rtol`` (``gap <= rtol * dual``,
a relative certificate) is the one to ask for.

Equivalence with liblinear: with ``x'_j = x_j / m_j``,
``max_k(m_j [k != y_j] + (w_k - w_y) . x_j) = m_j max_k([k != y_j] + (w_k - w_y) . x'_j)``,
so the problem is ``LinearSVC(multi_class="crammer_singer", fit_intercept=False,
C=1.0)`` fitted on the rescaled rows ``x'_j`` with ``sample_weight = c_j m_j``
(liblinear's per-row bound ``C_j = C * sample_weight_j``).  Block by block
the two methods take the same steps (the rescaling maps ``alpha'_j = m_j alpha_j``);
our inner stopping tolerance is measured in liblinear's units (gradients
divided by ``m_j``).  :func:`liblinear_problem` builds that problem and
:func:`crammer_singer` with ``solver="liblinear"`` delegates to it (the gap
is then only a bound from a dual point built from the weights, see there).
"""

import logging
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..utils._progress import advance, log, progress

try:  # numba is optional: without it a (slower) numpy version runs
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f

__all__ = ["CrammerSingerResult", "crammer_singer", "liblinear_problem", "objectives",
           "HAVE_NUMBA"]

_logger = logging.getLogger(__name__)


@dataclass
class CrammerSingerResult:
    """What :func:`crammer_singer` returns.

    Attributes
    ----------
    W : ndarray of shape (n_classes, n_features)
        The weights: of the dual points ``alpha`` met at the checks, the
        ``W(alpha) = sum_j alpha_j x_j`` (recomputed exactly, not the running
        sum) of least primal objective (``P(W(alpha))`` is not monotone).
    alpha : ndarray of shape (n_samples, n_classes) or None
        The last dual point, which certifies ``gap`` (None with
        ``solver="liblinear"``).
    primal, dual, gap : float
        ``P(W)``, ``D(alpha)`` and ``gap = P(W) - D(alpha)``: the optimum lies in
        ``[dual, primal]``, so ``W`` is within ``gap`` of optimal.
    tol_abs : float
        ``C * tol``: ``converged`` means ``gap <= tol_abs``.
    n_iter : int
        Epochs (passes over the active rows) run.
    converged : bool
    history : list of dict
        One per check: ``epoch``, ``primal`` (best so far), ``dual``, ``gap``,
        ``seconds`` (since the start of the call), ``inner_tol`` (liblinear's
        stopping tolerance in force) and ``primal_at_alpha`` (``P(W(alpha))``
        of that check's ``alpha``).
    solver : str
        ``"numba"``, ``"numpy"`` or ``"liblinear"``.
    """

    W: np.ndarray
    alpha: np.ndarray
    primal: float
    dual: float
    gap: float
    tol_abs: float
    n_iter: int
    converged: bool
    history: list = field(default_factory=list)
    solver: str = "numba"

    def decision_function(self, X):
        """Scores ``X @ W.T`` (rows of ``X`` as in the fit, constant included)."""
        return np.asarray(X @ self.W.T)

    def predict(self, X):
        """Class index of the best score of every row."""
        return np.argmax(self.decision_function(X), axis=1)


# --------------------------------------------------------------------------------------
# numba kernels (plain Python when numba is missing; then the numpy path is used)


@njit(cache=True)
def _xorshift(state):
    x = state[0]
    x ^= (x << np.uint64(13))
    x ^= (x >> np.uint64(7))
    x ^= (x << np.uint64(17))
    state[0] = x
    return x


@njit(cache=True)
def _sub_problem(A, yi, Cy, asz, B, D, alpha_new):
    """liblinear's ``solve_sub_problem``: exact minimiser of one block on its active classes."""
    for r in range(asz):
        D[r] = B[r]
    if yi < asz:
        D[yi] += A * Cy
    # insertion sort, descending (K is small)
    for r in range(1, asz):
        v = D[r]
        q = r - 1
        while q >= 0 and D[q] < v:
            D[q + 1] = D[q]
            q -= 1
        D[q + 1] = v
    beta = D[0] - A * Cy
    r = 1
    while r < asz and beta < r * D[r]:
        beta += D[r]
        r += 1
    beta /= r
    for r in range(asz):
        t = (beta - B[r]) / A
        if r == yi:
            alpha_new[r] = min(Cy, t)
        else:
            alpha_new[r] = min(0.0, t)


@njit(cache=True)
def _dcd_epochs(indptr, indices, data, y, e, c, vscale, QD, alpha, Wt, index, active,
                alpha_index, y_index, active_size_i, shrink, rng, n_epochs, eps):
    """Up to ``n_epochs`` epochs of liblinear's Crammer-Singer DCD with shrinking.

    ``alpha`` (N, K) and ``Wt`` (d, K, = W.T) are updated in place, as is the
    shrinking state (``index``, ``active[0]`` the number of active rows,
    ``alpha_index``, ``y_index``, ``active_size_i``, ``shrink[0]`` liblinear's
    ``eps_shrink`` and ``shrink[1]`` its ``start_from_all``).  Returns
    ``(epochs run, met)``: ``met`` when liblinear's stopping rule
    (largest block violation below ``eps`` after a pass over all rows) held.
    """
    N, K = alpha.shape
    G = np.empty(K)
    B = np.empty(K)
    Dbuf = np.empty(K)
    alpha_new = np.empty(K)
    d_ind = np.empty(K, dtype=np.int64)
    d_val = np.empty(K)
    it = 0
    met = False
    while it < n_epochs:
        stopping = -np.inf
        asz_all = active[0]
        for s in range(asz_all):
            j = s + np.int64(_xorshift(rng) % np.uint64(asz_all - s))
            tmp = index[s]
            index[s] = index[j]
            index[j] = tmp
        s = 0
        while s < active[0]:
            i = index[s]
            Ai = QD[i]
            ci = c[i]
            ei = e[i]
            asz = active_size_i[i]
            yi = y_index[i]
            for m in range(asz):
                G[m] = ei
            if yi < asz:
                G[yi] = 0.0
            if asz == K:  # nothing shrunk since the last reset: alpha_index is the identity
                for p in range(indptr[i], indptr[i + 1]):
                    f = indices[p]
                    v = data[p]
                    for m in range(K):
                        G[m] += Wt[f, m] * v
            else:
                for p in range(indptr[i], indptr[i + 1]):
                    f = indices[p]
                    v = data[p]
                    for m in range(asz):
                        G[m] += Wt[f, alpha_index[i, m]] * v
            minG = np.inf
            maxG = -np.inf
            for m in range(asz):
                if alpha[i, alpha_index[i, m]] < 0.0 and G[m] < minG:
                    minG = G[m]
                if G[m] > maxG:
                    maxG = G[m]
            if yi < asz:
                if alpha[i, y[i]] < ci and G[yi] < minG:
                    minG = G[yi]
            # shrinking: classes at their bound whose gradient is below minG
            m = 0
            while m < asz:
                bound = ci if m == yi else 0.0
                if alpha[i, alpha_index[i, m]] == bound and G[m] < minG:
                    asz -= 1
                    while asz > m:
                        b2 = ci if asz == yi else 0.0
                        if not (alpha[i, alpha_index[i, asz]] == b2 and G[asz] < minG):
                            t = alpha_index[i, m]
                            alpha_index[i, m] = alpha_index[i, asz]
                            alpha_index[i, asz] = t
                            tg = G[m]
                            G[m] = G[asz]
                            G[asz] = tg
                            if yi == asz:
                                yi = m
                            elif yi == m:
                                yi = asz
                            break
                        asz -= 1
                m += 1
            active_size_i[i] = asz
            y_index[i] = yi
            if asz <= 1:
                active[0] -= 1
                tmp = index[s]
                index[s] = index[active[0]]
                index[active[0]] = tmp
                continue
            viol = (maxG - minG) * vscale[i]
            if viol <= 1e-12:
                s += 1
                continue
            if viol > stopping:
                stopping = viol
            for m in range(asz):
                B[m] = G[m] - Ai * alpha[i, alpha_index[i, m]]
            _sub_problem(Ai, yi, ci, asz, B, Dbuf, alpha_new)
            nz = 0
            for m in range(asz):
                k = alpha_index[i, m]
                dlt = alpha_new[m] - alpha[i, k]
                alpha[i, k] = alpha_new[m]
                if dlt != 0.0:
                    d_ind[nz] = k
                    d_val[nz] = dlt
                    nz += 1
            if nz:
                for p in range(indptr[i], indptr[i + 1]):
                    f = indices[p]
                    v = data[p]
                    for q in range(nz):
                        Wt[f, d_ind[q]] += d_val[q] * v
            s += 1
        it += 1
        if stopping < shrink[0]:
            if stopping < eps and shrink[1] == 1.0:
                met = True
                break
            _unshrink(index, active, alpha_index, y_index, active_size_i, y)
            shrink[0] = max(shrink[0] / 2.0, eps)
            shrink[1] = 1.0
        else:
            shrink[1] = 0.0
    return it, met


@njit(cache=True)
def _unshrink(index, active, alpha_index, y_index, active_size_i, y):
    """All rows and classes active again (rows that can never move stay out: ``QD = 0``)."""
    N, K = alpha_index.shape
    n = 0
    for i in range(N):
        if active_size_i[i] >= 0:  # -1 marks a row out for good
            index[n] = i
            n += 1
            active_size_i[i] = K
            for m in range(K):
                alpha_index[i, m] = m
            y_index[i] = y[i]
    # the rows out for good after the others (index is a permutation)
    for i in range(N):
        if active_size_i[i] < 0:
            index[n] = i
            n += 1
    active[0] = 0
    for i in range(N):
        if active_size_i[i] >= 0:
            active[0] += 1


@njit(cache=True)
def _objectives_nb(indptr, indices, data, y, e, c, alpha, d):
    """``W(alpha).T``, ``||W||^2``, the weighted hinge sum, ``sum_j m_j sum_{k!=y} alpha_jk``."""
    N, K = alpha.shape
    Wt = np.zeros((d, K))
    for i in range(N):
        for p in range(indptr[i], indptr[i + 1]):
            f = indices[p]
            v = data[p]
            for k in range(K):
                Wt[f, k] += alpha[i, k] * v
    wn = 0.0
    for f in range(d):
        for k in range(K):
            wn += Wt[f, k] * Wt[f, k]
    s = np.empty(K)
    loss = 0.0
    lin = 0.0
    for i in range(N):
        for k in range(K):
            s[k] = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            f = indices[p]
            v = data[p]
            for k in range(K):
                s[k] += Wt[f, k] * v
        sy = s[y[i]]
        best = 0.0
        for k in range(K):
            if k != y[i]:
                t = e[i] + s[k] - sy
                if t > best:
                    best = t
                lin += e[i] * alpha[i, k]
        loss += c[i] * best
    return Wt, wn, loss, lin


# --------------------------------------------------------------------------------------
# numpy versions (no numba)


def _objectives_np(Xc, y, e, c, alpha):
    """numpy twin of :func:`_objectives_nb`."""
    Wt = np.asarray(Xc.T @ alpha)
    wn = float(np.sum(Wt * Wt))
    return Wt, wn, _hinge_sum(Xc, y, e, c, Wt), _lin(y, e, alpha)


def _hinge_sum(Xc, y, e, c, Wt):
    """``sum_j c_j max_k(m_j [k != y_j] + (w_k - w_{y_j}) . x_j)`` for ``W = Wt.T``."""
    rows = np.arange(len(y))
    S = np.asarray(Xc @ Wt)
    H = e[:, None] + S - S[rows, y][:, None]
    H[rows, y] = 0.0
    return float(np.sum(c * H.max(axis=1))) if len(y) else 0.0


def _lin(y, e, alpha):
    """``sum_j m_j sum_{k != y_j} alpha_jk``."""
    A = alpha.copy()
    A[np.arange(len(y)), y] = 0.0
    return float(np.sum(e * A.sum(axis=1)))


def _dcd_epochs_np(Xc, y, e, c, vscale, QD, alpha, Wt, order_rng, n_epochs, eps, live):
    """Epochs of the same DCD in numpy, one row at a time, no shrinking."""
    K = alpha.shape[1]
    indptr, indices, data = Xc.indptr, Xc.indices, Xc.data
    it, met = 0, False
    Dbuf, anew = np.empty(K), np.empty(K)
    while it < n_epochs:
        stopping = -np.inf
        for i in order_rng.permutation(live):
            sl = slice(indptr[i], indptr[i + 1])
            f, v = indices[sl], data[sl]
            G = v @ Wt[f] + e[i]
            G[y[i]] -= e[i]
            a = alpha[i]
            free = a < 0.0
            free[y[i]] = a[y[i]] < c[i]
            maxG = G.max()
            minG = G[free].min() if free.any() else np.inf
            viol = (maxG - minG) * vscale[i]
            if viol <= 1e-12:
                continue
            stopping = max(stopping, viol)
            B = G - QD[i] * a
            _sub_problem(QD[i], int(y[i]), c[i], K, B, Dbuf, anew)
            dlt = anew - a
            alpha[i] = anew
            Wt[f] += np.outer(v, dlt)
        it += 1
        if stopping < eps:
            met = True
            break
    return it, met


# --------------------------------------------------------------------------------------


def _as_csr(X):
    if sp.issparse(X):
        Xc = sp.csr_matrix(X, dtype=np.float64)
        Xc.sum_duplicates()
        Xc.sort_indices()
    else:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"X must be 2-d, got shape {X.shape}")
        Xc = sp.csr_matrix(X)
    if not np.all(np.isfinite(Xc.data)):
        raise ValueError("X holds NaN or inf")
    Xc.indptr = Xc.indptr.astype(np.int64)
    Xc.indices = Xc.indices.astype(np.int64)
    return Xc


def _check(X, y, margin, weight, n_classes):
    Xc = _as_csr(X)
    N = Xc.shape[0]
    y = np.asarray(y)
    if y.shape != (N,) or (y.size and not np.all(y == np.round(y))):
        raise ValueError(f"y must be {N} integer class indices")
    y = y.astype(np.int64)
    K = int(n_classes) if n_classes is not None else (int(y.max()) + 1 if N else 1)
    if N and (y.min() < 0 or y.max() >= K):
        raise ValueError(f"y must lie in 0..{K - 1}")

    def per_row(v, name):
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), (N,)).copy()
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"{name} must be finite and >= 0")
        return v

    return Xc, y, per_row(margin, "margin"), per_row(weight, "weight"), K


def objectives(X, y, margin, weight, W=None, alpha=None):
    """``P(W)`` and, given ``alpha``, ``D(alpha)`` (then ``W`` defaults to ``W(alpha)``).

    Returns ``(primal, dual)``; ``dual`` is None without ``alpha``.  ``alpha``
    must be feasible (see :func:`crammer_singer`); it is not checked here.
    """
    Xc, y, e, c, K = _check(X, y, margin, weight,
                            None if W is None else np.asarray(W).shape[0])
    if alpha is not None:
        alpha = np.asarray(alpha, dtype=np.float64)
        Wt, wn, loss, lin = _objectives_np(Xc, y, e, c, alpha)
        dual = -0.5 * wn - lin
        if W is None:
            return 0.5 * wn + loss, dual
    else:
        dual = None
    W = np.asarray(W, dtype=np.float64)
    primal = 0.5 * float(np.sum(W * W)) + _hinge_sum(Xc, y, e, c, W.T)
    return primal, dual


def _feasible(alpha, y, c):
    """Project a warm-start ``alpha`` onto the dual's feasible set (rows scaled down if needed)."""
    N, K = alpha.shape
    a = np.minimum(np.asarray(alpha, dtype=np.float64), 0.0)
    rows = np.arange(N)
    a[rows, y] = 0.0
    tot = -a.sum(axis=1)  # what alpha_y must be
    over = tot > c
    scale = np.where(over, c / np.where(tot > 0, tot, 1.0), 1.0)
    a *= scale[:, None]
    a[rows, y] = -a.sum(axis=1)
    return a


def liblinear_problem(X, y, margin, weight):
    """The equivalent LinearSVC problem: rows ``x_j / m_j``, ``sample_weight = c_j m_j``.

    Rows with ``c_j = 0`` (no effect on the optimum) are dropped; a zero
    margin elsewhere is refused (the rescaling needs ``m_j > 0``).  The
    equivalence needs every class present in ``y`` (liblinear knows only
    those; an absent class's ``w_k`` need not be 0 at our optimum).  Fit
    ``LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=1.0)`` on
    ``(Xs, y, sample_weight=sw)``; its
    ``coef_`` is our ``W`` (rows in the order of ``np.unique(y)``).
    """
    Xc, y, e, c, _ = _check(X, y, margin, weight, None)
    keep = c > 0
    if np.any(e[keep] <= 0):
        raise ValueError("the liblinear rescaling needs every margin > 0")
    inv = np.zeros_like(e)
    inv[keep] = 1.0 / e[keep]
    Xs = sp.diags(inv) @ Xc
    return Xs[keep].tocsr(), y[keep], (c * e)[keep]


def _seed(random_state):
    rs = np.random.RandomState(random_state) if not isinstance(
        random_state, np.random.RandomState) else random_state
    return int(rs.randint(1, 2 ** 31 - 1))


def crammer_singer(X, y, margin, weight, C=None, *, n_classes=None, tol=1e-3, max_iter=10000,
                   W0=None, alpha0=None, random_state=None, rtol=None, check_every=10,
                   inner_tol=0.1, solver="auto", verbose=0):
    """Exact Crammer-Singer SVM with margins and weights, certified by its duality gap.

    Minimises ``1/2 ||W||^2 + sum_j weight_j max_k(margin_j [k != y_j] + (w_k - w_{y_j}) . x_j)``
    (see the module docstring for the dual, the stopping rule and the
    equivalence with liblinear).

    Parameters
    ----------
    X : ndarray or sparse matrix of shape (N, d)
        Rows (a constant column included if an offset is wanted).
    y : array-like of int, shape (N,)
        Class indices in ``0..n_classes-1``.
    margin : float or array-like of shape (N,)
        ``m_j >= 0``.
    weight : float or array-like of shape (N,)
        ``c_j >= 0`` (``C / n`` for the classifier).
    C : float, default=None
        Scale of the stopping tolerance only: ``tol_abs = C * tol``.  Default
        ``sum_j weight_j margin_j``, the objective at ``W = 0``, which is ``C``
        itself for the classifier's ``weight = C / n`` and micro margins.
    n_classes : int, default=None
        ``K``; default ``max(y) + 1``.
    tol : float, default=1e-3
        ``converged`` iff ``primal - dual <= C * tol``.
    max_iter : int, default=10000
        Maximum number of epochs.
    W0 : ndarray of shape (K, d), default=None
        Heuristic warm start when no ``alpha0``: the dual point whose every
        row puts its weight on the most violated class under ``W0``, scaled by
        the best factor in ``[0, 1]``.  A dual method needs a dual point;
        ``alpha0`` is the real warm start.
    alpha0 : ndarray of shape (N, K), default=None
        Warm start (projected onto the feasible set).  Along a grid of C,
        ``previous.alpha * C_new / C_old`` is feasible and usually close.
    random_state : int, RandomState or None
        Seed of the order of the rows in every epoch.
    rtol : float, default=None
        Also require ``gap <= rtol * dual`` (a relative certificate: the
        objective of ``W`` within a factor ``1 + rtol`` of the optimum).
        ``C * tol`` alone is loose when the optimum is far below ``C``, as
        on separable data at large C (the hard-margin objective does not
        grow with C while ``C * tol`` does).
    check_every : int, default=10
        Epochs between two exact evaluations of the gap (also done whenever
        liblinear's own rule, violation < ``inner_tol``, is met; that
        tolerance is then divided by 10).
    inner_tol : float, default=0.1
        liblinear's ``eps`` to start with, in its units (gradients divided
        by the margin).
    solver : {"auto", "numba", "numpy", "liblinear"}, default="auto"
        ``"auto"``: numba if installed, else numpy with a warning.
        ``"liblinear"``: fit sklearn's LinearSVC on the rescaled problem;
        ``alpha`` is then None and the dual is that of the point ``W0``
        heuristic applied to liblinear's ``W`` (a valid but loose bound), so
        ``converged`` may be False even when liblinear converged.
    verbose : int, default=0
        0: silent.  1: a progress bar on stderr over the epochs, showing the
        gap and its target ``tol_abs`` at every evaluation.  2: also a log
        line per evaluation (logger ``sklearn_scenecrf``).  The result does
        not depend on it.

    Returns
    -------
    result : CrammerSingerResult
        ``W``, ``alpha``, ``primal``, ``dual``, ``gap``, ``tol_abs``,
        ``n_iter``, ``converged``, ``history``, ``solver``.
    """
    t0 = time.perf_counter()
    Xc, y, e, c, K = _check(X, y, margin, weight, n_classes)
    scale = float(np.sum(c * e)) if C is None else float(C)
    tol_abs = scale * float(tol)
    if solver == "auto":
        solver = "numba" if HAVE_NUMBA else "numpy"
        if not HAVE_NUMBA:
            warnings.warn("numba is not installed: the Crammer-Singer solver runs its numpy "
                          "version, one row at a time (much slower)", RuntimeWarning,
                          stacklevel=2)
    if solver not in ("numba", "numpy", "liblinear"):
        raise ValueError(f"unknown solver {solver!r}")
    if solver == "numba" and not HAVE_NUMBA:
        raise ImportError("solver='numba' needs numba")
    if solver == "liblinear":
        return _via_liblinear(Xc, y, e, c, K, tol, tol_abs, max_iter, random_state, t0)
    with progress(verbose, desc="learning (Crammer-Singer)", unit="epochs") as bar:
        return _dual_cd(Xc, y, e, c, K, tol_abs, max_iter, W0, alpha0, random_state, rtol,
                        check_every, inner_tol, solver, t0, verbose, bar)


def _dual_cd(Xc, y, e, c, K, tol_abs, max_iter, W0, alpha0, random_state, rtol, check_every,
             inner_tol, solver, t0, verbose, bar):
    """The epochs of :func:`crammer_singer` (numba or numpy), advancing ``bar``."""
    N, d = Xc.shape

    QD = np.asarray(Xc.multiply(Xc).sum(axis=1)).ravel()
    mpos = e[e > 0]
    vscale = np.where(e > 0, 1.0 / np.where(e > 0, e, 1.0),
                      1.0 / (mpos.mean() if mpos.size else 1.0))
    rows = np.arange(N)
    # rows that cannot move: no weight, or a zero row (then alpha is optimal in closed form)
    out = (c <= 0) | (QD <= 0) | (K < 2)
    if alpha0 is not None:
        alpha = _feasible(np.asarray(alpha0, dtype=np.float64).reshape(N, K), y, c)
    elif W0 is not None:
        alpha = _from_weights(Xc, y, e, c, np.asarray(W0, dtype=np.float64).reshape(K, d))
    else:
        alpha = np.zeros((N, K))
    alpha[c <= 0] = 0.0
    zero = (QD <= 0) & (c > 0) & (K >= 2)
    if zero.any():  # hinge = m_j whatever W: all weight on one other class
        other = np.where(y[zero] == 0, 1, 0)
        alpha[zero] = 0.0
        alpha[np.flatnonzero(zero), y[zero]] = c[zero]
        alpha[np.flatnonzero(zero), other] = -c[zero]

    history = []
    eps = float(inner_tol)
    best = {"primal": np.inf, "W": None}

    def check(epoch):
        """W(alpha) afresh (no drift), both objectives; keep the best primal point seen."""
        if solver == "numba":
            Wt, wn, loss, lin = _objectives_nb(Xc.indptr, Xc.indices, Xc.data, y, e, c,
                                               alpha, d)
        else:
            Wt, wn, loss, lin = _objectives_np(Xc, y, e, c, alpha)
        primal, dual = 0.5 * wn + loss, -0.5 * wn - lin
        if primal < best["primal"]:
            best["primal"], best["W"] = primal, Wt.T.copy()
        history.append({"epoch": epoch, "primal": best["primal"], "dual": dual,
                        "gap": best["primal"] - dual, "seconds": time.perf_counter() - t0,
                        "inner_tol": eps, "primal_at_alpha": primal})
        return Wt, dual

    def done(dual):
        gap = best["primal"] - dual
        return gap <= tol_abs and (rtol is None or gap <= rtol * dual)

    Wt, dual = check(0)
    epoch = 0
    converged = done(dual)
    if solver == "numba":
        rng = np.array([np.uint64(_seed(random_state))], dtype=np.uint64)
        active_size_i = np.where(out, -1, K).astype(np.int64)
        alpha_index = np.tile(np.arange(K, dtype=np.int64), (N, 1))
        y_index = y.copy()
        index = np.concatenate([rows[~out], rows[out]]).astype(np.int64)
        active = np.array([int((~out).sum())], dtype=np.int64)
        shrink = np.array([max(10.0 * eps, 1.0), 1.0])
    else:
        order_rng = np.random.RandomState(_seed(random_state))
        live = rows[~out]
    while not converged and epoch < max_iter:
        n = min(int(check_every), max_iter - epoch)
        if solver == "numba":
            ran, met = _dcd_epochs(Xc.indptr, Xc.indices, Xc.data, y, e, c, vscale, QD,
                                   alpha, Wt, index, active, alpha_index, y_index,
                                   active_size_i, shrink, rng, n, eps)
        else:
            ran, met = _dcd_epochs_np(Xc, y, e, c, vscale, QD, alpha, Wt, order_rng, n, eps,
                                      live)
        epoch += ran
        Wt, dual = check(epoch)
        converged = done(dual)
        advance(bar, ran, gap=history[-1]["gap"], target=tol_abs)
        log(_logger, verbose, 2, "Crammer-Singer epoch %d: gap %.3g (target %.3g), dual %.6g, "
            "%.1f s", epoch, history[-1]["gap"], tol_abs, dual, time.perf_counter() - t0)
        if met and not converged:
            eps /= 10.0
            if solver == "numba":
                _unshrink(index, active, alpha_index, y_index, active_size_i, y)
                shrink[0] = max(10.0 * eps, 1.0)
                shrink[1] = 1.0
        if met and eps < 1e-14:
            break  # nothing more to gain in double precision
    primal = best["primal"]
    return CrammerSingerResult(W=np.ascontiguousarray(best["W"]), alpha=alpha, primal=primal,
                               dual=dual, gap=primal - dual, tol_abs=tol_abs, n_iter=epoch,
                               converged=bool(converged), history=history, solver=solver)


def _from_weights(Xc, y, e, c, W):
    """A feasible dual point from weights: each row on its most violated class, best scale."""
    N, K = len(y), W.shape[0]
    rows = np.arange(N)
    S = np.asarray(Xc @ W.T)
    H = e[:, None] + S - S[rows, y][:, None]
    H[rows, y] = -np.inf
    kbad = np.argmax(H, axis=1)
    a = np.zeros((N, K))
    a[rows, y] = c
    a[rows, kbad] -= c
    a[np.flatnonzero(H[rows, kbad] < 0), :] = 0.0  # already within the margin
    Wt = np.asarray(Xc.T @ a)
    wn = float(np.sum(Wt * Wt))
    lin = -float(np.sum(e * a[rows, y]))  # sum_{k != y} alpha_jk = -alpha_jy
    # D(t a) = -t^2 wn / 2 - t lin, best t in [0, 1]
    t = 1.0 if wn <= 0 else min(1.0, max(0.0, -lin / wn))
    return t * a


def _via_liblinear(Xc, y, e, c, K, tol, tol_abs, max_iter, random_state, t0):
    from sklearn.svm import LinearSVC

    Xs, ys, sw = liblinear_problem(Xc, y, e, c)
    present = np.unique(ys)
    svc = LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=1.0,
                    tol=1e-4, max_iter=max_iter, random_state=random_state)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        svc.fit(Xs, ys, sample_weight=sw)
    W = np.zeros((K, Xc.shape[1]))
    if len(present) == 2:  # LinearSVC keeps w_1 - w_0; at the optimum w_0 = -w_1
        W[present[1]], W[present[0]] = svc.coef_[0] / 2, -svc.coef_[0] / 2
    else:
        W[present] = svc.coef_
    alpha = _from_weights(Xc, y, e, c, W)
    primal, _ = objectives(Xc, y, e, c, W=W)
    _, dual = objectives(Xc, y, e, c, alpha=alpha)
    gap = primal - dual
    n_iter = int(np.max(svc.n_iter_))
    hist = [{"epoch": n_iter, "primal": primal, "dual": dual, "gap": gap,
             "seconds": time.perf_counter() - t0, "inner_tol": 1e-4,
             "liblinear_warned": any("converge" in str(w.message) for w in caught)}]
    return CrammerSingerResult(W=W, alpha=None, primal=primal, dual=dual, gap=gap,
                               tol_abs=tol_abs, n_iter=n_iter, converged=bool(gap <= tol_abs),
                               history=hist, solver="liblinear")
