"""`ParsimoniousMRFClassifier`: the paper's MRF learned by a structural SVM."""

import functools
import time
import warnings
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_is_fitted

from .cutting_plane import one_slack_cutting_plane
from .graph import check_graphs
from .inference import INFERENCE_METHODS, _qpbo_complete, get_inference
from .metrics import UNLABELLED
from .mip import WarmStartLP
from .potentials import POTENTIALS, JointFeatureMap

__all__ = ["ParsimoniousMRFClassifier"]


def _chunks(n, n_chunks):
    return [c for c in np.array_split(np.arange(n), max(1, min(n, n_chunks))) if len(c)]


def _loss_augmented_chunk(jfm, preps, loss_unary, loss_const, w, method, multilabel,
                          time_limit):
    """Loss-augmented inference on a few scenes: joint features and losses."""
    infer = get_inference(method)
    psis, losses = [], []
    for prep, lu, lc in zip(preps, loss_unary, loss_const):
        energy = jfm.energy(prep, w, unary_extra=lu)
        res = infer(energy, multilabel=multilabel, time_limit=time_limit)
        psis.append(jfm.psi(prep, res.Y, res.Z))
        losses.append(lc + float(np.sum(lu * res.Y)))
    return psis, losses


def _predict_chunk(jfm, preps, w, method, multilabel, time_limit):
    infer = get_inference(method)
    out = []
    for prep in preps:
        res = infer(jfm.energy(prep, w), multilabel=multilabel, time_limit=time_limit)
        out.append((res.labels, res.Y, res.objective, res.info.get("seconds")))
    return out


