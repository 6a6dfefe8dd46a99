"""Voxel keys: one sortable integer per point for the voxel grid of a given edge length."""

import numpy as np


def voxel_keys(points, size, groups=None):
    """The voxel of every point as one int64 key; equal keys, same voxel.

    Parameters
    ----------
    points : ndarray of shape (n_points, 3), not empty
    size : float
        Edge length of the cubic voxels, from the points' minimum corner.
    groups : ndarray of shape (n_points,), int, default=None
        A group per point (a segment, say): points of different groups never
        share a key, and keys sort by group first.

    Returns
    -------
    keys : ndarray of shape (n_points,), int64
        Keys that sort as the rows ``(group, x, y, z)`` do.
    """
    cols = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
    if groups is not None:
        cols = np.column_stack([np.asarray(groups, dtype=np.int64), cols])
    dims = cols.max(axis=0) + 1
    if np.prod(dims.astype(float)) >= 2.0 ** 62:
        # one int64 cannot pack the grid (millimetre voxels over kilometres):
        # the rank of each row among the distinct rows sorts the same way
        return np.unique(cols, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)
    key = cols[:, 0].copy()
    for d in range(1, cols.shape[1]):
        key = key * dims[d] + cols[:, d]
    return key
