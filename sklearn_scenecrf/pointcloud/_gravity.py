"""Which way is up: the normal of the dominant supporting plane (floor or table).

The package's height features assume ``+z`` is up; a scan from a tilted
sensor, or a frame in camera coordinates (``y`` down, ``z`` forward), breaks
that without a word.  :func:`estimate_up` finds the up direction from the
geometry: the floor or table is the largest family of parallel surface
patches, so the normals vote for it, and a plane fitted to the points of
that family gives the direction to a fraction of a degree.
"""

from numbers import Real

import numpy as np
from scipy.spatial import cKDTree

from ..utils._checks import numeric_float_array
from ..utils._voxels import voxel_keys
from ._organised import OrganisedFrame, organised_normals
from ._segmentation import _pca_normals

__all__ = ["estimate_up"]

#: Candidate directions of the vote: a Fibonacci lattice on the upper half sphere
#: (about 8 degrees apart); the winner is refined (mean shift, then a plane fit), so
#: the lattice only has to be about as fine as ``tolerance``.
N_CANDIDATES = 300

#: Most normals that vote (a regular subsample of the rest; the vote is a count).
MAX_VOTERS = 10_000

_MEAN_SHIFT_ITERATIONS = 3

_PLANE_ITERATIONS = 3


def _hemisphere(n):
    """``n`` nearly uniform unit vectors with ``z >= 0`` (antipodes are the same axis)."""
    k = np.arange(n) + 0.5
    z = 1 - k / n  # (0, 1]
    r = np.sqrt(1 - z * z)
    phi = k * np.pi * (3 - np.sqrt(5))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _unit_vector(name, value):
    v = numeric_float_array(name, value)
    if v.shape != (3,) or not np.isfinite(v).all() or not np.linalg.norm(v) > 0:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {value!r}")
    return v / np.linalg.norm(v)


def _angle(name, value, high):
    if isinstance(value, bool) or not isinstance(value, Real) or not 0 < value <= high:
        raise ValueError(f"{name} must be an angle in (0, {high}] degrees, got {value!r}")
    return float(value)


def _cloud_normals(points, voxel_size):
    """PCA normals of a regular thinning of the cloud (one point a voxel)."""
    keys = voxel_keys(points, voxel_size)
    _, first = np.unique(keys, return_index=True)
    pts = points[np.sort(first)]
    if len(pts) < 3:
        raise ValueError("too few points to estimate normals (fewer than 3 voxels of "
                         f"{voxel_size} m)")
    tree = cKDTree(pts)
    normals, _ = _pca_normals(pts, tree, 20, 4 * voxel_size, 1)
    return pts, normals


