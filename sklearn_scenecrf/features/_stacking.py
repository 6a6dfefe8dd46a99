"""Nonlinear node potentials: a segment classifier's class probabilities as node features.

The paper's node potentials are linear in the node features.  A forest (or
any classifier with ``predict_proba``) trained on the segments alone can see
interactions of features that a linear score cannot; its class probabilities,
appended to the node features, let the MRF weigh them against the context.
On the training scenes the probabilities are cross-fitted (each scene's come
from a model that never saw it, as in scikit-learn's ``StackingClassifier``
and ``TargetEncoder``), otherwise the MRF would learn to trust a model that
has memorised its training segments.
"""

import warnings
from dataclasses import replace
from numbers import Integral

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin, clone
from sklearn.ensemble import RandomForestClassifier
from sklearn.model_selection import GroupKFold, check_cv
from sklearn.utils._param_validation import HasMethods, Interval
from sklearn.utils.parallel import Parallel, delayed
from sklearn.utils.validation import check_is_fitted

from ..graphs import check_graphs, check_targets
from ..utils._checks import N_JOBS
from ..utils._tags import scene_tags

__all__ = ["SceneGraphStacker"]


def _fit(estimator, graphs_X, graphs_y):
    return clone(estimator).fit(np.vstack(graphs_X), np.concatenate(graphs_y))


