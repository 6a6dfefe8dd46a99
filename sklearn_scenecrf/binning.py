"""The authors' binning of raw features: 10 quantile stumps per feature, bit = value <= stump."""

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_array, check_is_fitted

__all__ = ["QuantileStumpBinner"]


class QuantileStumpBinner(TransformerMixin, BaseEstimator):
    """Binary stump features: for every raw feature and stump ``s_k``, ``x <= s_k``.

    The stumps are the ``k / (n_bins + 1)`` quantiles of the training values
    (``k = 1..n_bins``), as in the authors' svm_struct data, so a feature
    becomes ``n_bins`` monotone bits.  Fit it on training folds only.

    Parameters
    ----------
    n_bins : int, default=10

    Attributes
    ----------
    stumps_ : ndarray of shape (n_features, n_bins)
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.binning import QuantileStumpBinner
    >>> QuantileStumpBinner(n_bins=2).fit_transform(np.arange(6.0)[:, None]).sum(axis=0)
    array([2, 4], dtype=int8)
    """

    def __init__(self, n_bins=10):
        self.n_bins = n_bins

    def fit(self, X, y=None):
        X = check_array(X)
        if not isinstance(self.n_bins, (int, np.integer)) or self.n_bins < 1:
            raise ValueError(f"n_bins must be a positive int, got {self.n_bins!r}")
        q = np.arange(1, self.n_bins + 1) / (self.n_bins + 1)
        self.stumps_ = np.quantile(X, q, axis=0).T
        self.n_features_in_ = X.shape[1]
        return self

    def transform(self, X):
        check_is_fitted(self)
        X = check_array(X)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(f"X has {X.shape[1]} features, the binner was fitted with "
                             f"{self.n_features_in_}")
        return (X[:, :, None] <= self.stumps_[None]).reshape(len(X), -1).astype(np.int8)