def estimate_up(points, normals=None, *, prior=None, max_angle=60.0, tolerance=10.0,
                plane_distance=0.02, viewpoint=None, voxel_size=0.02):
    """Estimate the up direction as the normal of the dominant supporting plane.

    1. Normals: given, or estimated (from the pixel grid for an organised
       frame, :func:`organised_normals`; by PCA over neighbours, one point a
       ``voxel_size`` voxel, for a cloud).
    2. Vote: every candidate axis (a lattice on the sphere, antipodes one
       axis) counts the normals within ``tolerance`` degrees of it; with a
       ``prior``, only axes within ``max_angle`` of it compete.  The winner
       is the direction shared by the most surface: a floor or a table top
       in indoor scans (walls split into several directions, object faces
       into many).
    3. Refine: the axis is re-estimated from its voters (the principal axis
       of their normals), then by least squares (SVD) on the points of the
       dominant plane of that direction: the points whose normals agree
       within ``tolerance`` and that lie within ``plane_distance`` of the
       most populated offset along the axis (the table, not the tops of
       the boxes on it).  This is repeated a few times.
    4. Sign: towards ``viewpoint`` (the sensor sees a support surface from
       above) if given, else along ``prior`` if given, else towards the side
       of the plane where most of the other points lie (objects stand on a
       table, rooms stand on their floor).

    Parameters
    ----------
    points : array-like of shape (n_points, 3) or (height, width, 3), or OrganisedFrame
        Non-finite points are ignored.
    normals : array-like of the same shape, default=None
        Surface normals (any sign); estimated when None.
    prior : array-like of shape (3,), default=None
        A rough up direction, e.g. ``(0, 0, 1)`` for a roughly upright scan
        or ``(0, -1, 0)`` for a frame in camera coordinates (``y`` down).
    max_angle : float, default=60
        With a ``prior``, the largest angle in degrees between it and the
        estimate.
    tolerance : float, default=10
        Angle in degrees within which a normal votes for an axis and counts
        as the plane's.
    plane_distance : float, default=0.02
        Half-width in metres of the band around the dominant plane whose
        points the plane is fitted to.
    viewpoint : array-like of shape (3,), default=None
        The sensor's position (``(0, 0, 0)`` for a frame in camera
        coordinates): up points from the plane towards it.
    voxel_size : float, default=0.02
        Thinning of a cloud before its normals are estimated.

    Returns
    -------
    up : ndarray of shape (3,)
        Unit vector.

    Raises
    ------
    ValueError
        For points or normals of the wrong shape, fewer than three finite
        points, parameters out of range, or no normal within ``max_angle``
        of ``prior``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import estimate_up
    >>> rng = np.random.default_rng(0)
    >>> floor = np.c_[rng.uniform(0, 2, (3000, 2)), rng.normal(0, 0.002, 3000)]
    >>> box = rng.uniform(0.5, 0.8, (1000, 3))
    >>> up = estimate_up(np.r_[floor, box])
    >>> round(float(up @ [0, 0, 1]), 4)  # the floor's normal, towards the box
    1.0
    """
    if isinstance(points, OrganisedFrame):
        points = points.points
    pts = numeric_float_array("points", points)
    if pts.ndim not in (2, 3) or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (n_points, 3) or (height, width, 3), got "
                         f"{pts.shape}")
    tol = _angle("tolerance", tolerance, 90)
    limit = _angle("max_angle", max_angle, 90)
    if (isinstance(plane_distance, bool) or not isinstance(plane_distance, Real)
            or not plane_distance > 0):
        raise ValueError(f"plane_distance must be a number > 0, got {plane_distance!r}")
    if (isinstance(voxel_size, bool) or not isinstance(voxel_size, Real)
            or not voxel_size > 0):
        raise ValueError(f"voxel_size must be a number > 0, got {voxel_size!r}")
    prior = None if prior is None else _unit_vector("prior", prior)
    view = None if viewpoint is None else numeric_float_array("viewpoint", viewpoint)
    if view is not None and (view.shape != (3,) or not np.isfinite(view).all()):
        raise ValueError(f"viewpoint must be 3 finite coordinates, got {viewpoint!r}")

    if normals is None:
        if pts.ndim == 3:
            nrm = organised_normals(pts)
            p, n = pts.reshape(-1, 3), nrm.reshape(-1, 3)
        else:
            finite = np.isfinite(pts).all(axis=1)
            if finite.sum() < 3:
                raise ValueError(f"points holds {int(finite.sum())} finite points; at least "
                                 "3 are needed")
            p, n = _cloud_normals(pts[finite], float(voxel_size))
    else:
        n = numeric_float_array("normals", normals)
        if n.shape != pts.shape:
            raise ValueError(f"normals must have the shape of points {pts.shape}, got "
                             f"{n.shape}")
        p, n = pts.reshape(-1, 3), n.reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        length = np.linalg.norm(n, axis=1)
    keep = np.isfinite(p).all(axis=1) & np.isfinite(n).all(axis=1) & (length > 0)
    if keep.sum() < 3:
        raise ValueError(f"{int(keep.sum())} points have a finite point and normal; at "
                         "least 3 are needed")
    p, n = p[keep], n[keep] / length[keep, None]

    cos_tol = np.cos(np.deg2rad(tol))
    voters = n[::-(-len(n) // MAX_VOTERS)]  # a regular subsample, order kept
    axes = _hemisphere(N_CANDIDATES)
    if prior is not None:
        axes = axes[np.abs(axes @ prior) >= np.cos(np.deg2rad(limit))]
        if not len(axes):  # only with a tiny max_angle: the prior itself competes
            axes = prior[None, :]
    votes = (np.abs(voters @ axes.T) >= cos_tol).sum(axis=0)
    if votes.max() == 0:
        raise ValueError("no normal lies within the tolerance of a candidate direction"
                         + (" within max_angle of the prior" if prior is not None else ""))
    axis = axes[np.argmax(votes)]  # ties: the first candidate
    for _ in range(_MEAN_SHIFT_ITERATIONS):
        axis = _principal_axis(voters[np.abs(voters @ axis) >= cos_tol], axis)

    for _ in range(_PLANE_ITERATIONS):
        agree = np.abs(n @ axis) >= cos_tol
        h = p[agree] @ axis
        offset = _mode(h, plane_distance)
        inlier = np.abs(h - offset) <= plane_distance
        q = p[agree][inlier]
        if len(q) < 3:
            break
        refined = np.linalg.svd(q - q.mean(axis=0), full_matrices=False)[2][2]
        axis = refined if refined @ axis >= 0 else -refined
    if prior is not None and np.degrees(np.arccos(min(abs(axis @ prior), 1.0))) > limit:
        raise ValueError(f"the dominant plane within max_angle={limit} of the prior refines "
                         "to a direction beyond it: no supporting plane near the prior")

    # the sign
    if view is not None:
        offset = _mode(p[np.abs(n @ axis) >= cos_tol] @ axis, plane_distance)
        side = view @ axis - offset
        sign = 1.0 if side >= 0 else -1.0
    elif prior is not None:
        sign = 1.0 if axis @ prior >= 0 else -1.0
    else:
        offset = _mode(p[np.abs(n @ axis) >= cos_tol] @ axis, plane_distance)
        h = p @ axis - offset
        above = np.sum(h > plane_distance)
        below = np.sum(h < -plane_distance)
        sign = 1.0 if above >= below else -1.0
    return sign * axis


def _principal_axis(normals, axis):
    """The principal axis of unoriented normals, signed like ``axis``."""
    if len(normals) < 2:
        return axis
    w, v = np.linalg.eigh(normals.T @ normals)
    out = v[:, -1]
    return out if out @ axis >= 0 else -out


def _mode(h, width):
    """The most populated offset: centre of the densest ``2 width`` window of ``h``."""
    h = np.sort(h)
    if len(h) == 0:
        return 0.0
    # for each start, the points within [h_i, h_i + 2 width]
    end = np.searchsorted(h, h + 2 * width, side="right")
    i = int(np.argmax(end - np.arange(len(h))))
    return float(np.median(h[i:end[i]]))
