"""Loss-augmented inference over the training scenes: the learners' oracles.

An oracle answers, for weights ``w`` and some training scenes ``i``, the
loss-augmented problem ``argmax_y Delta(y_i, y) + w . Psi(x_i, y)``: the joint
feature vector of its answer, the loss of that answer, whether the answer
is proved optimal and, where it has them, upper bounds on the maximum.
``exact`` says whether the oracle solves the problem the learner certifies
(the exact MIP, or a relaxation solved exactly: the LP or the roof dual,
which certify the relaxed SVM of Finley & Joachims 2008); a learner
certifies its optimum from bounds on every scene's maximum: an exact
oracle's optimal answers, or an oracle's dual bounds.

:class:`MPLPOracle` is the default's cheap one: compiled MPLP on every scene,
warm-started, with a dual bound per answer (optionally tightened by the
graph's triangles).  :class:`CertifyingOracle` asks the scenes whose bound is
loose again, tightened, then of an exact solver.
:class:`ExpansionOracle` is compiled alpha-expansion, without bounds.
:class:`CallbackOracle` wraps any per-scene solve function (the backends of
:mod:`~sklearn_scenecrf.inference` with their fallbacks).
"""

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["OracleAnswer", "Oracle", "ExpansionOracle", "MPLPOracle", "CertifyingOracle",
           "CallbackOracle"]


@dataclass
class OracleAnswer:
    """Loss-augmented labellings of some scenes.

    Attributes
    ----------
    psi : ndarray of shape (n_asked, n_weights)
        Joint feature vectors of the answers.
    loss : ndarray of shape (n_asked,)
        Their losses against the true labellings.
    optimal : ndarray of shape (n_asked,), bool
        Which answers are proved optimal for the oracle's problem.
    upper : ndarray of shape (n_asked,) or None
        Upper bounds on ``max_y Delta(y_i, y) + w . Psi(x_i, y)`` (inf where
        none is known), or None when the oracle gives none.  They certify
        the learner's primal objective even where answers are not optimal.
    """

    psi: np.ndarray
    loss: np.ndarray
    optimal: np.ndarray
    upper: np.ndarray = None


class Oracle:
    """Base class: ``oracle(w, samples=None) -> OracleAnswer``.

    Attributes
    ----------
    name : str
    exact : bool
        Whether the answers, where ``optimal``, solve the problem that the
        learner certifies.
    n_calls : int
        Scenes solved so far.
    seconds : float
        Time spent in the oracle.
    """

    name = "oracle"
    exact = False

    def __init__(self):
        self.n_calls = 0
        self.seconds = 0.0

    def __call__(self, w, samples=None):
        t = time.perf_counter()
        out = self._solve(np.asarray(w, dtype=float), samples)
        self.seconds += time.perf_counter() - t
        self.n_calls += len(out.loss)
        return out

    def _solve(self, w, samples):  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, exact={self.exact})"


class CallbackOracle(Oracle):
    """An oracle from a function ``solve(w, samples) -> (psis, losses, optimal[, upper])``.

    ``samples`` is a list of scene indices (all scenes when None); ``upper``,
    where given, bounds every scene's loss-augmented maximum (inf: no bound).
    """

    def __init__(self, solve, *, name, exact):
        super().__init__()
        self._fn = solve
        self.name = name
        self.exact = bool(exact)

    def _solve(self, w, samples):
        psis, losses, optimal, *upper = self._fn(w, samples)
        return OracleAnswer(np.asarray(psis, dtype=float), np.asarray(losses, dtype=float),
                            np.asarray(optimal, dtype=bool),
                            np.asarray(upper[0], dtype=float) if upper else None)


def _expansion_labels():
    """``labels(U, E, P, start)`` of the fast oracle: compiled where numba imports.

    Expansion moves from ICM's labelling of the unary argmax and, given a
    ``start`` (the scene's last answer), also from ICM's labelling of it;
    the better of the two.  Near the optimum the weights change little
    between rounds, and the last answer is a far better start than the
    unary argmax.
    """
    from ..crf import Energy
    from ..inference import use_compiled

    if use_compiled():
        from ..inference import compiled_expansion, compiled_icm, expansion_inference

        def labels(U, E, P, start=None):
            lab = expansion_inference(U, E, P)
            if start is None:
                return lab
            other = compiled_icm(U, E, P, start)
            other = compiled_expansion(U, E, P, other, 5, 2**10)
            other = compiled_icm(U, E, P, other)
            e = Energy(U, E, P)
            return other if e.score(other) > e.score(lab) else lab

        return labels
    from ..inference import expansion, icm, solve_expansion

    def labels(U, E, P, start=None):
        e = Energy(U, E, P)
        lab = solve_expansion(e).labels
        if start is None:
            return lab
        other = icm(e, expansion(e, icm(e, start), max_enumeration=2**10))
        return other if e.score(other) > e.score(lab) else lab

    return labels