# auto_wrap_output_keys=None: the output is a list of scenes or graphs, not a table, so
# scikit-learn's set_output and transform_output="pandas" leave it alone
class SceneGraphStacker(TransformerMixin, BaseEstimator, auto_wrap_output_keys=None):
    """Append cross-fitted class probabilities of a segment classifier to the node features.

    A classifier (by default a random forest) is fitted on the segments of
    the training graphs, node features against node labels, ignoring the
    edges.  :meth:`transform` appends its predicted class probabilities, one
    column per class of :attr:`classes_`, to every graph's node features.
    :meth:`fit_transform` instead gives each training graph the probabilities
    of a model fitted on the other folds of ``cv`` (folds of whole graphs), so
    that the classifier after it in a pipeline sees on its training scenes
    probabilities as good as it will see on new ones.  ``fit_transform(X)``
    is therefore not ``fit(X).transform(X)``; a :class:`~sklearn.pipeline.Pipeline`
    calls the first in ``fit`` and the second in ``predict``.

    Read more in the :ref:`User Guide <stacking>`.

    Parameters
    ----------
    estimator : classifier, default=None
        Any scikit-learn classifier with ``predict_proba``, cloned for every
        fit.  None: ``RandomForestClassifier(n_estimators=300,
        min_samples_leaf=2)`` with this stacker's ``random_state`` and
        ``n_jobs``.
    cv : int or cross-validation generator, default=5
        Folds of graphs for the cross-fitted probabilities of
        :meth:`fit_transform`; an int is a :class:`~sklearn.model_selection.GroupKFold`
        with one group per graph, capped at the number of graphs.  A splitter
        is given one row per graph and the graph indices as groups.
    n_jobs : int, default=None
        Parallel fits of the cross-fitting (and the default forest's trees).
    random_state : int, RandomState instance or None, default=None
        Seed of the default forest (a given ``estimator`` keeps its own).

    Attributes
    ----------
    estimator_ : classifier
        Fitted on the segments of all training graphs; used by :meth:`transform`.
    classes_ : ndarray
        The classes of the appended columns, in order.
    n_features_in_ : int
        Node features of the training graphs (the output has
        ``n_features_in_ + len(classes_)``).

    See Also
    --------
    SceneGraphBinner : the authors' binning of node and edge features.
    ParsimoniousMRFClassifier : the MRF that takes the stacked features.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import SceneGraph, SceneGraphStacker
    >>> rng = np.random.default_rng(0)
    >>> graphs = [SceneGraph(rng.normal(size=(6, 2)), labels=[0, 1, 0, 1, 0, 1])
    ...           for _ in range(4)]
    >>> stacked = SceneGraphStacker(cv=2, random_state=0).fit_transform(graphs)
    >>> stacked[0].node_features.shape
    (6, 4)
    """

    _parameter_constraints = {
        "estimator": [HasMethods(["fit", "predict_proba"]), None],
        "cv": [Interval(Integral, 2, None, closed="left"), "cv_object"],
        "n_jobs": N_JOBS,
        "random_state": ["random_state"],
    }

    def __init__(self, estimator=None, *, cv=5, n_jobs=None, random_state=None):
        self.estimator = estimator
        self.cv = cv
        self.n_jobs = n_jobs
        self.random_state = random_state

    def _estimator(self):
        if self.estimator is not None:
            return self.estimator
        return RandomForestClassifier(n_estimators=300, min_samples_leaf=2,
                                      random_state=self.random_state, n_jobs=self.n_jobs)

    def fit(self, X, y=None):
        """Fit the segment classifier on every node of the training graphs.

        Parameters
        ----------
        X : list of SceneGraph
        y : list of array-like, default=None
            One label array per graph; None takes the graphs' own labels.

        Returns
        -------
        self : SceneGraphStacker
        """
        self._fit(X, y)
        return self

    def _fit(self, X, y):
        self._validate_params()
        graphs = check_graphs(X)
        labels = check_targets(graphs, y)
        self.n_features_in_ = graphs[0].node_features.shape[1]
        self.classes_ = np.unique(np.concatenate(labels))
        self.estimator_ = _fit(self._estimator(), [g.node_features for g in graphs], labels)
        return graphs, labels

    def fit_transform(self, X, y=None):
        """Fit, and return the training graphs with cross-fitted probabilities appended.

        Parameters
        ----------
        X : list of SceneGraph
        y : list of array-like, default=None
            One label array per graph; None takes the graphs' own labels.

        Returns
        -------
        graphs : list of SceneGraph
            Each graph's probabilities come from a model fitted on the graphs
            outside its fold of ``cv``.
        """
        graphs, labels = self._fit(X, y)
        if len(graphs) < 2:
            raise ValueError("fit_transform needs at least 2 graphs to cross-fit the "
                             f"probabilities, got {len(graphs)}")
        cv = self.cv
        if isinstance(cv, Integral):
            cv = GroupKFold(min(int(cv), len(graphs)))
        cv = check_cv(cv)
        idx = np.arange(len(graphs))
        with warnings.catch_warnings():
            # one graph per group: splitters that ignore groups (KFold) lose nothing
            warnings.filterwarnings("ignore", "The groups parameter is ignored", UserWarning)
            folds = list(cv.split(idx.reshape(-1, 1), groups=idx))
        feats = [g.node_features for g in graphs]
        models = Parallel(n_jobs=self.n_jobs)(
            delayed(_fit)(self._estimator(), [feats[i] for i in tr], [labels[i] for i in tr])
            for tr, _ in folds)
        probs = [None] * len(graphs)
        for model, (_, te) in zip(models, folds):
            for i in te:
                probs[i] = self._proba(model, feats[i])
        left = [i for i, p in enumerate(probs) if p is None]
        if left:
            raise ValueError(f"cv left graphs {left[:5]} out of every test fold")
        return [self._with(g, p) for g, p in zip(graphs, probs)]

    def _proba(self, model, F):
        # a fold may lack a class: its column stays 0
        out = np.zeros((len(F), len(self.classes_)))
        out[:, np.searchsorted(self.classes_, model.classes_)] = model.predict_proba(F)
        return out

    @staticmethod
    def _with(g, P):
        return replace(g, node_features=np.hstack([g.node_features, P]))

    def transform(self, X):
        """Graphs with the fitted classifier's class probabilities appended.

        Parameters
        ----------
        X : list of SceneGraph

        Returns
        -------
        graphs : list of SceneGraph
        """
        check_is_fitted(self, "estimator_")
        graphs = check_graphs(X)
        d = graphs[0].node_features.shape[1]
        if d != self.n_features_in_:
            raise ValueError(f"X has {d} node features, the stacker was fitted on "
                             f"{self.n_features_in_}")
        return [self._with(g, self._proba(self.estimator_, g.node_features)) for g in graphs]

    def __sklearn_tags__(self):
        # supervised, but y may stay None: the graphs' own labels are used
        return scene_tags(super().__sklearn_tags__())
