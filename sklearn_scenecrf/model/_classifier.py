"""`ParsimoniousMRFClassifier`: the paper's MRF learned by a structural SVM."""

import logging
import time
import warnings
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils._param_validation import (
    HasMethods,
    Interval,
    StrOptions,
    validate_parameter_constraints,
)
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from .. import _version
from ..crf import PAIR_SETS, POTENTIALS, InferenceResult, JointFeatureMap, single_change_scores
from ..graphs import check_graphs, check_targets
from ..inference import (
    INFERENCE_METHODS,
    SINGLE_LABEL_ONLY,
    InferenceFallbackWarning,
    get_inference,
)
from ..metrics import UNLABELLED, is_unlabelled
from ..persistence import check_model_version
from ..utils._checks import N_JOBS
from ..utils._progress import log, map_items, progress
from ..utils._tags import scene_tags
from ._inference_chain import (
    UNARY_ARGMAX,
    _captured,
    _chunks,
    _infer_scene,
    _reissue,
    _report,
)
from ._training import (
    _drop_context_free,
    _FailureLog,
    _fit_crammer_singer,
    _fit_latent,
    _make_learner,
    _make_oracles,
    _TrainingSet,
)

__all__ = ["ParsimoniousMRFClassifier"]

_logger = logging.getLogger(__name__)


def _unary_labelling(energy, multilabel):
    """The last resort of prediction: every segment's best unary score."""
    unary = energy.unary
    if multilabel:
        Y = (unary > 0).astype(float)
        labels = np.full(len(unary), -1)
    else:
        labels = np.argmax(unary, axis=1)
        Y = energy.as_indicator(labels)
    return InferenceResult(Y, labels, energy.score(Y), optimal=False,
                           info={"backend": UNARY_ARGMAX})


def _predict_chunk(jfm, preps, w, method, multilabel, time_limit, scenes):
    def run():
        out, failures = [], []
        for prep, i in zip(preps, scenes):
            # merged through prepare's index arrays: cheaper than each backend's canonical()
            energy = jfm.energy(prep, w, canonical=True)
            res, failed = _infer_scene(method, energy, multilabel, time_limit, i,
                                       UNARY_ARGMAX)
            failures += failed
            if res is None:
                res = _unary_labelling(energy, multilabel)
            out.append((res.labels, res.Y, res.objective, res.info.get("seconds")))
        return out, failures

    (out, failures), caught = _captured(run)
    return out, failures, caught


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
        every segment labelled), ``"mplp"`` (message passing and ICM: every
        segment labelled, milliseconds), ``"expansion"`` (graph cut by
        expansion moves: every segment labelled, milliseconds), ``"pulp"`` /
        ``"pulp:<SOLVER>"``, or a callable.
    train_inference : "auto", str or callable, default="auto"
        Backend for loss-augmented inference while learning.  ``"auto"``:
        ``"mip"`` in single-label mode, ``"qpbo"`` in multi-label mode.
        With ``"mip"`` and pairwise terms the rounds are answered by compiled
        MPLP on all scenes (warm-started, with a dual bound per scene, see
        :class:`~sklearn_scenecrf.learning.MPLPOracle`); once it finds
        nothing to add, the scenes whose bound is loose are asked again with
        MPLP tightened by triangles, and those still loose of the MIP, 2 s a
        scene unless ``time_limit`` is set, so that the bounds and the MIP
        together certify convergence.  With ``"lp"`` the rounds start with
        compiled alpha-expansion moves on all scenes at once.  Relaxations
        (``"lp"``, ``"qpbo"``) return fractional labellings, which the
        learner uses as they are (Finley & Joachims 2008): they certify the
        relaxed SVM.  ``"qpbo"`` is the authors' choice: the roof dual of the
        loss-augmented energy, i.e. the exact optimum of the paper's
        relaxation without the sum-to-one constraint (half-integral,
        milliseconds a scene); the margin is then enforced against every
        indicator switched on or off on its own, not only against other
        labellings.  Approximate backends (``"qpbo_complete"``,
        ``"expansion"``, ``"mplp"``) certify only the rounds in which they
        proved every answer optimal.
    learner : {"auto", "multi_plane", "one_slack", "bcfw", "crammer_singer"} or object, \
