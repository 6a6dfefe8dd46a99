"""The labelling problem handed to an inference backend.

An :class:`Energy` is the discriminant function of the paper's Eq. 2 for one
scene with the weights already applied: a score for every (segment, class)
indicator and a score for every pair of indicators joined by an edge.  All
backends *maximise* it.
"""

from dataclasses import dataclass, field

import numpy as np

from ..utils._checks import numeric_float_array

__all__ = ["Energy", "InferenceResult", "canonical_edges", "single_change_scores"]


def _float_array(name, value):
    arr = numeric_float_array(name, value)
    # a NaN score makes every backend's answer meaningless (HiGHS errors, max-flow wraps)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds NaN or inf (non-finite scores)")
    return arr


def _oriented(edges):
    """``(lo, hi, swap)``: every edge's end points in order; which edges ran ``j -> i``."""
    swap = edges[:, 0] > edges[:, 1]
    return np.where(swap, edges[:, 1], edges[:, 0]), np.where(swap, edges[:, 0], edges[:, 1]), swap


def canonical_edges(edges):
    """Map directed edges to undirected ones with ``i < j``, each once.

    Returns
    -------
    uniq : ndarray of shape (n_undirected, 2)
    inv : ndarray of shape (n_kept,)
        Index into ``uniq`` of every kept (non-loop) edge.
    swap : ndarray of shape (n_kept,), bool
        Whether the kept edge runs ``j -> i`` (its pairwise table transposes).
    keep : ndarray of shape (n_edges,), bool
        False for self loops.

    Examples
    --------
    >>> from sklearn_scenecrf.crf import canonical_edges
    >>> uniq, inv, swap, keep = canonical_edges([[0, 1], [1, 0], [2, 2], [2, 1]])
    >>> uniq.tolist(), inv.tolist(), swap.tolist(), keep.tolist()
    ([[0, 1], [1, 2]], [0, 0, 1], [False, True, True], [True, True, False, True])
    """
    edges = np.asarray(edges, dtype=np.intp).reshape(-1, 2)
    keep = edges[:, 0] != edges[:, 1]
    lo, hi, swap = _oriented(edges[keep])
    # one int64 key per pair sorts as (lo, hi) does: np.unique(axis=0) sorts
    # rows through a structured view, many times slower
    m = int(hi.max()) + 1 if len(hi) else 1
    key, inv = np.unique(lo.astype(np.int64) * m + hi, return_inverse=True)
    uniq = np.stack([key // m, key % m], axis=1).astype(np.intp)
    return uniq.reshape(-1, 2), inv.ravel(), swap, keep


@dataclass
class Energy:
    """Scores of one scene: ``sum_ik Y_ik U_ik + sum_e sum_lk Y_il Y_jk P_elk``.

    Parameters
    ----------
    unary : ndarray of shape (n_nodes, n_classes)
        Score of switching on class ``k`` at node ``i``.
    edges : ndarray of shape (n_edges, 2), int
        Node pairs ``(i, j)``.  After :meth:`canonical`, ``i < j`` and every
        pair appears once.
    pairwise : ndarray of shape (n_edges, n_classes, n_classes)
        ``pairwise[e, l, k]`` is the score of ``Y[i, l] * Y[j, k]`` for
        ``(i, j) = edges[e]``.

    Scores must be finite.  Edges may repeat, run both ways or be self loops:
    every edge adds its table (for a single-label ``Y`` a self loop
    ``(i, i)`` scores its diagonal, since ``Y[i, l] * Y[i, l] == Y[i, l]``),
    and :meth:`canonical` merges them into one table per pair.

    See Also
    --------
    InferenceResult : What a backend returns for an energy.
    sklearn_scenecrf.get_inference : The backends by name.

    Examples
    --------
    Two segments and two classes; the edge rewards segment 0 taking class 0
    while segment 1 takes class 1:

    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> e = Energy(unary=[[1.0, 0.0], [0.0, 0.5]], edges=[[0, 1]],
    ...            pairwise=[[[0.0, 2.0], [0.0, 0.0]]])
    >>> e.n_nodes, e.n_classes
    (2, 2)
    >>> e.score([0, 1])  # 1 + 0.5 + 2
    3.5
    >>> e.score([0, 0])
    1.0

    Any backend maximises it:

    >>> from sklearn_scenecrf import get_inference
    >>> get_inference("mip")(e).labels.tolist()
    [0, 1]
    """

    unary: np.ndarray
    edges: np.ndarray
    pairwise: np.ndarray

    def __post_init__(self):
        self.unary = _float_array("unary", self.unary)
        if self.unary.ndim != 2:
            raise ValueError(f"unary must have shape (n_nodes, n_classes), got {self.unary.shape}")
        edges = np.asarray(self.edges)
        if edges.size == 0:
            edges = np.empty((0, 2), dtype=np.intp)
        if edges.ndim != 2 or edges.shape[1] != 2:
            raise ValueError(f"edges must have shape (n_edges, 2), got {edges.shape}")
        if edges.dtype.kind not in "iu":
            # a float index would be truncated silently by astype
            if edges.dtype.kind != "f" or not np.all(np.mod(edges, 1) == 0):
                raise TypeError(f"edges must hold integer node indices, got dtype {edges.dtype}")
        self.edges = edges.astype(np.intp, copy=False)
        self.pairwise = _float_array("pairwise", self.pairwise)
        n, k = self.unary.shape
        if self.pairwise.shape != (len(self.edges), k, k):
            raise ValueError(
                f"pairwise must have shape {(len(self.edges), k, k)}, "
                f"got {self.pairwise.shape}"
            )
        if len(self.edges) and (self.edges.min() < 0 or self.edges.max() >= n):
            raise ValueError(f"edges refer to nodes outside 0..{n - 1}")

    @property
    def n_nodes(self):
        return self.unary.shape[0]

    @property
    def n_classes(self):
        return self.unary.shape[1]

    def canonical(self):
        """Merge reversed and repeated edges into one edge with ``i < j``.

        The diagonal of a self loop is folded into the unary term
        (``Y_il * Y_il == Y_il`` for a binary indicator); its off-diagonal
        terms are dropped, which is exact for single-label labellings only
        (in multi-label mode ``Y_il * Y_ik`` may be 1, and QPBO refuses such
        loops).

        Returns
        -------
        canonical : Energy
            One edge per unordered pair, ``i < j``, no self loops, in the
            order of ``(i, j)``.  The energy itself when it is canonical
            already; arrays may be shared with it, so treat both as read-only.
        """
        e, p = self.edges, self.pairwise
        if not len(e):
            return self
        loops = e[:, 0] == e[:, 1]
        if not loops.any():
            # the common cases cost only orienting and sorting, no merge:
            # already canonical (returned as it is), or no pair twice
            lo, hi, swap = _oriented(e)
            key = lo.astype(np.int64) * self.n_nodes + hi
            if not swap.any() and np.all(key[1:] > key[:-1]):
                return self
            order = np.argsort(key, kind="stable")
            if np.all(key[order[1:]] > key[order[:-1]]):
                if swap.any():
                    p = np.where(swap[:, None, None], p.transpose(0, 2, 1), p)
                return Energy(self.unary, np.stack([lo, hi], axis=1)[order], p[order])
        unary = self.unary.copy()
        if loops.any():
            np.add.at(unary, e[loops, 0], np.diagonal(p[loops], axis1=1, axis2=2))
        uniq, inv, swap, keep = canonical_edges(e)
        p = p[keep]
        p = np.where(swap[:, None, None], p.transpose(0, 2, 1), p)
        if len(inv):
            # sums of runs of one pair (np.add.at is many times slower)
            order = np.argsort(inv, kind="stable")
            runs = inv[order]
            starts = np.flatnonzero(np.r_[True, runs[1:] != runs[:-1]])
            merged = np.add.reduceat(p[order], starts, axis=0)
        else:
            merged = np.zeros((0,) + p.shape[1:])
        return Energy(unary, uniq, merged)

    def condition(self, labels):
        """The energy of the free segments, with the others fixed at given classes.

        Constrained MAP inference (some segments clamped) is plain inference
        on this energy: an edge from a fixed segment ``i`` (class ``l``) to
        a free one ``j`` adds ``pairwise[e, l, :]`` to ``j``'s unary (and
        ``pairwise[e, :, l]`` the other way round), an edge between fixed
        segments adds its entry to a constant, and edges between free ones
        are kept, renumbered.  Single-label labellings only.

        Parameters
        ----------
        labels : array-like of int of shape (n_nodes,)
            The class of every fixed segment, ``-1`` for a free one.

        Returns
        -------
        free : Energy or None
            Over the free segments in their order (``np.flatnonzero(labels
            < 0)``); None when no segment is free.
        constant : float
            The score of the fixed segments and of the edges between them:
            for every completion ``y`` of ``labels``,
            ``self.score(y) == free.score(y[labels < 0]) + constant``.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf.crf import Energy
        >>> e = Energy([[1.0, 0.0], [0.0, 0.0]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
        >>> free, const = e.condition([0, -1])
        >>> free.unary.tolist(), const
        ([[0.0, 2.0]], 1.0)
        """
        y = np.asarray(labels)
        n, K = self.n_nodes, self.n_classes
        if y.shape != (n,):
            raise ValueError(f"labels has shape {y.shape}, expected ({n},)")
        if y.size and y.dtype.kind not in "iu":
            raise TypeError(f"labels must be class indices (ints), got dtype {y.dtype}")
        if n and (y.max() >= K or y.min() < -1):
            raise ValueError(f"labels must lie in -1..{K - 1} (-1: free)")
        y = y.astype(np.intp, copy=False)
        free = y < 0
        fixed = np.flatnonzero(~free)
        const = float(self.unary[fixed, y[fixed]].sum())
        a, b = self.edges[:, 0], self.edges[:, 1]
        fa, fb = free[a], free[b]
        both = ~fa & ~fb
        const += float(self.pairwise[np.flatnonzero(both), y[a[both]], y[b[both]]].sum())
        if not free.any():
            return None, const
        new = np.cumsum(free) - 1
        unary = self.unary[free].copy()
        e = np.flatnonzero(~fa & fb)  # fixed -> free: the row of the fixed class
        np.add.at(unary, new[b[e]], self.pairwise[e, y[a[e]], :])
        e = np.flatnonzero(fa & ~fb)  # free -> fixed: the column of the fixed class
        np.add.at(unary, new[a[e]], self.pairwise[e, :, y[b[e]]])
        keep = fa & fb
        return Energy(unary, new[self.edges[keep]], self.pairwise[keep]), const

    def score(self, Y):
        """Value of the energy at a labelling.

        Parameters
        ----------
        Y : array-like of shape (n_nodes, n_classes) or (n_nodes,)
            Indicator matrix (fractional values allowed), or one class index
            per node (-1 for unlabelled).

        Returns
        -------
        score : float
        """
        Y = self.as_indicator(Y)
        s = float(np.sum(Y * self.unary))
        if len(self.edges):
            yi = Y[self.edges[:, 0]]
            yj = Y[self.edges[:, 1]]
            s += float(np.einsum("el,elk,ek->", yi, self.pairwise, yj))
        return s

    def as_indicator(self, Y):
        """``Y`` as an ``(n_nodes, n_classes)`` float matrix (class indices one-hot)."""
        Y = np.asarray(Y)
        if Y.ndim == 1:
            if Y.shape != (self.n_nodes,):
                raise ValueError(f"labels must have shape ({self.n_nodes},), got {Y.shape}")
            if Y.size and Y.dtype.kind not in "iu":
                if Y.dtype.kind != "f" or not np.all(Y == np.round(Y)):
                    raise TypeError(f"labels must be class indices (ints), got dtype {Y.dtype}")
                Y = Y.astype(np.intp)
            if Y.size and Y.max() >= self.n_classes:
                raise ValueError(f"labels must lie in -1..{self.n_classes - 1}, got {Y.max()}")
            out = np.zeros((self.n_nodes, self.n_classes))
            ok = Y >= 0
            out[np.flatnonzero(ok), Y[ok]] = 1.0
            return out
        if Y.shape != self.unary.shape:
            raise ValueError(f"Y must have shape {self.unary.shape} (or be one class per "
                             f"node), got {Y.shape}")
        return Y.astype(float, copy=False)


@dataclass
class InferenceResult:
    """What a backend returns.

    Attributes
    ----------
    Y : ndarray of shape (n_nodes, n_classes)
        Indicator values; a relaxation may return fractional values.
    Z : ndarray of shape (n_edges, n_classes, n_classes) or None
        Pairwise indicator values for the edges of the energy that was
        solved, when they are not simply ``Y[i, l] * Y[j, k]``.
    labels : ndarray of shape (n_nodes,)
        One class per node, -1 where the backend left the node unlabelled
        (or gave it several classes).
    objective : float
        Energy of the returned solution (of the relaxation for fractional Y).
    optimal : bool
        Whether the backend proved the solution optimal for its problem.
    info : dict
        Backend-specific extras (status, timings, time-limit hits).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy, get_inference
    >>> e = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], np.zeros((1, 2, 2)))
    >>> res = get_inference("mip")(e)
    >>> res.labels.tolist(), res.objective, res.optimal
    ([0, 1], 1.5, True)
    """

    Y: np.ndarray
    labels: np.ndarray
    objective: float
    Z: np.ndarray = None
    optimal: bool = True
    info: dict = field(default_factory=dict)


def single_change_scores(energy, labels):
    """How the score of a labelling changes when one segment alone changes its label.

    For a labelling ``y`` of a scene and every segment ``i`` and class
    ``k``, the score of ``y`` with segment ``i`` alone relabelled ``k`` (its
    neighbours keep their labels) minus the score of ``y``::

        s_i(k) = U[i, k] + sum_{(i, j)} P[., k, y_j] + sum_{(j, i)} P[., y_j, k]
        D[i, k] = s_i(k) - s_i(y_i)

    so ``D[i, y_i] = 0``; for a segment left unlabelled (``-1``, which
    scores nothing) ``D[i, k] = s_i(k)``, the score gained by labelling it
    ``k``.  An unlabelled neighbour adds nothing.  No single change improves
    ``y`` exactly when every ``D <= 0``: so at an optimum of the energy
    (exact inference) every row's maximum, 0, is at the segment's own class.

    Given a 0/1 matrix instead (multi-label mode: no sum-to-one), ``D[i, a]``
    is the score with indicator ``(i, a)`` on minus the score with it off,
    every other indicator as given: ``D[i, a] = s_i(a)``, positive where
    switching attribute ``a`` on at segment ``i`` alone raises the score.

    Parameters
    ----------
    energy : Energy
        The scene's scores (e.g. from
        :meth:`ParsimoniousMRFClassifier.energies`); repeated, reversed and
        self-loop edges count as in :meth:`~sklearn_scenecrf.Energy.score`.
    labels : array-like of shape (n_nodes,) or (n_nodes, n_classes)
        Class index of every segment (int, -1 for unlabelled), or a 0/1
        indicator matrix.

    Returns
    -------
    D : ndarray of shape (n_nodes, n_classes)

    Notes
    -----
    ``O(n_edges * n_classes)`` for class indices and
    ``O(n_edges * n_classes ** 2)`` for an indicator matrix, after merging
    the energy's edges (:meth:`~sklearn_scenecrf.Energy.canonical`).

    With ``unary = [[1, 0], [0, 0.5]]`` and one edge ``(0, 1)`` scoring 2
    for classes ``(0, 1)``, the labelling ``[0, 1]`` scores 3.5; relabelling
    segment 0 loses its unary 1 and the edge's 2, segment 1 its 0.5 and the
    edge's 2: ``D = [[0, -3], [-2.5, 0]]``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.crf import Energy, single_change_scores
    >>> e = Energy(np.array([[1.0, 0.0], [0.0, 0.5]]), [[0, 1]],
    ...            np.array([[[0.0, 2.0], [0.0, 0.0]]]))
    >>> single_change_scores(e, [0, 1]).tolist()
    [[0.0, -3.0], [-2.5, 0.0]]
    """
    energy = energy.canonical()  # self loops folded into the unary, one edge per pair
    y = np.asarray(labels)
    n, K = energy.n_nodes, energy.n_classes
    if y.ndim == 2:
        if y.shape != (n, K):
            raise ValueError(f"labels has shape {y.shape}, expected ({n}, {K}) for an "
                             f"indicator matrix or ({n},) for class indices")
        if y.size and not np.isin(y, (0, 1)).all():
            raise ValueError("an indicator matrix of labels must hold 0 and 1 only")
        Y = y.astype(float)
        S = energy.unary.copy()
        a, b = energy.edges[:, 0], energy.edges[:, 1]
        np.add.at(S, a, np.einsum("elk,ek->el", energy.pairwise, Y[b]))
        np.add.at(S, b, np.einsum("elk,el->ek", energy.pairwise, Y[a]))
        return S
    if y.shape != (n,):
        raise ValueError(f"labels has shape {y.shape}, expected ({n},)")
    if y.size and y.dtype.kind not in "iu":
        raise TypeError(f"labels must be class indices (ints), got dtype {y.dtype}")
    if len(y) and (y.max() >= K or y.min() < -1):
        raise ValueError(f"labels must lie in -1..{K - 1}")
    y = y.astype(np.intp, copy=False)
    S = energy.unary.copy()
    a, b = energy.edges[:, 0], energy.edges[:, 1]
    e = np.arange(len(a))
    # an unlabelled neighbour has an all-zero indicator row: it adds nothing
    ok = y[b] >= 0
    np.add.at(S, a[ok], energy.pairwise[e[ok], :, y[b[ok]]])
    ok = y[a] >= 0
    np.add.at(S, b[ok], energy.pairwise[e[ok], y[a[ok]], :])
    lab = np.flatnonzero(y >= 0)
    S[lab] -= S[lab, y[lab]][:, None]
    return S