def _meets(upper, value):
    """Whether each bound is met by its labelling's value (to rounding): proved optimal."""
    return upper - value <= 1e-9 * np.maximum(1.0, np.abs(value))


class ExpansionOracle(Oracle):
    """Loss-augmented alpha-expansion over single-label scenes, batched.

    Energies and joint features of all the training scenes are one matrix
    product each, instead of a few small ones per scene; the scenes' labels
    come from compiled expansion moves (ICM, alpha-expansion with QPBO moves,
    ICM), a local optimum: ``exact`` is False and no answer is ``optimal``.

    Parameters
    ----------
    jfm : JointFeatureMap
    preps : list of dict
        :meth:`JointFeatureMap.prepare` of every training scene.
    loss_unary, loss_const : list
        Per scene, the loss as ``const + sum(unary * Y)``.
    """

    name = "expansion (batched)"
    exact = False

    def __init__(self, jfm, preps, loss_unary, loss_const):
        super().__init__()
        self.jfm = jfm
        self.preps = preps
        self.loss_unary = loss_unary
        self.loss_const = np.asarray(loss_const, dtype=float)
        self._labels = _expansion_labels()
        n = len(preps)
        K = jfm.n_classes
        self.n_samples = n
        nodes = np.array([len(p["X"]) for p in preps])
        self._node_ptr = np.concatenate([[0], np.cumsum(nodes)])
        self._X = np.vstack([p["X"] for p in preps])
        self._LU = np.vstack(loss_unary)
        self._node_scene = np.repeat(np.arange(n), nodes)
        # directed edges, numbered globally
        n_edges = np.array([len(p["edges"]) for p in preps])
        self._edge_scene = np.repeat(np.arange(n), n_edges)
        off = self._node_ptr[:-1]
        self._src = np.concatenate([p["edges"][:, 0] + o for p, o in zip(preps, off)]) \
            if n_edges.sum() else np.zeros(0, dtype=np.intp)
        self._dst = np.concatenate([p["edges"][:, 1] + o for p, o in zip(preps, off)]) \
            if n_edges.sum() else np.zeros(0, dtype=np.intp)
        self._F = [np.vstack([p["F"][b] for p in preps]) for b in range(len(jfm.blocks))]
        # canonical merge of every scene, with global offsets; scenes whose
        # pairs repeat fall back to the energy's own merge
        canon = np.array([len(p["canon"]) for p in preps])
        self._canon_ptr = np.concatenate([[0], np.cumsum(canon)])
        self._edge_ptr = np.concatenate([[0], np.cumsum(n_edges)])
        self._batched = all(p.get("merge") is not None for p in preps)
        if self._batched and n_edges.sum():
            fwd, to_f, bwd, to_b = [], [], [], []
            for p, eo, co in zip(preps, self._edge_ptr[:-1], self._canon_ptr[:-1]):
                f, tf, b, tb = p["merge"]
                fwd.append(f + eo)
                to_f.append(tf + co)
                bwd.append(b + eo)
                to_b.append(tb + co)
            self._merge = tuple(np.concatenate(a).astype(np.intp)
                                for a in (fwd, to_f, bwd, to_b))
        else:
            self._merge = None
        self._pair_rows = [np.cumsum(b.mask.ravel()) - 1 for b in jfm.blocks]
        self._K = K
        # every node's class in its scene's last answer (-1: none yet): the next start
        self._last = np.full(self._node_ptr[-1], -1, dtype=np.intp)

    def _energies(self, w):
        """Unary (total_nodes, K) and canonical pairwise (total_canon, K, K) of all scenes."""
        jfm, K = self.jfm, self._K
        parts = jfm.split(w)
        U = self._X @ parts[0].T + self._LU
        if not jfm.blocks or not len(self._src):
            return U, None
        pair = None
        for b, F, W in zip(jfm.blocks, self._F, parts[1:]):
            if b.mask.all() and pair is None:
                pair = F @ W.T
            else:
                if pair is None:
                    pair = np.zeros((len(F), K * K))
                pair[:, b.mask.ravel()] += F @ W.T
        pair = pair.reshape(-1, K, K)
        if self._merge is None:
            return U, pair
        fwd, to_f, bwd, to_b = self._merge
        merged = np.zeros((self._canon_ptr[-1], K, K))
        merged[to_f] = pair[fwd]
        merged[to_b] += pair[bwd].transpose(0, 2, 1)
        return U, merged

    def _scene(self, i, w, U, P, few):
        """Scene ``i``'s canonical loss-augmented energy as arrays ``(U, E, P)``."""
        from ..crf import Energy

        a, b = self._node_ptr[i], self._node_ptr[i + 1]
        if few:
            e = self.jfm.energy(self.preps[i], w, unary_extra=self.loss_unary[i],
                                canonical=True)
            return e.unary, np.ascontiguousarray(e.edges, dtype=np.intp), \
                np.ascontiguousarray(e.pairwise)
        if P is None:
            return U[a:b], np.zeros((0, 2), dtype=np.intp), None
        if self._merge is not None:
            c0, c1 = self._canon_ptr[i], self._canon_ptr[i + 1]
            E, Pi = self.preps[i]["canon"], P[c0:c1]
        else:
            e0, e1 = self._edge_ptr[i], self._edge_ptr[i + 1]
            canon = Energy(U[a:b], self.preps[i]["edges"], P[e0:e1]).canonical()
            E, Pi = canon.edges, canon.pairwise
        return (np.ascontiguousarray(U[a:b]), np.ascontiguousarray(E, dtype=np.intp),
                np.ascontiguousarray(Pi))

    def _label(self, i, U, E, P, start):
        """Scene ``i``'s labels and an upper bound on its score (inf: none)."""
        return self._labels(U, E, P, start), np.inf

    def _solve(self, w, samples):
        n = self.n_samples
        idx = np.arange(n) if samples is None else np.asarray(samples, dtype=np.intp)
        # a few scenes (BCFW asks one at a time): their own energies, not all
        few = samples is not None and 4 * len(idx) < n
        U, P = (None, None) if few else self._energies(w)
        labels = np.empty(self._node_ptr[-1], dtype=np.intp)
        bound = np.full(len(idx), np.inf)
        for k, i in enumerate(idx):
            a, b = self._node_ptr[i], self._node_ptr[i + 1]
            Ui, Ei, Pi = self._scene(i, w, U, P, few)
            if not len(Ei):  # no pairwise terms: the unary argmax is optimal
                labels[a:b] = np.argmax(Ui, axis=1)
                bound[k] = Ui.max(axis=1, initial=0.0).sum() if Ui.shape[1] else 0.0
                continue
            labels[a:b], bound[k] = self._label(i, Ui, Ei, Pi,
                                                self._last[a:b] if self._last[a] >= 0 else None)
        asked = np.isin(self._node_scene, idx)
        self._last[asked] = labels[asked]
        psi = self.psi_of_labels(labels, idx)
        loss = self.loss_of_labels(labels, idx)
        # the scores in the loss-augmented energy: w . psi + the loss's unary part
        upper = bound + self.loss_const[idx]
        value = loss + psi @ w
        optimal = _meets(upper, value)
        upper = np.maximum(upper, value)
        return OracleAnswer(psi, loss, optimal, None if np.all(np.isinf(bound)) else upper)

    def remember(self, samples, labels):
        """Start the next answers for scenes ``samples`` from these labellings (None: skip)."""
        for i, lab in zip(samples, labels):
            a, b = self._node_ptr[i], self._node_ptr[i + 1]
            if lab is not None and len(lab) == b - a and np.all(lab >= 0):
                self._last[a:b] = lab

    def loss_of_labels(self, labels, idx=None):
        """Losses of integral labellings of scenes ``idx`` (as in :meth:`psi_of_labels`)."""
        n = self.n_samples
        idx = np.arange(n) if idx is None else np.asarray(idx, dtype=np.intp)
        sel = np.zeros(n, dtype=bool)
        sel[idx] = True
        nodes = np.flatnonzero(sel[self._node_scene])
        per = np.bincount(self._node_scene[nodes], self._LU[nodes, labels[nodes]], minlength=n)
        return self.loss_const[idx] + per[idx]

    def psi_of_labels(self, labels, idx=None):
        """Joint feature vectors of integral labellings of scenes ``idx`` (all by default).

        ``labels`` holds one class per node of all scenes, laid out as the
        scenes' nodes in order; only the nodes of ``idx`` are read.
        """
        jfm, K = self.jfm, self._K
        n = self.n_samples
        idx = np.arange(n) if idx is None else np.asarray(idx, dtype=np.intp)
        sel = np.zeros(n, dtype=bool)
        sel[idx] = True
        where = np.full(n, -1)
        where[idx] = np.arange(len(idx))
        m = len(idx)
        nodes = np.flatnonzero(sel[self._node_scene])
        rows = where[self._node_scene[nodes]] * K + labels[nodes]
        S = sp.csr_array((np.ones(len(nodes)), (rows, nodes)),
                         shape=(m * K, len(labels)))
        out = [np.asarray(S @ self._X).reshape(m, -1)]
        if jfm.blocks and not len(self._src):  # no edges anywhere: the pairwise part is 0
            out.append(np.zeros((m, jfm.size - jfm.node_size)))
        elif jfm.blocks:
            edges = np.flatnonzero(sel[self._edge_scene])
            li, lj = labels[self._src[edges]], labels[self._dst[edges]]
            for b, F, pr in zip(jfm.blocks, self._F, self._pair_rows):
                on = b.mask[li, lj]
                e = edges[on]
                r = where[self._edge_scene[e]] * b.n_pairs + pr[li[on] * K + lj[on]]
                S = sp.csr_array((np.ones(len(e)), (r, e)), shape=(m * b.n_pairs, len(F)))
                out.append(np.asarray(S @ F).reshape(m, -1))
        return np.hstack(out)