default="auto"
        How the structural SVM is solved (:mod:`~sklearn_scenecrf.learning`).
        ``"multi_plane"``: an n-slack working set of cached planes per scene,
        solved by compiled pairwise Frank-Wolfe between rounds of inference;
        ``"one_slack"``: the 1-slack cutting plane with constraint caching;
        ``"bcfw"``: block-coordinate Frank-Wolfe with cached planes;
        ``"crammer_singer"``: node-only models only, the multiclass SVM it is
        (Crammer & Singer), solved exactly by dual coordinate descent.
        ``"auto"``: ``"crammer_singer"`` for single-label node-only models
        with ``train_inference="auto"``, ``"multi_plane"`` for other
        single-label models with ``train_inference`` ``"auto"`` or
        ``"mip"``, else ``"one_slack"``.  An object
        with ``fit(psi_true, oracles, C) -> LearnerResult`` is used as it is.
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
        data (``"macro"``, favours rare classes).  Either counts the
        labelled segments only, as a share of the scene's labelled segments
        (see ``unlabelled``).
    unlabelled : "auto", int, str or None, default="auto"
        The true label of segments without ground truth (a segment with no
        labelled point, as ``segment_labels`` gives them): ``"auto"`` is
        ``-1`` for numeric labels and ``""`` (or the reserved
        ``"unlabelled"``) for strings; an int or a str of the labels' kind
        marks that label; None marks none (every label is a class).  Such
        segments never enter ``classes_``, add no loss and are not scored
        by :meth:`score`, but take part in the scenes as context: their
        features reach their neighbours through the edges, their classes
        being latent (see Notes).  Every scene needs a labelled segment.
        Single-label mode only (in multi-label mode every row is a target,
        and only ``"auto"`` or None is accepted).
    multilabel : bool, default=False
        Attribute mode: targets are 0/1 matrices ``(n_nodes, n_attributes)``,
        there is no sum-to-one constraint, the loss is the Hamming loss over
        attributes and :meth:`predict` returns indicator matrices.
    tol : float, default=1e-3
        Stop when the most violated constraint is violated by at most this
        much (in units of the loss, a share of segments).
    max_iter : int, default=300
        Maximum number of rounds of loss-augmented inference.
    max_latent_iter : int, default=5
        With unlabelled segments that have labelled neighbours: at most
        this many rounds of imputing their classes and learning again
        (the outer loop of Notes); learning stops earlier once the
        imputation no longer changes.
    stabilization : float in (0, 1], default=1.0
        Where the certifying oracle is asked: at ``(1 - stabilization)`` times
        the best weights found so far plus ``stabilization`` times the working
        set's optimum (in-out separation, as OCAS does for linear SVMs).  The
        working set's optimum jumps about while it is small; asking nearer the
        best point so far needs fewer rounds (on the Cornell home scenes with
        all 43 edge features, ``0.1`` reaches ``tol=0.005`` in 217-255 rounds
        and ``0.3`` in 240-311, where ``1`` took 385-751 for ``tol=0.05``).
        Below 1 the learner stops when the objective of the best weights is
        within ``C * tol`` of the working set's dual, and keeps those weights;
        that gap is absolute, so a small objective needs a small ``tol``.
        ``1`` asks at the optimum and stops on its violation, as Joachims et
        al. do.
    time_limit : float, default=None
        Seconds allowed per scene for inference in :meth:`predict` (and for
        MIP loss-augmented inference); when hit, the best solution found is
        used and an :class:`~sklearn_scenecrf.inference.InferenceTimeLimitWarning`
        is issued (see :mod:`~sklearn_scenecrf.inference`).  The warm-started LP of learning runs
        without a limit, since only an optimal LP certifies convergence.
    pairwise_scale : float >= 0, default=1.0
        Factor on the pairwise scores in :meth:`predict` and
        :meth:`energies` (not while learning), so it can be changed with
        ``set_params`` after fitting.  Learning with a relaxed oracle keeps
        the pairwise weights small, since a fractional labelling can exploit
        strong ones, and exact inference then gains from stronger pairwise
        terms: with ``train_inference="qpbo"`` on the Cornell home scenes,
        ``1.5`` raised the micro accuracy over ``1`` on six of six shuffled
        4-fold splits, by 1.83 points on average, and on the authors' split
        from 72.76 to 74.28 (docs/results.md gives the protocol).  ``0`` predicts
        from the node scores alone.
    n_jobs : int, default=None
        Scenes solved in parallel, through ``sklearn.utils.parallel``.  The
        rounds of ``train_inference="qpbo"`` run in one process: a max-flow
        takes milliseconds, less than shipping a scene to a worker.
    verbose : int, default=0
        0: silent.  1: a progress bar on stderr over the learner's rounds,
        showing the duality gap (or violation) and its target ``C * tol``,
        one over the scenes of :meth:`predict`, and a log line on the
        ``sklearn_scenecrf`` logger when :meth:`fit` ends (and one per round
        over latent classes, see ``unlabelled``).  2: also a log line per
        round.  See :ref:`progress`; nothing learned or predicted
        depends on it.
    random_state : int, RandomState instance or None, default=None
        The order in which the BCFW and node-only learners visit scenes and
        segments; None stands for 0, so that learning is deterministic
        either way.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Class labels (attribute indices in multi-label mode).
    coef_ : ndarray of shape (n_weights,)
        All weights, laid out as described by ``feature_map_``.
    feature_map_ : JointFeatureMap
        The joint feature map: class-pair sets and weight layout.
    n_iter_ : int
        Rounds of the learner (cutting-plane rounds, BCFW passes or
        coordinate-descent epochs).
    converged_ : bool
        Certified: the exact oracle proved all its answers optimal at the
        learned weights and the duality gap is at most ``C * tol``.
    duality_gap_ : float
        The last certified duality gap (primal minus a dual lower bound);
        NaN when no certifying round ran.
    training_history_ : list of dict
        Per round: ``objective``, ``gap`` and ``seconds``, and what the
        learner adds (violation, slack, oracle index, ...).
    learner_ : object or str
        The learner used (``"crammer_singer"`` for the node-only solver).
    oracles_ : list of str
        The loss-augmented oracles, cheap first, the certifying one last.
    n_features_in_ : int
        Number of node features.
    edge_scale_ : float
        The factor applied to the edge features.
    n_latent_iter_ : int
        Rounds of the outer loop over imputed classes of unlabelled segments
        (learning problems solved on the completed scenes); 0 when no
        segment was latent.
    latent_history_ : list of dict
        Per learning problem solved with latent segments, the first on the
        labelled segments alone (``round`` 0): ``round``, ``n_latent``
        (latent segments), ``changed`` (how many of their imputed classes
        the weights it learned changed; all of them in round 0),
        ``n_iter``, ``converged`` and ``seconds``.  Empty when no segment
        was latent.
    inference_failures_ : list of dict
        Every failure of loss-augmented inference while learning, in order:
        ``iteration`` (the round, as in ``training_history_``), ``scene``
        (index into ``X``), ``backend``, ``error`` (type and message) and
        ``fallback`` (what was used next).  Empty when nothing failed.

    Notes
    -----
    Inference never silently drops a scene.  A named backend that fails
    falls back along its chain (:func:`~sklearn_scenecrf.inference.fallback_chain`);
    if the whole chain fails on a scene, ``"qpbo_complete"`` (``"qpbo"`` in
    multi-label mode) labels it, and failing that, while learning, its
    ground truth (no violated constraint from that scene in that round;
    when every scene of a round gets there, :meth:`fit` raises a
    RuntimeError), and while predicting, each segment's best unary score.
    Each such failure issues an
    :class:`~sklearn_scenecrf.inference.InferenceFallbackWarning` naming the
    scene, the backend and the error (while learning, the first time a scene
    fails in a given way, and a summary at the end of :meth:`fit`), also
    when the scenes run in worker processes (``n_jobs``).  A certificate of
    convergence (``converged_``) covers the scenes as the fallbacks solved
    them.

    **Partial labels.**  Segments whose true label is ``unlabelled`` add no
    loss: the loss of a scene is the (class-weighted, for ``loss="macro"``)
    share of its *labelled* segments that are wrong, so loss-augmented
    inference adds loss terms at labelled segments only, and the macro
    class weights count labelled segments only.  Their classes in the joint
    feature vector of the truth are latent, and the objective is that of
    the latent structural SVM (Yu & Joachims 2009): the loss-augmented
    maximum over all labellings minus the best score over completions of
    the labelled segments' classes.  It is minimised by its concave-convex
    procedure (CCCP): the weights are first learned on the labelled
    sub-graphs (unlabelled segments and their edges dropped); then, in each
    round, every scene's unlabelled segments get their best classes under
    the current weights with the labelled ones clamped (constrained MAP by
    the ``inference`` backend, ``"qpbo_complete"`` for ``"qpbo"``), and the
    convex problem with those completed labels is solved again, until the
    imputation no longer changes or ``max_latent_iter`` rounds; a fit that
    stops with the imputation still changing warns and leaves
    ``converged_`` False.  The objective never increases from round to
    round (up to ``tol``) but its minimum is local.  Unlabelled segments
    that cannot matter are dropped first, which leaves the objective as it
    is: in node-only models (``potentials="node_only"`` or no edges) all of
    them, so node-only learners (``"crammer_singer"`` included) simply fit
    the labelled segments; otherwise those in connected parts of a scene
    without a labelled segment.  Each round costs one imputation and one
    learning problem, so a fit with latent segments costs up to
    ``max_latent_iter + 1`` fits.  Scenes without unlabelled segments are
    learned exactly as without this machinery.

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
        "train_inference": [StrOptions(set(INFERENCE_METHODS) | {"auto"}), str, callable],
        "learner": [StrOptions({"auto", "one_slack", "bcfw", "multi_plane", "crammer_singer"}),
                    HasMethods(["fit"])],
        "edge_scale": [Interval(Real, 0, None, closed="neither"), StrOptions({"auto"})],
        "loss": [StrOptions({"micro", "macro"})],
        "unlabelled": [str, Integral, None],
        "multilabel": ["boolean"],
        "tol": [Interval(Real, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "max_latent_iter": [Interval(Integral, 1, None, closed="left")],
        "stabilization": [Interval(Real, 0, 1, closed="right")],
        "time_limit": [Interval(Real, 0, None, closed="neither"), None],
        "pairwise_scale": [Interval(Real, 0, None, closed="left")],
        "n_jobs": N_JOBS,
        "verbose": ["verbose"],
        "random_state": ["random_state"],
    }

    def __init__(self, *, C=1.0, potentials="parsimonious", object_parts=None,
                 inference="mip", train_inference="auto", learner="auto", edge_scale="auto",
                 loss="micro", unlabelled="auto",
                 multilabel=False, tol=1e-3, max_iter=300, max_latent_iter=5,
                 stabilization=1.0, time_limit=None, pairwise_scale=1.0, n_jobs=None,
                 verbose=0, random_state=None):
        self.C = C
        self.potentials = potentials
        self.object_parts = object_parts
        self.inference = inference
        self.train_inference = train_inference
        self.learner = learner
        self.edge_scale = edge_scale
        self.loss = loss
        self.unlabelled = unlabelled
        self.multilabel = multilabel
        self.tol = tol
        self.max_iter = max_iter
        self.max_latent_iter = max_latent_iter
        self.stabilization = stabilization
        self.time_limit = time_limit
        self.pairwise_scale = pairwise_scale
        self.n_jobs = n_jobs
        self.verbose = verbose
        self.random_state = random_state

    # -- pickling ------------------------------------------------------------------
    def __getstate__(self):
        # the package release travels with the state, so that a plain
        # joblib.dump/pickle of the model (or of a pipeline around it) is
        # refused by an incompatible release instead of misbehaving there
        state = dict(super().__getstate__())
        state["_scenecrf_version"] = _version.__version__
        return state

    def __setstate__(self, state):
        state = dict(state)
        version = state.pop("_scenecrf_version", None)
        if version is not None:  # pickles from before 0.1.0 carry none
            check_model_version(version, what=f"this pickled {type(self).__name__}")
        state.setdefault("pairwise_scale", 1.0)  # models pickled before the parameter
        # before partial labels "" was a class like any other: keep it one
        classes = state.get("classes_")
        had_empty = classes is not None and np.asarray(classes).dtype.kind in "US" \
            and bool(np.any(np.asarray(classes) == ""))
        state.setdefault("unlabelled", None if had_empty else "auto")
        state.setdefault("max_latent_iter", 5)
        super().__setstate__(state)

    def __sklearn_tags__(self):
        tags = scene_tags(super().__sklearn_tags__())
        tags.classifier_tags.multi_label = True
        return tags

    # -- parameters the constraints cannot describe ---------------------------------
    def _check_structured_params(self):
        if isinstance(self.potentials, dict):
            for t, kind in self.potentials.items():
                if not isinstance(t, str):
                    raise TypeError(f"potentials: edge-feature types are strings, got the key "
                                    f"{t!r} ({type(t).__name__})")
                if not isinstance(kind, str) or kind not in PAIR_SETS:
                    raise ValueError(f"potentials[{t!r}] is {kind!r}; expected one of "
                                     f"{PAIR_SETS}")
        if self.object_parts is not None:
            for k, obj in enumerate(self.object_parts):
                if isinstance(obj, (str, bytes)) or not hasattr(obj, "__iter__"):
                    raise TypeError(
                        f"object_parts[{k}] is {obj!r}; expected a list of the part "
                        "classes of one object, e.g. object_parts=[['tableTop', 'tableLeg']]")
                if len(list(obj)) == 0:
                    raise ValueError(f"object_parts[{k}] is empty; every object needs at "
                                     "least one part class")
        if isinstance(self.unlabelled, (bool, np.bool_)):
            raise TypeError(f"unlabelled must be 'auto', an int, a str or None, got "
                            f"{self.unlabelled!r}")
        if self.multilabel and self.unlabelled not in ("auto", None):
            raise ValueError(f"unlabelled={self.unlabelled!r}: partial labels are for "
                             "single-label targets; in multi-label mode every row of an "
                             "attribute matrix is a target (use 'auto' or None)")

    @staticmethod
    def _label_kind(v, where):
        """``"str"`` or ``"num"`` for a label array; other contents are refused."""
        if v.dtype.kind in "US":
            return "str"
        if v.dtype.kind in "biuf":
            return "num"
        if v.dtype.kind == "O":
            kinds = {type(x) for x in v.ravel()}
            if all(issubclass(k, str) for k in kinds):
                return "str"
            if all(issubclass(k, (int, float, np.integer, np.floating, np.bool_))
                   and not issubclass(k, str) for k in kinds):
                return "num"
        raise TypeError(f"{where} holds labels of types "
                        f"{sorted({type(x).__name__ for x in v.ravel()})}; class labels are "
                        "strings or integers")

    # -- targets ------------------------------------------------------------------
    def _check_known(self, y_list):
        """True labels against the classes: the wrong kind, or none known, is an error.

        Classes that the training scenes lacked (a small CV fold) count as
        errors of the classifier, as they should, with a warning naming them;
        labels of which not one is known point at a wrong label map instead.
        """
        K = len(self.classes_)
        fitted_str = self.classes_.dtype.kind in "US"
        unknown, n_unknown, n_all = set(), 0, 0
        for i, v in enumerate(y_list):
            if self.multilabel:
                if v.shape[1] != K:
                    raise ValueError(f"y[{i}] has {v.shape[1]} attributes, the classifier "
                                     f"was fitted with {K}")
                continue
            if not v.size:
                continue
            if (self._label_kind(v, f"y[{i}]") == "str") != fitted_str:
                raise TypeError(
                    f"y[{i}] holds {'string' if not fitted_str else 'numeric'} labels, the "
                    f"classifier was fitted with {'string' if fitted_str else 'numeric'} "
                    "classes")
            vv = v.astype(str) if fitted_str else v
            bad = ~np.isin(vv, self.classes_)
            unknown.update(np.asarray(vv)[bad].tolist())
            n_unknown += int(bad.sum())
            n_all += len(vv)
        if not unknown:
            return
        known = f"it knows {K} classes: {self.classes_.tolist()[:10]}" \
            f"{' ...' if K > 10 else ''}"
        if n_unknown == n_all:
            raise ValueError(f"y holds no label the classifier knows ({sorted(unknown)[:5]} "
                             f"...); {known}")
        warnings.warn(f"y holds classes the classifier was not trained on: "
                      f"{sorted(unknown)[:10]} ({n_unknown} of {n_all} segments); they count "
                      "as errors", UserWarning, stacklevel=3)

    def _truth(self, v):
        """Which segments of a label array have a true label (not ``unlabelled``)."""
        if self.multilabel:
            return np.ones(len(v), dtype=bool)
        return ~is_unlabelled(v, truth=True, marker=self.unlabelled)

    def _encode(self, y_list, known=None):
        """Per-scene indicator matrices from labels (fit-time classes).

        ``known``: per scene, the segments with a true label; the others get
        rows of zeros.
        """
        K = len(self.classes_)
        Ys = []
        for i, v in enumerate(y_list):
            if self.multilabel:
                if v.shape[1] != K:
                    raise ValueError(f"y[{i}] has {v.shape[1]} attributes, expected {K}")
                Ys.append(v.astype(float))
                continue
            if known is not None and not known[i].all():
                Y = np.zeros((len(v), K))
                Y[known[i]] = self._encode([v[known[i]]])[0]
                Ys.append(Y)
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
                          f"and are left out: {sorted(absent)}", UserWarning,
                          stacklevel=4)  # fit's caller, through _fit_feature_map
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
        self._check_structured_params()
        graphs, Ys, types, known = self._validate_training_data(X, y)
        # unlabelled segments that cannot change the objective: all of them without
        # pairwise terms, else those in parts of a scene without a labelled one (left
        # out before edge_scale="auto" is measured, so that they change nothing)
        graphs, Ys, known = _drop_context_free(graphs, Ys, known, self._pairwise(types))
        jfm = self._fit_feature_map(graphs, types)
        latent = not all(k.all() for k in known)
        data = self._training_set(graphs, Ys, known if latent else None)
        self._check_backends()
        learner = _make_learner(self, jfm)
        log = _FailureLog()
        t0 = time.perf_counter()
        rounds = []
        # the products here are small: BLAS threads only fight over the cores
        # (one thread made the oracle's rounds up to 50 times faster on 2 cores)
        with threadpool_limits(limits=1, user_api="blas"):
            if learner == "crammer_singer":  # exact, and needs no oracle
                oracles, result = [], _fit_crammer_singer(self, data)
            elif latent:  # the outer loop over the latent segments' classes (Notes)
                oracles, result, rounds = _fit_latent(self, learner, graphs, known, data,
                                                      log)
            else:
                oracles = _make_oracles(self, data, log)
                result = learner.fit(data.psi_true, oracles, self.C)
        self._store_fit(learner, oracles, result, log, time.perf_counter() - t0, len(graphs))
        self._store_latent(rounds)
        self._log_fit(len(graphs))
        return self

    def _store_latent(self, rounds):
        """``n_latent_iter_`` and ``latent_history_``; a warning if the imputation did not
        settle within ``max_latent_iter`` rounds (then ``converged_`` is False)."""
        self.latent_history_ = rounds
        self.n_latent_iter_ = max(len(rounds) - 1, 0)
        if rounds and rounds[-1]["changed"]:
            self.converged_ = False
            warnings.warn(
                f"the imputed classes of the {rounds[-1]['n_latent']} unlabelled segments "
                f"with labelled neighbours still changed ({rounds[-1]['changed']} of them) "
                f"after max_latent_iter={self.max_latent_iter} rounds; increase "
                "max_latent_iter (converged_ is False)", UserWarning, stacklevel=3)

    def _log_fit(self, n_scenes):
        """The log line of ``verbose >= 1`` at the end of :meth:`fit`."""
        name = self.learner_ if isinstance(self.learner_, str) else type(self.learner_).__name__
        log(_logger, self.verbose, 1,
            "ParsimoniousMRFClassifier: %d scenes, %d classes, %d weights; %s, %d rounds, "
            "duality gap %.3g (target C * tol = %.3g), converged=%s; %.2f s (inference "
            "%.2f s)", n_scenes, len(self.classes_), len(self.coef_), name, self.n_iter_,
            self.duality_gap_, self.C * self.tol, self.converged_, self.fit_seconds_,
            self.inference_seconds_)

    def _validate_training_data(self, X, y):
        """Check the scenes and their targets, and set ``classes_``.

        Returns
        -------
        graphs : list of SceneGraph
        Ys : list of ndarray
            Per scene, the indicator matrix of its targets (rows of zeros for
            unlabelled segments).
        types : dict
            Columns of every edge-feature type, the same in all scenes.
        known : list of ndarray of bool
            Per scene, the segments with a true label.
        """
        graphs = check_graphs(X)
        y_list = check_targets(graphs, y, self.multilabel)
        if self.multilabel:
            A = {v.shape[1] for v in y_list}
            if len(A) != 1:
                raise ValueError(f"attribute matrices have different widths {sorted(A)}")
            for i, v in enumerate(y_list):
                if v.size and not np.isin(v, (0, 1)).all():
                    raise ValueError(f"y[{i}] is not a 0/1 attribute matrix")
            self.classes_ = np.arange(A.pop())
        else:
            kinds = {self._label_kind(v, f"y[{i}]") for i, v in enumerate(y_list) if v.size}
            if len(kinds) > 1:
                raise TypeError("y mixes string and numeric class labels across scenes; "
                                "use one kind of label")
            allv = np.concatenate(y_list)
            if allv.dtype.kind in "OUS":
                allv = allv.astype(str)
                y_list = [v.astype(str) for v in y_list]
            elif allv.dtype.kind == "f":
                if not np.all(np.isfinite(allv)) or np.any(allv != np.round(allv)):
                    raise ValueError("y holds non-integer or NaN class labels")
            known = self._known_segments(graphs, y_list, allv.dtype.kind in "US")
            self.classes_ = np.unique(np.concatenate([v[k] for v, k in zip(y_list, known)]))
            marker = UNLABELLED["str"] if self.classes_.dtype.kind in "US" else UNLABELLED["int"]
            if np.isin(marker, self.classes_):
                raise ValueError(f"{marker!r} is reserved for segments that inference leaves "
                                 f"unlabelled and cannot be a class (unlabelled="
                                 f"{self.unlabelled!r} does not mark it as a segment without "
                                 "a true label)")
            if len(self.classes_) < 2:
                raise ValueError("need at least two classes in the training labels")
        if self.multilabel:
            known = [np.ones(g.n_nodes, dtype=bool) for g in graphs]
        Ys = self._encode(y_list, known)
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
        return graphs, Ys, types, known

    def _known_segments(self, graphs, y_list, strings):
        """Per scene, the segments with a true label; every scene needs one."""
        marker = self.unlabelled
        if marker is not None and not (isinstance(marker, str) and marker == "auto") \
                and isinstance(marker, str) != strings:
            raise TypeError(
                f"unlabelled={marker!r} is a {'string' if isinstance(marker, str) else 'number'}"
                f" but the labels are {'strings' if strings else 'numbers'}; give the label "
                "that marks segments without ground truth in the labels' own kind")
        known = [self._truth(v) for v in y_list]
        empty = [i for i, k in enumerate(known) if not k.any()]
        what = "-1 for numbers, '' or 'unlabelled' for strings" \
            if isinstance(marker, str) and marker == "auto" else repr(marker)
        if len(empty) == len(known):
            raise ValueError(f"none of the {len(known)} training scenes has a labelled "
                             f"segment: every true label is unlabelled ({what}), so there "
                             "is nothing to learn")
        if empty:
            i = empty[0]
            raise ValueError(
                f"X[{i}] (scene {graphs[i].scene_id!r}) has no labelled segment: all its "
                f"{len(known[i])} segments are unlabelled ({what}); it would add no loss "
                f"and nothing to learn ({len(empty)} such scenes: "
                f"{empty[:5]}{' ...' if len(empty) > 5 else ''}); leave them out or "
                "label some of their segments")
        return known

    def _pairwise(self, types):
        """Whether the feature map of these edge-feature types has pairwise terms
        (``bool(feature_map_.blocks)``, known before it is built)."""
        if not types or (isinstance(self.potentials, str) and self.potentials == "node_only"):
            return False
        return not isinstance(self.potentials, dict) or bool(self.potentials)

    def _fit_feature_map(self, graphs, types):
        """Set ``feature_map_`` (and the sizes and scale it is made of) and return it."""
        self.n_features_in_ = graphs[0].node_features.shape[1]
        self.edge_feature_sizes_ = dict(types)
        self.edge_scale_ = self._edge_scale(graphs)
        self.feature_map_ = JointFeatureMap(
            len(self.classes_), self.n_features_in_, types, self.potentials,
            self._object_parts_idx(), self.edge_scale_)
        return self.feature_map_

    def _training_set(self, graphs, Ys, known=None):
        """The scenes prepared by ``feature_map_``, their true features and losses.

        ``known``: per scene, the segments with a true label (None: all); the
        others add no loss, and their rows of ``Ys`` (and so ``psi_true``)
        are to be completed.
        """
        jfm = self.feature_map_
        preps = [self._prepare(g) for g in graphs]
        psi_true = np.array([jfm.psi(p, Y) for p, Y in zip(preps, Ys)])
        return _TrainingSet(jfm, preps, Ys, psi_true, *self._loss_terms(Ys, known))

    def _store_fit(self, learner, oracles, result, log, seconds, n_scenes):
        """Set the fitted attributes; warn if nothing is certified or inference failed.

        The warnings point at the caller of :meth:`fit`.
        """
        self.fit_seconds_ = seconds
        self.inference_seconds_ = float(sum(o.seconds for o in oracles))
        self.learner_ = learner
        self.oracles_ = [o.name for o in oracles]
        self.coef_ = result.w
        self.n_iter_ = result.n_iter
        self.converged_ = bool(result.converged)
        self.duality_gap_ = float(result.duality_gap)
        self.training_history_ = result.history
        if not result.converged:
            warnings.warn(self._why_not_converged(learner, result) + " (converged_ is False)",
                          UserWarning, stacklevel=3)
        failures = log.failures
        self.inference_failures_ = failures
        if failures:
            per_scene = {}
            for f in failures:
                per_scene.setdefault(f["scene"], set()).add(f["iteration"])
            warnings.warn(
                f"loss-augmented inference failed {len(failures)} times while learning, on "
                f"{len(per_scene)} of {n_scenes} scenes ("
                + ", ".join(f"scene {k}: {len(v)} rounds" for k, v in sorted(per_scene.items()))
                + "); fallbacks were used, see inference_failures_",
                InferenceFallbackWarning, stacklevel=3)

    def _why_not_converged(self, learner, result):
        """Why a fit that ended uncertified stopped, and what would certify it."""
        max_iter = getattr(learner, "max_iter", self.max_iter)
        if result.n_iter >= max_iter:
            return (f"the learner did not reach tol={self.tol} in max_iter={max_iter} "
                    "rounds; increase max_iter or tol")
        if np.isfinite(result.duality_gap) and self.oracles_ and \
                "mip where its bound is loose" in self.oracles_[-1]:
            return (f"the learner stopped with a certified duality gap of "
                    f"{result.duality_gap:.3g}, above C * tol = {self.C * self.tol:.3g}: "
                    f"its oracle ({self.oracles_[-1]}) found nothing more, but MPLP's "
                    "bound is loose on some scenes and the MIP did not close it within "
                    "its time limit; a larger time_limit or tol certifies")
        return (f"the learner stopped within tol={self.tol} of what its oracle "
                f"({self.oracles_[-1] if self.oracles_ else 'none'}) found, but that "
                "oracle did not prove its answers optimal, so nothing is certified; "
                "train_inference='auto' (or 'mip') certifies")

    def _check_backends(self):
        """Fail early on a bad backend name or one that cannot run in this mode."""
        for param in ("inference", "train_inference"):
            method = getattr(self, param)
            if param == "train_inference" and method == "auto":
                continue
            try:
                get_inference(method)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"{param}: {exc}") from None
            self._check_mode(param, method)

    def _check_mode(self, param, method):
        """A backend that needs the sum-to-one constraint is refused in multi-label mode."""
        if self.multilabel and isinstance(method, str) and method in SINGLE_LABEL_ONLY:
            raise ValueError(f"{param}={method!r} is for single-label mode; use "
                             "'qpbo', 'lp' or 'mip' with multilabel=True")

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

    def _loss_terms(self, Ys, known=None):
        """Linear loss ``Delta(Y, Yhat) = const + sum(unary * Yhat)`` per scene.

        The Hamming loss (class-weighted for ``loss="macro"``) over the
        segments with a true label (``known``, default all), divided by their
        number: an unlabelled segment's row of ``unary`` is 0, and it counts
        neither in the class weights nor in ``const``, whatever its row of
        ``Ys`` holds.
        """
        K = len(self.classes_)
        if known is None:
            known = [None] * len(Ys)
        if self.loss == "macro" and not self.multilabel:
            counts = np.sum([(Y if k is None else Y[k]).sum(axis=0)
                             for Y, k in zip(Ys, known)], axis=0)
            present = counts > 0
            cw = np.where(present, counts.sum() / (present.sum() * np.maximum(counts, 1)), 0.0)
        else:
            cw = np.ones(K)
        unary, const = [], []
        for Y, k in zip(Ys, known):
            n = len(Y) if k is None else int(k.sum())
            if self.multilabel:
                scale = np.full((n, 1), 1.0 / (n * K))
            else:
                scale = (Y @ cw)[:, None] / (2.0 * n)
                if k is not None:
                    scale[~k] = 0.0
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
        return self._infer_with_preps(X, method)[0]

    def _infer_with_preps(self, X, method=None):
        """Backend results per scene (labels, Y, objective, seconds), and the prepared scenes."""
        graphs = self._check_X(X)
        method = self.inference if method is None else method
        get_inference(method)  # a bad name fails here, not scene by scene
        self._check_mode("inference", method)
        preps = [self._prepare(g) for g in graphs]
        # one chunk per worker; with a progress bar, one scene per chunk when serial
        n_chunks = self._n_workers()
        if self.verbose and n_chunks == 1:
            n_chunks = len(graphs)
        chunks = _chunks(len(graphs), n_chunks)
        w = self._prediction_coef()
        with threadpool_limits(limits=1, user_api="blas"):
            return self._infer_prepared(preps, chunks, w, method), preps

    def _infer_prepared(self, preps, chunks, w, method):
        args = [(self.feature_map_, [preps[i] for i in c], w, method,
                 self.multilabel, self.time_limit, c.tolist()) for c in chunks]
        with progress(self.verbose, desc="inference on scenes", total=len(preps)) as bar:
            if len(chunks) == 1:
                res = [_predict_chunk(*args[0])]
                bar.update(len(preps))
            elif self.verbose:
                res = map_items(_predict_chunk, args, n_jobs=self.n_jobs, bar=bar,
                                sizes=[len(c) for c in chunks])
            else:
                res = Parallel(n_jobs=self.n_jobs)(delayed(_predict_chunk)(*a) for a in args)
        _reissue([m for r in res for m in r[2]])
        _report([f for r in res for f in r[1]], "predicting")
        return [r for part in res for r in part[0]]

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

    def decision_function(self, X):
        """Per segment and class: how the score changes if that segment alone took that class.

        The scenes are labelled as by :meth:`predict` (backend ``inference``,
        ``pairwise_scale`` applied), and for every segment ``i`` and class
        ``k`` the score of that labelling ``y`` with segment ``i`` alone
        relabelled ``k``, its neighbours as predicted, is compared with the
        score of ``y`` (:func:`~sklearn_scenecrf.crf.single_change_scores`)::

            D[i, k] = score(y with y_i := k) - score(y)

        ``D[i, y_i] = 0``.  At a labelling no single change improves (an
        optimal one, as ``"mip"`` finds within its time limit, or one that
        the local moves ending ``"mplp"``, ``"expansion"`` and
        ``"qpbo_complete"`` stop at) every other entry of the row is
        ``<= 0``, so ``argmax`` over the classes
        gives back :meth:`predict`'s class, and minus the row's second
        largest entry is the segment's margin: how much the score drops if
        it alone took its next-best class.  A segment the backend left
        unlabelled (``"qpbo"``) has no 0 entry: ``D[i, k]`` is then the score
        gained by labelling it ``k``.  The scores are in units of the
        model's energy: they compare the segments of one model, not models.

        In multi-label mode ``D[i, a]`` is the score with attribute ``a`` of
        segment ``i`` switched on minus the score with it off, every other
        indicator as predicted: positive where :meth:`predict` gives the
        attribute at a labelling no single switch improves, as scikit-learn's
        multi-label ``decision_function`` is thresholded at 0.

        Parameters
        ----------
        X : list of SceneGraph

        Returns
        -------
        scores : list of ndarray of shape (n_nodes, n_classes)
            One per scene; the columns follow ``classes_`` (the attributes in
            multi-label mode).

        Notes
        -----
        The cost is :meth:`predict`'s (one inference per scene) plus, per
        scene, building its energy again and ``O(n_edges * n_classes)``
        (``O(n_edges * n_classes ** 2)`` in multi-label mode) for the changes.
        Through a pipeline (:func:`~sklearn_scenecrf.make_scene_pipeline`)
        ``pipeline.decision_function(scenes)`` gives one array per scene.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
        >>> graphs = make_scene_graphs(n_scenes=6, random_state=0)
        >>> clf = ParsimoniousMRFClassifier(C=10.0).fit(graphs)
        >>> [scores] = clf.decision_function(graphs[:1])
        >>> scores.shape == (graphs[0].n_nodes, len(clf.classes_))
        True
        >>> bool(np.all(clf.classes_[scores.argmax(axis=1)] == clf.predict(graphs[:1])[0]))
        True
        """
        runs, preps = self._infer_with_preps(X)
        w = self._prediction_coef()
        out = []
        for prep, (labels, Y, _, _) in zip(preps, runs):
            energy = self.feature_map_.energy(prep, w, canonical=True)
            # the labelling predict returns: rounded indicators, or class indices
            given = (Y > 0.5).astype(np.int8) if self.multilabel else labels
            out.append(single_change_scores(energy, given))
        return out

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
        """The :class:`~sklearn_scenecrf.crf.Energy` of every scene under the learned weights.

        Parameters
        ----------
        X : list of SceneGraph

        Returns
        -------
        energies : list of Energy
            What :meth:`predict` hands to the inference backend, scene by scene.
        """
        graphs = self._check_X(X)
        w = self._prediction_coef()
        return [self.feature_map_.energy(self._prepare(g), w) for g in graphs]

    def _prediction_coef(self):
        """``coef_`` with the edge weights times ``pairwise_scale`` (checked here: it may be
        set after fitting)."""
        validate_parameter_constraints(
            {"pairwise_scale": self._parameter_constraints["pairwise_scale"]},
            {"pairwise_scale": self.pairwise_scale}, caller_name=type(self).__name__)
        w = self.coef_
        if self.pairwise_scale != 1:
            # the pairwise scores are linear in the edge weights
            w = w.copy()
            w[self.feature_map_.node_size:] *= self.pairwise_scale
        return w

    def score(self, X, y=None):
        """Micro accuracy: the share of the segments with a true label labelled correctly.

        Segments whose true label is ``unlabelled`` (``-1`` or ``""`` by
        default) are left out, by the rule of
        :func:`~sklearn_scenecrf.metrics.is_unlabelled` that the metrics and
        :func:`~sklearn_scenecrf.model.scene_scorer` follow too; a segment the
        backend left unlabelled counts as wrong.  In multi-label mode, the
        share of correct attribute indicators.

        Parameters
        ----------
        X : list of SceneGraph
        y : list of array-like, default=None
            As in :meth:`fit`; default the graphs' own labels.

        Returns
        -------
        score : float

        Raises
        ------
        ValueError
            If no segment has a true label, or none of the true labels is a
            class the classifier knows.
        """
        check_is_fitted(self)
        graphs = check_graphs(X)
        y_list = check_targets(graphs, y, self.multilabel)
        truth = [self._truth(v) for v in y_list]
        if not self.multilabel and not any(t.any() for t in truth):
            raise ValueError(f"none of the {sum(len(t) for t in truth)} segments has a true "
                             f"label (all are unlabelled={self.unlabelled!r}): there is "
                             "nothing to score")
        self._check_known([v[t] for v, t in zip(y_list, truth)])
        pred = self.predict(graphs)
        if self.multilabel:
            return float(np.mean(np.concatenate([np.ravel(a == b) for a, b in zip(
                [v.astype(int) for v in y_list], pred)])))
        yt = np.concatenate([v[t] for v, t in zip(y_list, truth)])
        yp = np.concatenate([p[t] for p, t in zip(pred, truth)])
        if yt.dtype.kind in "OUS":
            yt, yp = yt.astype(str), yp.astype(str)
        return float(np.mean(yt == yp))
