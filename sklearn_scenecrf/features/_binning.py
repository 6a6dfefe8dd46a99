"""The authors' binning of raw features: 10 quantile stumps per feature, bit = value <= stump."""

from numbers import Integral

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_is_fitted, validate_data

from ..graphs import SceneGraph, check_graphs
from ..utils._tags import scene_tags

__all__ = ["QuantileStumpBinner", "SceneGraphBinner"]


class QuantileStumpBinner(TransformerMixin, BaseEstimator):
    """Binary stump features: for every raw feature and stump ``s_k``, ``x <= s_k``.

    The stumps are the ``k / (n_bins + 1)`` quantiles of the training values
    (``k = 1..n_bins``), as in the authors' svm_struct data, so a feature
    becomes ``n_bins`` monotone bits.  Fit it on training folds only.

    Parameters
    ----------
    n_bins : int, default=10
        Stumps per feature.  An ``X`` without columns gives an output
        without columns (an edge-feature type may be empty).

    Attributes
    ----------
    stumps_ : ndarray of shape (n_features, n_bins)
        The stumps of every feature, increasing.
    n_features_in_ : int
        Number of raw features.
    feature_names_in_ : ndarray of str
        The columns' names, when ``X`` in :meth:`fit` was a DataFrame with
        string column names.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.features import QuantileStumpBinner
    >>> QuantileStumpBinner(n_bins=2).fit_transform(np.arange(6.0)[:, None]).sum(axis=0)
    array([2, 4])
    """

    _parameter_constraints = {"n_bins": [Interval(Integral, 1, None, closed="left")]}

    def __init__(self, n_bins=10):
        self.n_bins = n_bins

    def fit(self, X, y=None):
        """Place the stumps at the training quantiles.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        y : None
            Ignored.

        Returns
        -------
        self : QuantileStumpBinner
        """
        self._validate_params()
        # sets n_features_in_ (and feature_names_in_ for a DataFrame); a type may
        # have no columns
        X = validate_data(self, X, ensure_min_features=0)
        q = np.arange(1, self.n_bins + 1) / (self.n_bins + 1)
        self.stumps_ = np.quantile(X, q, axis=0).T
        return self

    def transform(self, X):
        """The bits ``x <= stump``, ``n_bins`` per feature, feature by feature.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        bits : ndarray of shape (n_samples, n_features * n_bins), int8
        """
        check_is_fitted(self)
        # refuses another number of columns than in fit, naming both
        X = validate_data(self, X, ensure_min_features=0, reset=False)
        return (X[:, :, None] <= self.stumps_[None]).reshape(len(X), -1).astype(np.int8)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = []  # the output is int8 bits
        return tags


# auto_wrap_output_keys=None: the output is a list of scenes or graphs, not a table, so
# scikit-learn's set_output and transform_output="pandas" leave it alone
class SceneGraphBinner(TransformerMixin, BaseEstimator, auto_wrap_output_keys=None):
    """The authors' binning applied to scene graphs: node and edge features.

    One :class:`QuantileStumpBinner` for the node features and one per
    edge-feature type, fitted on the training graphs only (so that inside a
    pipeline the stumps never see a test fold).  Graphs keep their edges,
    labels and metadata.

    Parameters
    ----------
    n_bins : int, default=10
        Stumps per raw feature.

    Attributes
    ----------
    node_binner_ : QuantileStumpBinner
        Fitted on the node features of all training graphs.
    edge_binners_ : dict of str to QuantileStumpBinner
        One per edge-feature type, fitted on its edges (types that only
        edgeless training graphs had get none).
    edge_widths_ : dict of str to int
        Raw width of every edge-feature type seen in fit.
    n_features_in_ : int
        Node features of the training graphs (the output has
        ``n_features_in_ * n_bins``).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import SceneGraph
    >>> from sklearn_scenecrf.features import SceneGraphBinner
    >>> g = SceneGraph(np.arange(8.0)[:, None], edges=[[0, 1]],
    ...                edge_features={"associative": [[0.5]]})
    >>> SceneGraphBinner(n_bins=3).fit_transform([g])[0].node_features.shape
    (8, 3)
    """

    _parameter_constraints = {"n_bins": [Interval(Integral, 1, None, closed="left")]}

    def __init__(self, n_bins=10):
        self.n_bins = n_bins

    def fit(self, X, y=None):
        """Fit the stumps on the training graphs' node and edge features.

        Parameters
        ----------
        X : list of SceneGraph
        y : None
            Ignored.

        Returns
        -------
        self : SceneGraphBinner
        """
        self._validate_params()
        graphs = check_graphs(X)
        self.node_binner_ = QuantileStumpBinner(n_bins=self.n_bins).fit(
            np.vstack([g.node_features for g in graphs]))
        self.n_features_in_ = self.node_binner_.n_features_in_
        types = sorted({t for g in graphs for t in g.edge_features})
        self.edge_binners_ = {}
        self.edge_widths_ = {}
        for t in types:
            rows = [g.edge_features[t] for g in graphs if t in g.edge_features and g.n_edges]
            widths = {f.shape[1] for f in rows}
            if len(widths) > 1:
                raise ValueError(f"X: edge_features[{t!r}] has different widths "
                                 f"{sorted(widths)} across graphs")
            if rows:
                self.edge_binners_[t] = QuantileStumpBinner(n_bins=self.n_bins).fit(
                    np.vstack(rows))
                self.edge_widths_[t] = widths.pop()
            else:  # only edgeless graphs (one segment): the type is known, its stumps are not
                self.edge_widths_[t] = max(g.edge_features[t].shape[1] for g in graphs
                                           if t in g.edge_features)
        return self

    def transform(self, X):
        """Graphs with binary node and edge features (edges, labels, metadata kept).

        Parameters
        ----------
        X : list of SceneGraph

        Returns
        -------
        graphs : list of SceneGraph
        """
        check_is_fitted(self, "node_binner_")
        out = []
        d = self.node_binner_.n_features_in_
        for i, g in enumerate(check_graphs(X)):
            if g.node_features.shape[1] != d:
                raise ValueError(f"X[{i}].node_features has {g.node_features.shape[1]} columns, "
                                 f"the binner was fitted on {d}")
            ef = {}
            widths = getattr(self, "edge_widths_", None) or {
                t: b.n_features_in_ for t, b in self.edge_binners_.items()}
            for t, F in g.edge_features.items():
                if t not in widths:
                    raise ValueError(f"X[{i}]: edge-feature type {t!r} was not seen in fit "
                                     f"(fitted types: {sorted(widths)})")
                if not len(F):  # no rows: nothing to bin, and the width is unknowable
                    ef[t] = np.zeros((0, widths[t] * self.n_bins), dtype=np.int8)
                    continue
                b = self.edge_binners_.get(t)
                if b is None:
                    raise ValueError(f"X[{i}]: edge-feature type {t!r} had no edges in the "
                                     "training graphs, so its stumps were never placed")
                if F.shape[1] != b.n_features_in_:
                    raise ValueError(f"X[{i}].edge_features[{t!r}] has {F.shape[1]} columns, "
                                     f"the binner was fitted on {b.n_features_in_}")
                ef[t] = b.transform(F)
            out.append(SceneGraph(self.node_binner_.transform(g.node_features), edges=g.edges,
                                  edge_features=ef, labels=g.labels, attributes=g.attributes,
                                  scene_id=g.scene_id, segment_ids=g.segment_ids,
                                  metadata=g.metadata))
        return out

    def __sklearn_tags__(self):
        return scene_tags(super().__sklearn_tags__())