class MPLPOracle(ExpansionOracle):
    """Loss-augmented MPLP over single-label scenes, batched, with dual bounds.

    Every scene keeps its MPLP messages (Globerson & Jaakkola 2008) from one
    call to the next: between rounds the weights change little, and the old
    messages start the new bound close to its optimum.  With ``triangles``
    the relaxation is tightened, as a scene needs it, by the
    consistency of its graph's triangles (Sontag et al. 2008,
    :func:`~sklearn_scenecrf.inference._graphcut.mplp_triangles`), which closes most of
    the local polytope's gap on non-associative models; the active triangles
    are kept between calls too.  The beliefs are decoded by ICM (and the last
    labelling polished by expansion moves); each answer comes with the bound,
    an upper bound on the scene's loss-augmented score, so that answers whose
    bound they meet are ``optimal`` and the learner's primal objective is
    certified by the bounds even where they are not.  Where even the
    tightened bound is loose, only an exact solver closes the gap
    (:class:`CertifyingOracle`).

    Parameters
    ----------
    jfm, preps, loss_unary, loss_const
        As for :class:`ExpansionOracle`.
    atol : float, default=1e-6
        A scene's search stops once its bound is within ``atol`` of its best
        labelling's score.
    max_sweeps : int, default=100
        MPLP passes over the edges (and active triangles) per scene and call.
    triangles : bool, default=False
        Tighten the relaxation by triangles (needs numba; ignored without).
        Its state is kept apart from the plain messages, which start it.
    """

    exact = False

    def __init__(self, jfm, preps, loss_unary, loss_const, *, atol=1e-6, max_sweeps=100,
                 triangles=False):
        super().__init__(jfm, preps, loss_unary, loss_const)
        self.atol = float(atol)
        self.max_sweeps = int(max_sweeps)
        self.triangles = bool(triangles)
        self._messages = [None] * self.n_samples
        self._triangles = [None] * self.n_samples
        from ..inference import use_compiled

        self._fast = use_compiled()

    @property
    def name(self):
        return ("mplp with triangles (compiled, bounded)" if self.triangles and self._fast
                else "mplp (compiled, bounded)")

    def _label(self, i, U, E, P, start):
        if not self._fast:  # numpy MPLP (no warm start) and the Python expansion moves
            from ..crf import Energy
            from ..inference import mplp

            e = Energy(U, E, P)
            lab = self._labels(U, E, P, start)
            res = mplp(e, max_iter=self.max_sweeps, target=e.score(lab))
            return lab, res.bound
        from ..inference import TriangleMessages, mplp_decode, mplp_triangles

        K = U.shape[1]
        m = self._messages[i]
        if m is None or m[0].shape != (len(E), K):
            m = self._messages[i] = (np.zeros((len(E), K)), np.zeros((len(E), K)))
        if self.triangles:
            st = self._triangles[i]
            if st is None or st.shape != (len(U), len(E), K):
                st = TriangleMessages(len(U), E, K)
                st.li[:], st.lj[:] = m  # from the edges' own messages
            lab, _, bound, self._triangles[i] = mplp_triangles(
                U, E, P, st, start, max_rounds=self.max_sweeps // 10, atol=self.atol)
            return lab, bound
        lab, _, bound, _ = mplp_decode(U, E, P, m, start, max_sweeps=self.max_sweeps,
                                          atol=self.atol)
        return lab, bound


class CertifyingOracle(Oracle):
    """A bounded oracle whose loose answers go to an exact one.

    ``base`` (an :class:`MPLPOracle`) answers every scene; the scenes whose
    bound is more than ``atol`` above their answer's value are asked again of
    ``exact`` (the MIP), whose optimal answers have no gap at all.  The
    answers are optimal, or bounded within ``atol``, wherever ``exact``
    finished: what a learner needs to certify its optimum while the exact
    solver runs on the few scenes whose relaxation is not tight.  A scene on
    which ``exact`` did not prove its answer (a time limit) is not asked
    again (``gave_up``): its bound stands, so that a fit that cannot be
    certified stops instead of spending the budget every round.

    Parameters
    ----------
    base : MPLPOracle
    exact : Oracle
        Exact (``exact=True``), asked with ``samples``.
    atol : float
    deepen : float, default=10
        The loose scenes are first asked of ``base`` again with ``deepen``
        times its ``max_sweeps`` (1: not at all); only those still loose go
        to ``exact``.
    tighten : bool, default=True
        Ask them again with ``base.triangles`` on: MPLP tightened by
        triangles, which proves many scenes the local polytope does not.
    """

    exact = True

    def __init__(self, base, exact, *, atol, deepen=10, tighten=True):
        super().__init__()
        self.deepen = float(deepen)
        self.tighten = bool(tighten)
        self.base = base
        self.exact_oracle = exact
        self.atol = float(atol)
        self.name = f"{base.name} + {exact.name} where its bound is loose"
        self.n_exact = 0
        self.gave_up = set()

    def _solve(self, w, samples):
        a = self.base(w, samples)
        n = self.base.n_samples
        idx = np.arange(n) if samples is None else np.asarray(samples, dtype=np.intp)
        value = a.loss + a.psi @ w
        upper = np.full(len(idx), np.inf) if a.upper is None else a.upper.copy()
        # a scene the exact oracle could not prove within its budget is not asked
        # again: its bound stands, and the fit reports the gap it leaves
        loose = np.flatnonzero((upper - value > self.atol) & ~np.isin(idx, list(self.gave_up)))
        psi, loss, optimal = a.psi.copy(), a.loss.copy(), a.optimal.copy()
        if len(loose) and self.deepen > 1 and hasattr(self.base, "max_sweeps"):
            # first the bounded oracle itself, longer: it often proves them
            sweeps, tri = self.base.max_sweeps, getattr(self.base, "triangles", False)
            self.base.max_sweeps = int(sweeps * self.deepen)
            self.base.triangles = self.tighten or tri
            try:
                d = self.base(w, idx[loose].tolist())
            finally:
                self.base.max_sweeps, self.base.triangles = sweeps, tri
            d_value = d.loss + d.psi @ w
            better = d_value > value[loose]
            rows = loose[better]
            psi[rows], loss[rows] = d.psi[better], d.loss[better]
            value[rows] = d_value[better]
            if d.upper is not None:
                upper[loose] = np.maximum(np.minimum(upper[loose], d.upper), value[loose])
            optimal[loose] |= _meets(upper[loose], value[loose])
            loose = loose[upper[loose] - value[loose] > self.atol]
        if len(loose):
            self.n_exact += len(loose)
            b = self.exact_oracle(w, idx[loose].tolist())
            self.gave_up.update(idx[loose][~b.optimal].tolist())
            b_value = b.loss + b.psi @ w
            better = b.optimal | (b_value > value[loose])
            rows = loose[better]
            psi[rows], loss[rows] = b.psi[better], b.loss[better]
            proved = b.optimal[better]
            optimal[rows] = proved
            upper[rows] = np.where(proved, b_value[better], upper[rows])
            if b.upper is not None:  # a stopped search's bound may be the tighter
                upper[loose] = np.minimum(upper[loose], np.maximum(b.upper, value[loose]))
                upper[loose] = np.maximum(upper[loose], np.where(better, b_value,
                                                                 value[loose]))
        return OracleAnswer(psi, loss, optimal, upper)