class ParsimoniousMRFClassifier(ClassifierMixin, BaseEstimator):
    """Segment labelling with the paper's Markov random field and a structural SVM.

    The score of a labelling ``y`` of a scene ``x`` is the paper's Eq. 2:
    node potentials ``w_n^k . phi_n(i)`` plus, for every edge ``(i, j)`` and
    every edge-feature type ``t``, ``w_t^{lk} . phi_t(i, j)`` for the class
    pairs ``(l, k)`` in the type's set ``T_t``.  The weights are learned by
    the 1-slack cutting-plane structural SVM with margin rescaling, and
    labels are predicted by maximising the score with a chosen inference
    backend.

    Read more in the :ref:`User Guide <model>`; see
    :ref:`sphx_glr_auto_examples_plot_inference_methods.py` for the
    inference trade-offs.

    Parameters
    ----------
    C : float, default=1.0
        Weight of the slack against ``1/2 ||w||^2``; the slack bounds the
        mean over scenes of the per-scene loss, a share of wrong segments.
        SVM-struct (used by the paper's authors, n-slack, objective
        ``1/2 ||w||^2 + c/n sum_i xi_i``) with the loss normalised by the
        ``N K`` node indicators (a wrong segment flips two of them, so their
        loss is ``2/K`` times ours) has the same optimum as ours with
        ``C = c K / 2``: their ``c = 0.001`` is ``C ~ 0.0085`` for ``K = 17``
        at ``edge_scale=1``.  With binary features that have hundreds of
        ones the training scenes are often separable, and then every ``C``
        above some value gives the same model; search it on a log grid
        over several decades, down to where it starts to matter.
    potentials : {"parsimonious", "associative", "non_associative", \
            "node_only"} or dict, default="parsimonious"
        Which class pairs every edge-feature type is used on.
        ``"parsimonious"``: type ``"associative"`` on the object-part pairs
        (``object_parts``) and every other type on all ``K**2`` ordered
        pairs.  ``"associative"``: all edge features on ``{(k, k)}``.
        ``"non_associative"``: all edge features on all pairs.
        ``"node_only"``: no edges (a multi-class SVM).  A dict maps each
        edge-feature type to ``"associative"``, ``"non_associative"`` or
        ``"object_associative"``.
    object_parts : list of list of labels, default=None
        The classes that are parts of one object, e.g.
        ``[["tableTop", "tableLeg", "tableDrawer"], ...]``.  Without it the
        object-associative set is just ``{(k, k)}``.  Classes missing from
        the training labels are left out with a warning.
    inference : str or callable, default="mip"
        Backend used by :meth:`predict`: ``"mip"`` (exact), ``"lp"``
        (relaxation, rounded), ``"qpbo"`` (graph cut; may leave segments
        unlabelled), ``"qpbo_complete"`` (graph cut, then expansion moves:
        every segment labelled),
        ``"pulp"`` / ``"pulp:<SOLVER>"``, or a callable.
    train_inference : str or callable, default="lp"
        Backend for loss-augmented inference while learning.  Relaxations
        (``"lp"``, ``"qpbo"``) return fractional labellings, which the
        learner uses as they are (Finley & Joachims 2008).  With ``"lp"`` or
        ``"mip"`` the rounds start with the fast ``"qpbo_complete"`` oracle (QPBO,
        then expansion moves) and switch to the named backend
        once it finds no violated constraint, so that the named backend
        certifies convergence but runs far fewer times.
    edge_scale : float or "auto", default="auto"
        Factor on every edge feature (not on the constant that gives each
        class pair its prior).  With one ``C`` for all weights it sets how
        strongly the pairwise weights are regularised against the node
        weights: their penalty is divided by ``edge_scale**2``.  ``"auto"``
        gives the edge features, summed over the training scenes, the same
        squared norm as the node features, so that scenes with many more
        edges than nodes do not let the pairwise terms fit the training
        scenes almost for free (see ``edge_scale_``).
    loss : {"micro", "macro"}, default="micro"
        Hamming loss over segments (``"micro"``) or with every segment
        weighted by the inverse frequency of its true class in the training
        data (``"macro"``, favours rare classes).
    multilabel : bool, default=False
        Attribute mode: targets are 0/1 matrices ``(n_nodes, n_attributes)``,
        there is no sum-to-one constraint, the loss is the Hamming loss over
        attributes and :meth:`predict` returns indicator matrices.
    tol : float, default=1e-3
        Stop when the most violated constraint is violated by at most this
        much (in units of the loss, a share of segments).
    max_iter : int, default=300
        Maximum number of rounds of loss-augmented inference.
    time_limit : float, default=None
        Seconds allowed per scene for inference in :meth:`predict` (and for
        MIP loss-augmented inference); when hit, the best solution found is
        used and a warning is issued.  The warm-started LP of learning runs
        without a limit, since only an optimal LP certifies convergence.
    n_jobs : int, default=None
        Scenes solved in parallel, through ``sklearn.utils.parallel``.
    verbose : int, default=0
        Progress of learning.
    random_state : int, RandomState instance or None, default=None
        Learning and inference are deterministic; kept so that a pipeline
        can pass one seed everywhere.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Class labels (attribute indices in multi-label mode).
    coef_ : ndarray of shape (n_weights,)
        All weights, laid out as described by ``feature_map_``.
    feature_map_ : JointFeatureMap
        The joint feature map: class-pair sets and weight layout.
    n_iter_ : int
        Rounds of loss-augmented inference run.
    converged_ : bool
        Whether the cutting plane stopped within ``tol``.
    training_history_ : list of dict
        Violation, slack, loss and seconds per round.
    n_features_in_ : int
        Number of node features.
    edge_scale_ : float
        The factor applied to the edge features.

    Examples
    --------
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
    >>> graphs = make_scene_graphs(n_scenes=6, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(C=10.0).fit(graphs)
    >>> labels = clf.predict(graphs[:1])
    >>> labels[0].shape == graphs[0].labels.shape
    True
    """

    _parameter_constraints = {
        "C": [Interval(Real, 0, None, closed="neither")],
        "potentials": [StrOptions(set(POTENTIALS)), dict],
        "object_parts": [list, tuple, None],
        "inference": [StrOptions(set(INFERENCE_METHODS)), str, callable],
        "train_inference": [StrOptions(set(INFERENCE_METHODS)), str, callable],
        "edge_scale": [Interval(Real, 0, None, closed="neither"), StrOptions({"auto"})],
        "loss": [StrOptions({"micro", "macro"})],
        "multilabel": ["boolean"],
        "tol": [Interval(Real, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "time_limit": [Interval(Real, 0, None, closed="neither"), None],
        "n_jobs": [Integral, None],
        "verbose": ["verbose"],
        "random_state": ["random_state"],
    }

    def __init__(self, *, C=1.0, potentials="parsimonious", object_parts=None,
                 inference="mip", train_inference="lp", edge_scale="auto", loss="micro",
                 multilabel=False, tol=1e-3, max_iter=300, time_limit=None,
                 n_jobs=None, verbose=0, random_state=None):
        self.C = C
        self.potentials = potentials
        self.object_parts = object_parts
        self.inference = inference
        self.train_inference = train_inference
        self.edge_scale = edge_scale
        self.loss = loss
        self.multilabel = multilabel
        self.tol = tol
        self.max_iter = max_iter
        self.time_limit = time_limit
        self.n_jobs = n_jobs
        self.verbose = verbose
        self.random_state = random_state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False
        tags.input_tags.sparse = False
        tags.target_tags.required = False
        tags.classifier_tags.multi_label = True
        return tags

    # -- targets ------------------------------------------------------------------
    def _targets(self, graphs, y):
        if y is None:
            attr = "attributes" if self.multilabel else "labels"
            y = [getattr(g, attr) for g in graphs]
            missing = [i for i, v in enumerate(y) if v is None]
            if missing:
                raise ValueError(
                    f"y is None and graphs {missing[:5]} carry no {attr}; pass y "
                    f"or build the graphs with {attr}")
        else:
            if isinstance(y, np.ndarray) and y.ndim == 1 and y.dtype != object \
                    and len(graphs) != len(y):
                raise ValueError(
                    "y must be a list with one label array per graph, got a flat array")
            y = list(y)
            if len(y) != len(graphs):
                raise ValueError(f"X has {len(graphs)} graphs but y has {len(y)} label arrays")
        out = []
        for i, (g, v) in enumerate(zip(graphs, y)):
            v = np.asarray(v)
            want = (g.n_nodes,) if not self.multilabel else (g.n_nodes, None)
            if v.ndim != len(want) or v.shape[0] != g.n_nodes:
                kind = "(n_nodes, n_attributes) indicator matrix" if self.multilabel \
                    else "(n_nodes,) label array"
                raise ValueError(
                    f"y[{i}] has shape {v.shape}, expected a {kind} with n_nodes={g.n_nodes}")
            out.append(v)
        return out

    def _encode(self, y_list):
        """Per-scene indicator matrices from labels (fit-time classes)."""
        K = len(self.classes_)
        Ys = []
        for i, v in enumerate(y_list):
            if self.multilabel:
                if v.shape[1] != K:
                    raise ValueError(f"y[{i}] has {v.shape[1]} attributes, expected {K}")
                Ys.append(v.astype(float))
                continue
            idx = np.searchsorted(self.classes_, v)
            idx = np.clip(idx, 0, K - 1)
            bad = self.classes_[idx] != v
            if bad.any():
                raise ValueError(
                    f"y[{i}] holds labels unknown to the classifier: "
                    f"{sorted(set(np.asarray(v)[bad].tolist()))[:5]}")
            Y = np.zeros((len(v), K))
            Y[np.arange(len(v)), idx] = 1.0
            Ys.append(Y)
        return Ys

    def _object_parts_idx(self):
        if self.object_parts is None or self.multilabel:
            return None
        out, absent = [], set()
        for obj in self.object_parts:
            obj = np.asarray(list(obj))
            idx = np.searchsorted(self.classes_, obj)
            idx = np.clip(idx, 0, len(self.classes_) - 1)
            known = self.classes_[idx] == obj
            absent.update(obj[~known].tolist())
            if known.any():
                out.append(idx[known])
        if absent:
            # a small training fold may lack a part; a misspelt name looks the same
            warnings.warn(f"object_parts names classes that are not in the training labels "
                          f"and are left out: {sorted(absent)}", UserWarning, stacklevel=3)
        return out

    # -- fit ----------------------------------------------------------------------
    def fit(self, X, y=None):
        """Learn the weights from labelled scene graphs.

        Parameters
        ----------
        X : list of SceneGraph
        y : list of array-like, default=None
            One label array per graph (or 0/1 attribute matrix in multi-label
            mode); default the graphs' own ``labels`` (``attributes``).

        Returns
        -------
        self : ParsimoniousMRFClassifier
        """
        self._validate_params()
        graphs = check_graphs(X)
        y_list = self._targets(graphs, y)
        if self.multilabel:
            A = {v.shape[1] for v in y_list}
            if len(A) != 1:
                raise ValueError(f"attribute matrices have different widths {sorted(A)}")
            self.classes_ = np.arange(A.pop())
        else:
            allv = np.concatenate(y_list)
            if allv.dtype.kind in "OUS":
                allv = allv.astype(str)
                y_list = [v.astype(str) for v in y_list]
            elif allv.dtype.kind == "f":
                if not np.all(np.isfinite(allv)) or np.any(allv != np.round(allv)):
                    raise ValueError("y holds non-integer or NaN class labels")
            self.classes_ = np.unique(allv)
            marker = UNLABELLED["str"] if self.classes_.dtype.kind in "US" else UNLABELLED["int"]
            if np.isin(marker, self.classes_):
                raise ValueError(f"{marker!r} is reserved for unlabelled segments "
                                 "and cannot be a class")
            if len(self.classes_) < 2:
                raise ValueError("need at least two classes in the training labels")
        Ys = self._encode(y_list)
        types = {}
        for i, g in enumerate(graphs):
            sizes = {t: f.shape[1] for t, f in g.edge_features.items()}
            if g.n_edges and not sizes and self.potentials != "node_only":
                raise ValueError(f"X[{i}] has edges but no edge features")
            for t, d in sizes.items():
                if types.setdefault(t, d) != d:
                    raise ValueError(f"edge-feature type {t!r} has {d} columns in X[{i}], "
                                     f"{types[t]} elsewhere")
        for i, g in enumerate(graphs):
            if g.n_edges and set(g.edge_features) != set(types):
                raise ValueError(
                    f"X[{i}] has edge-feature types {sorted(g.edge_features)}, "
                    f"others have {sorted(types)}")
        self.n_features_in_ = graphs[0].node_features.shape[1]
        self.edge_feature_sizes_ = dict(types)
        self.edge_scale_ = self._edge_scale(graphs)
        jfm = JointFeatureMap(len(self.classes_), self.n_features_in_, types,
                              self.potentials, self._object_parts_idx(), self.edge_scale_)
        self.feature_map_ = jfm
        preps = [self._prepare(g) for g in graphs]
        psi_true = np.array([jfm.psi(p, Y) for p, Y in zip(preps, Ys)])
        loss_unary, loss_const = self._loss_terms(Ys)
        method = self.train_inference
        get_inference(method)  # fail early on a bad name
        chunks = _chunks(len(graphs), self._n_workers())
        parallel = Parallel(n_jobs=self.n_jobs)
        timings = []

        def timed(solve):
            def oracle(w):
                t = time.perf_counter()
                psis, losses = solve(w)
                timings.append(time.perf_counter() - t)
                return np.asarray(psis), np.asarray(losses)

            return oracle

        def chunked(infer, multilabel, time_limit):
            def solve(w):
                args = [(jfm, [preps[i] for i in c], [loss_unary[i] for i in c],
                         [loss_const[i] for i in c], w, infer, multilabel, time_limit)
                        for c in chunks]
                f = _loss_augmented_chunk
                # one chunk: no worker pool to start
                res = parallel(delayed(f)(*a) for a in args) if len(args) > 1 \
                    else [f(*a) for a in args]
                return [p for r in res for p in r[0]], [v for r in res for v in r[1]]

            return timed(solve)

        if method == "lp" and not self.multilabel:
            # one persistent LP per scene, built on its first energy: only the
            # costs change between rounds
            warm = [None] * len(preps)
            threads = Parallel(n_jobs=self.n_jobs, prefer="threads")

            def warm_one(i, w):
                energy = jfm.energy(preps[i], w, unary_extra=loss_unary[i])
                if warm[i] is None:
                    warm[i] = WarmStartLP(energy.edges, *energy.unary.shape)
                # no time limit while learning: a stopped LP is no valid cutting plane
                res = warm[i].solve(energy)
                return (jfm.psi(preps[i], res.Y, res.Z),
                        loss_const[i] + float(np.sum(loss_unary[i] * res.Y)))

            # HiGHS releases the GIL, so threads share the persistent models
            oracle = timed(lambda w: zip(*threads(
                delayed(warm_one)(i, w) for i in range(len(preps)))))
        else:
            oracle = chunked(method, self.multilabel, self.time_limit)
        oracles = [oracle]
        if method in ("lp", "mip", "qpbo_complete") and not self.multilabel and jfm.blocks:
            # cheaper rounds first, the named oracle certifies the end: graph
            # cut and expansion alone (half the cost of qpbo_complete's MPLP
            # start, good enough while w is far off), then qpbo_complete
            cheap = [functools.partial(_qpbo_complete, mplp_iter=0)]
            if method != "qpbo_complete":
                cheap.append(_qpbo_complete)
            oracles[:0] = [chunked(c, False, None) for c in cheap]
        t0 = time.perf_counter()
        result = one_slack_cutting_plane(
            psi_true, oracles, self.C, tol=self.tol, max_iter=self.max_iter,
            verbose=self.verbose)
        self.fit_seconds_ = time.perf_counter() - t0
        self.inference_seconds_ = float(np.sum(timings))
        if not result.converged:
            warnings.warn(
                f"the cutting plane did not reach tol={self.tol} in "
                f"max_iter={self.max_iter} rounds; increase max_iter or tol",
                UserWarning, stacklevel=2)
        self.coef_ = result.w
        self.n_iter_ = result.n_iter
        self.converged_ = result.converged
        self.training_history_ = result.history
        return self

    def _edge_scale(self, graphs):
        if self.edge_scale != "auto":
            return float(self.edge_scale)
        node = sum(float(np.sum(g.node_features ** 2)) for g in graphs)
        edge = sum(float(np.sum(f ** 2)) for g in graphs for f in g.edge_features.values())
        return float(np.sqrt(node / edge)) if edge > 0 and node > 0 else 1.0

    def _n_workers(self):
        from joblib import effective_n_jobs

        return effective_n_jobs(self.n_jobs)

    def _prepare(self, graph):
        prep = self.feature_map_.prepare(graph)
        return prep

    def _loss_terms(self, Ys):
        """Linear loss ``Delta(Y, Yhat) = const + sum(unary * Yhat)`` per scene."""
        K = len(self.classes_)
        if self.loss == "macro" and not self.multilabel:
            counts = np.sum([Y.sum(axis=0) for Y in Ys], axis=0)
            present = counts > 0
            cw = np.where(present, counts.sum() / (present.sum() * np.maximum(counts, 1)), 0.0)
        else:
            cw = np.ones(K)
        unary, const = [], []
        for Y in Ys:
            n = len(Y)
            if self.multilabel:
                scale = np.full((n, 1), 1.0 / (n * K))
            else:
                scale = (Y @ cw)[:, None] / (2.0 * n)
            unary.append(scale * (1.0 - 2.0 * Y))
            const.append(float(np.sum(scale * Y)))
        return unary, const

    # -- predict ------------------------------------------------------------------
    def _check_X(self, X):
        check_is_fitted(self)
        graphs = check_graphs(X)
        for i, g in enumerate(graphs):
            if g.node_features.shape[1] != self.n_features_in_:
                raise ValueError(
                    f"X[{i}] has {g.node_features.shape[1]} node features, the "
                    f"classifier was fitted with {self.n_features_in_}")
            if g.n_edges and self.feature_map_.blocks:
                for t, d in self.edge_feature_sizes_.items():
                    if t not in g.edge_features:
                        raise ValueError(f"X[{i}] lacks edge-feature type {t!r}")
                    if g.edge_features[t].shape[1] != d:
                        raise ValueError(
                            f"X[{i}] edge-feature type {t!r} has "
                            f"{g.edge_features[t].shape[1]} columns, expected {d}")
        return graphs

    def _infer(self, X, method=None):
        graphs = self._check_X(X)
        method = self.inference if method is None else method
        preps = [self._prepare(g) for g in graphs]
        chunks = _chunks(len(graphs), self._n_workers())
        if len(chunks) == 1:
            return _predict_chunk(self.feature_map_, preps, self.coef_, method,
                                  self.multilabel, self.time_limit)
        res = Parallel(n_jobs=self.n_jobs)(delayed(_predict_chunk)(
            self.feature_map_, [preps[i] for i in c], self.coef_, method,
            self.multilabel, self.time_limit) for c in chunks)
        return [r for part in res for r in part]

    def predict(self, X, inference=None):
        """Label the segments of every scene.

        Parameters
        ----------
        X : list of SceneGraph
        inference : str or callable, default=None
            Override the ``inference`` backend for this call.

        Returns
        -------
        list of ndarray
            Per scene, the class of every segment; ``-1`` (integer classes)
            or ``"unlabelled"`` (string classes) where the backend left a
            segment without a single label.  In multi-label mode, 0/1
            matrices ``(n_nodes, n_attributes)``.
        """
        return self._decode(self._infer(X, inference))

    def _decode(self, runs):
        """Class labels (or indicator matrices) from backend results."""
        out = []
        for labels, Y, _, _ in runs:
            if self.multilabel:
                out.append((Y > 0.5).astype(np.int8))
                continue
            pred = np.empty(len(labels), dtype=self.classes_.dtype)
            ok = labels >= 0
            pred[ok] = self.classes_[labels[ok]]
            if not ok.all():
                if self.classes_.dtype.kind in "US":
                    pred = pred.astype(object)
                    pred[~ok] = UNLABELLED["str"]
                    pred = pred.astype(str)
                else:
                    pred[~ok] = UNLABELLED["int"]
            out.append(pred)
        return out

    def energies(self, X):
        """The :class:`~sklearn_scenecrf.energy.Energy` of every scene under the learned weights.

        Parameters
        ----------
        X : list of SceneGraph

        Returns
        -------
        energies : list of Energy
            What :meth:`predict` hands to the inference backend, scene by scene.
        """
        graphs = self._check_X(X)
        return [self.feature_map_.energy(self._prepare(g), self.coef_) for g in graphs]

    def score(self, X, y=None):
        """Micro accuracy: the share of all segments labelled correctly.

        In multi-label mode, the share of correct attribute indicators.

        Parameters
        ----------
        X : list of SceneGraph
        y : list of array-like, default=None
            As in :meth:`fit`; default the graphs' own labels.

        Returns
        -------
        score : float
        """
        graphs = check_graphs(X)
        y_list = self._targets(graphs, y)
        pred = self.predict(graphs)
        if self.multilabel:
            return float(np.mean(np.concatenate([np.ravel(a == b) for a, b in zip(
                [v.astype(int) for v in y_list], pred)])))
        yt = np.concatenate(y_list)
        yp = np.concatenate(pred)
        if yt.dtype.kind in "OUS":
            yt, yp = yt.astype(str), yp.astype(str)
        return float(np.mean(yt == yp))
