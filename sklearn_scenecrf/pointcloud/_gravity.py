"""Which way is up: the normal of the dominant supporting plane (floor or table).

The package's height features assume ``+z`` is up; a scan from a tilted
sensor, or a frame in camera coordinates (``y`` down, ``z`` forward), breaks
that without a word.  :func:`estimate_up` finds the up direction from the
geometry: the floor or table is the largest family of parallel surface
patches, so the normals vote for it, and a plane fitted to the points of
that family gives the direction to a fraction of a degree.
:func:`align_to_gravity` rotates a scene so that up is ``+z``, and warns when
a scan's up is far from the one it is said to have.
"""

import warnings
from numbers import Real

import numpy as np
from scipy.spatial import cKDTree

from ..utils._checks import AXES, numeric_float_array
from ..utils._voxels import voxel_keys
from ._organised import OrganisedFrame, _smallest_eigenvector, organised_normals
from ._scene import Scene

__all__ = ["estimate_up", "align_to_gravity"]

#: Candidate directions of the vote: a Fibonacci lattice on the upper half sphere
#: (about 8 degrees apart); the winner is refined (mean shift, then a plane fit), so
#: the lattice only has to be about as fine as ``tolerance``.
N_CANDIDATES = 300

#: Most normals that vote (a regular subsample of the rest; the vote is a count).
MAX_VOTERS = 10_000

_MEAN_SHIFT_ITERATIONS = 3

_PLANE_ITERATIONS = 3

_NEIGHBOURS = 20  # of a cloud's normals
_CHUNK = 50_000  # points a block of them

#: Without a prior, the up direction is ambiguous (a warning says so) when the
#: second most voted axis more than :data:`RIVAL_ANGLE` degrees from the winner has
#: at least this share of its votes: two long walls against a floor, say.
AMBIGUOUS_SHARE = 0.5

#: Angle in degrees beyond which another axis is a rival of the winner, not the same
#: plane seen through noisy normals.
RIVAL_ANGLE = 30.0

#: Points (with normals) of the quick estimate that checks an explicit ``up``.
_CHECK_POINTS = 100_000

def _hemisphere(n):
    """``n`` nearly uniform unit vectors with ``z >= 0`` (antipodes are the same axis)."""
    k = np.arange(n) + 0.5
    z = 1 - k / n  # (0, 1]
    r = np.sqrt(1 - z * z)
    phi = k * np.pi * (3 - np.sqrt(5))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _unit_vector(name, value):
    """A unit 3-vector from an axis name of :data:`AXES` or a non-zero vector."""
    if isinstance(value, str):
        if value not in AXES:
            raise ValueError(f"{name} must be one of {', '.join(map(repr, AXES))} or a "
                             f"3-vector, got {value!r}")
        return np.array(AXES[value])
    v = numeric_float_array(name, value)
    if v.shape != (3,) or not np.isfinite(v).all() or not np.linalg.norm(v) > 0:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {value!r}")
    return v / np.linalg.norm(v)


def _angle(name, value, high):
    if isinstance(value, bool) or not isinstance(value, Real) or not 0 < value <= high:
        raise ValueError(f"{name} must be an angle in (0, {high}] degrees, got {value!r}")
    return float(value)


def _cloud_normals(points, voxel_size):
    """PCA normals of a regular thinning of the cloud (one point a voxel).

    Each kept point's normal is the least-spread direction of its 20 nearest
    kept neighbours within ``4 voxel_size`` (itself included).
    """
    keys = voxel_keys(points, voxel_size)
    _, first = np.unique(keys, return_index=True)
    pts = points[np.sort(first)]
    if len(pts) < 3:
        raise ValueError("too few points to estimate normals (fewer than 3 voxels of "
                         f"{voxel_size} m)")
    tree = cKDTree(pts)
    k = min(_NEIGHBOURS, len(pts))
    normals = np.empty_like(pts)
    for start in range(0, len(pts), _CHUNK):
        q = pts[start:start + _CHUNK]
        dist, idx = tree.query(q, k=k, distance_upper_bound=4 * voxel_size)
        found = np.isfinite(dist)
        h = pts[np.where(found, idx, 0)] - q[:, None, :]  # offsets; missing ones weigh 0
        h *= found[..., None]
        count = found.sum(axis=1)[:, None]
        mean = h.sum(axis=1) / count
        cov = np.einsum("nki,nkj->nij", h, h) / count[..., None] - \
            mean[:, :, None] * mean[:, None, :]
        normals[start:start + _CHUNK] = _smallest_eigenvector(
            cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2])
    return pts, normals


def estimate_up(points, normals=None, *, prior="auto", max_angle=60.0, tolerance=10.0,
                plane_distance=0.02, viewpoint="auto", voxel_size=0.02):
    """Estimate the up direction as the normal of the dominant supporting plane.

    1. Normals: given, or estimated (from the pixel grid for an organised
       frame or a scene with a grid, :func:`organised_normals`; by PCA over
       neighbours, one point a ``voxel_size`` voxel, for a cloud).  A
       scene's own ``normals`` are used when it has them.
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

    Without a prior, a UserWarning says when the answer is ambiguous: an
    axis more than :data:`RIVAL_ANGLE` degrees from the winner has at least
    :data:`AMBIGUOUS_SHARE` of its votes (the two long walls of a room
    against its floor).

    Parameters
    ----------
    points : Scene, OrganisedFrame or array-like of shape (n_points, 3) or (height, width, 3)
        Non-finite points are ignored.
    normals : array-like of the same shape, default=None
        Surface normals (any sign); estimated when None (a scene's own by
        default).
    prior : "auto", None, str or array-like of shape (3,), default="auto"
        A rough up direction, e.g. ``(0, 0, 1)`` (or ``"z"``) for a roughly
        upright scan or ``(0, -1, 0)`` (``"-y"``) for a frame in camera
        coordinates (``y`` down).  ``"auto"``: for a :class:`Scene`, from
        its capture: with cameras, the mean of their ``-y`` axes (the
        image's up) over the cameras that saw its points; with a grid and
        no cameras (a frame in camera coordinates), ``(0, -1, 0)``; else
        none.  For arrays and frames ``"auto"`` is None: no prior.
    max_angle : float, default=60
        With a ``prior``, the largest angle in degrees between it and the
        estimate.
    tolerance : float, default=10
        Angle in degrees within which a normal votes for an axis and counts
        as the plane's.
    plane_distance : float, default=0.02
        Half-width in metres of the band around the dominant plane whose
        points the plane is fitted to.
    viewpoint : "auto", None or array-like of shape (3,), default="auto"
        The sensor's position (``(0, 0, 0)`` for a frame in camera
        coordinates): up points from the plane towards it.  ``"auto"``: for
        a :class:`Scene`, the centre of the one camera that saw all its
        points, or ``(0, 0, 0)`` for a grid without cameras; else None.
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

    See Also
    --------
    align_to_gravity : Rotate a scene so that up is ``+z``.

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
    up, _, _ = _estimate(points, normals, prior=prior, max_angle=max_angle, tolerance=tolerance,
                      plane_distance=plane_distance, viewpoint=viewpoint,
                      voxel_size=voxel_size)
    return up


def _scene_priors(scene):
    """``(prior, viewpoint)`` of a scene's capture, as ``"auto"`` takes them."""
    if scene.cameras is not None and len(scene.cameras):
        used = np.arange(len(scene.cameras))
        if scene.camera_index is not None and np.any(scene.camera_index >= 0):
            used = np.unique(scene.camera_index[scene.camera_index >= 0])
        image_up = -scene.cameras[used, :3, 1].mean(axis=0)  # the y axis points down
        norm = np.linalg.norm(image_up)
        prior = image_up / norm if norm > 0.5 else None  # cameras that disagree: none
        view = scene.cameras[used[0], :3, 3] if len(used) == 1 else None
        return prior, view
    if scene.grid_shape is not None:  # a frame in its camera's coordinates
        return np.array([0.0, -1.0, 0.0]), np.zeros(3)
    return None, None


def _estimate(points, normals=None, *, prior="auto", max_angle=60.0, tolerance=10.0,
              plane_distance=0.02, viewpoint="auto", voxel_size=0.02, warn=True, against=None,
              max_points=None):
    """:func:`estimate_up`, ``ambiguity`` (the best rival axis's share of the votes) and
    ``against``'s share of them (the normals within ``tolerance`` of that axis; None
    without it).  ``max_points``: a regular subsample of at most that many points
    (with normals) does all the work (a quick check)."""
    auto_prior = auto_view = None
    if isinstance(points, Scene):
        scene = points
        auto_prior, auto_view = _scene_priors(scene)
        if normals is None and scene.normals is not None:
            normals = scene.normals
        points = scene.points if normals is not None or scene.grid_shape is None \
            else scene.to_grid()
    elif isinstance(points, OrganisedFrame):
        points = points.points
    if isinstance(prior, str) and prior == "auto":
        prior = auto_prior
    if isinstance(viewpoint, str) and viewpoint == "auto":
        viewpoint = auto_view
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
    if max_points is not None and len(p) > max_points:
        step = -(-len(p) // max_points)
        p, n = p[::step], n[::step]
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
    best = int(np.argmax(votes))  # ties: the first candidate
    support = None if against is None else float(
        np.sum(np.abs(voters @ against) >= cos_tol) / votes[best])
    axis = axes[best]
    rivals = np.abs(axes @ axis) < np.cos(np.deg2rad(RIVAL_ANGLE))
    ambiguity = float(votes[rivals].max() / votes[best]) if rivals.any() else 0.0
    rival = axes[rivals][np.argmax(votes[rivals])] if rivals.any() else None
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
    up = sign * axis
    if warn and prior is None and ambiguity >= AMBIGUOUS_SHARE:
        between = np.degrees(np.arccos(min(abs(float(rival @ axis)), 1.0)))
        warnings.warn(f"the up direction is ambiguous: the normals of another family of "
                      f"planes, {between:.0f} degrees from the estimate "
                      f"{np.round(up, 3).tolist()}, have {ambiguity:.0%} of its votes (walls "
                      "against a floor?); give a rough prior (e.g. prior='z' for a roughly "
                      "level scan, '-y' for a frame in camera coordinates), up= an axis, "
                      "or a scene with its cameras", UserWarning, stacklevel=3)
    return up, ambiguity, support


def _rotation_to_z(up):
    """The smallest rotation taking the unit vector ``up`` to ``+z`` (3x3)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.clip(up @ z, -1.0, 1.0))
    v = np.cross(up, z)
    s = float(np.linalg.norm(v))
    if s < 1e-12:  # already +z, or -z: half a turn about x
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k * ((1.0 - c) / (s * s))


def _angle_between(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b),
                                              -1.0, 1.0))))


def align_to_gravity(scene, up="auto", *, warn_angle=30.0, **estimate_params):
    """The scene rotated so that its up direction is ``+z``, as the package assumes.

    The height features (:class:`~sklearn_scenecrf.features.NodeFeaturizer`'s
    heights above the floor, vertical extents, normals' ``z``) take ``+z``
    as up; a scan from a tilted sensor, or a frame in camera coordinates
    (``y`` down, ``z`` forward), gives wrong ones without this.  The
    rotation is the smallest that takes ``up`` to ``+z`` (about the
    horizontal axis between them; nothing turns about the vertical): points,
    normals and camera poses are rotated, nothing is translated, and the
    grid, images, pixels and intrinsics stay as they are.

    Parameters
    ----------
    scene : Scene
    up : "auto", str or array-like of shape (3,), default="auto"
        The scene's up direction in its coordinates: ``"auto"`` estimates
        it (:func:`estimate_up` with the scene's priors: its cameras'
        ``-y`` axes and centre, or ``(0, -1, 0)`` and the origin for a grid
        without cameras, else none, with a warning when the answer is
        ambiguous); an axis name (``"z"``, ``"-y"``, ...; ``"z"`` leaves
        the scene as it is) or a vector gives it.
    warn_angle : float or None, default=30
        With an explicit ``up``, the up estimated as ``"auto"`` does is
        compared with it, and a UserWarning says when they are more than
        this many degrees apart (``up="z"`` on a tilted scan, or on a frame
        in camera coordinates) and fewer than :data:`AMBIGUOUS_SHARE` as
        many normals as the estimate's lie within ``tolerance`` of ``up``
        (so not for a room whose long walls outvote its floor); nothing is
        said when the geometry gives no estimate.  None: no check, and no
        estimate (no time).  Not used with ``"auto"``.
    **estimate_params
        Passed to :func:`estimate_up` (``prior``, ``viewpoint``,
        ``tolerance``, ``max_angle``, ``plane_distance``, ``voxel_size``,
        ``normals``).

    Returns
    -------
    scene : Scene
        A copy with ``points`` and ``normals`` rotated (``p @ R.T``) and
        ``cameras`` turned with them (``R`` before each pose).  A scene with
        a grid and no cameras is a frame in its camera's coordinates: when
        rotated, it gets that camera, ``cameras[0]`` the rotation
        (camera-to-world) and every ``camera_index`` 0, so that the camera
        is kept.  With ``up="z"`` the arrays are the scene's own.
        ``metadata["gravity_rotation"]`` is the 3x3 rotation from the
        coordinates the scene first had (before any earlier alignment) to
        these: ``original = aligned.points @ R``;
        ``metadata["gravity_up"]`` is the up direction in those first
        coordinates (``R[2]``).

    Raises
    ------
    TypeError
        If ``scene`` is not a Scene.
    ValueError
        For an unknown axis name, a zero or non-finite vector, an unknown
        or bad estimation parameter, or (``"auto"``) a scene whose up cannot
        be estimated (:func:`estimate_up`).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.pointcloud import align_to_gravity
    >>> s = Scene(np.array([[0.0, 1, 0], [0, 2, 3]]))
    >>> t = align_to_gravity(s, up="y")  # a scan whose up is +y
    >>> np.round(t.points, 6).tolist(), t.metadata["gravity_up"].tolist()
    ([[0.0, 0.0, 1.0], [0.0, -3.0, 2.0]], [0.0, 1.0, 0.0])
    >>> back = t.points @ t.metadata["gravity_rotation"]
    >>> bool(np.allclose(back, s.points))
    True
    """
    return _align(scene, up, warn_angle=warn_angle, stacklevel=3,
                  advice="pass up='auto' (or the right axis) to align it, or warn_angle=None "
                         "to silence this", **estimate_params)


def _align(scene, up, *, warn_angle, advice, stacklevel, **estimate_params):
    """:func:`align_to_gravity`; its warning ends with ``advice`` and points
    ``stacklevel`` frames up."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    known = {"normals", "prior", "max_angle", "tolerance", "plane_distance", "viewpoint",
             "voxel_size"}
    unknown = sorted(set(estimate_params) - known)
    if unknown:
        raise ValueError(f"unknown estimate_up parameters {unknown}; known: {sorted(known)}")
    if warn_angle is not None and (isinstance(warn_angle, bool)
                                   or not isinstance(warn_angle, Real)
                                   or not 0 <= warn_angle <= 180):
        raise ValueError(f"warn_angle must be an angle in [0, 180] degrees or None, got "
                         f"{warn_angle!r}")
    if isinstance(up, str) and up == "auto":
        vector, _, _ = _estimate(scene, **estimate_params)
    else:
        vector = _unit_vector("up", up)
        if warn_angle is not None:
            try:
                found, _, support = _estimate(scene, warn=False, against=vector,
                                              max_points=_CHECK_POINTS, **estimate_params)
            except ValueError:  # no estimate, nothing to compare
                found = None
            # not when planes across ``up`` are common too (a floor beside long walls)
            if (found is not None and _angle_between(found, vector) > warn_angle
                    and support < AMBIGUOUS_SHARE):
                warnings.warn(
                    f"scene {scene.name!r}: its up direction, estimated from its geometry, is "
                    f"{np.round(found, 3).tolist()}, {_angle_between(found, vector):.0f} "
                    f"degrees from up={up if isinstance(up, str) else vector.tolist()!r}: "
                    "the package takes that as up (height features), so it is probably "
                    f"tilted or in camera coordinates; {advice}", UserWarning,
                    stacklevel=stacklevel)
    R = _rotation_to_z(vector)
    R4 = np.eye(4)
    R4[:3, :3] = R
    changes = {}
    if not np.array_equal(R, np.eye(3)):  # up="z": the arrays are shared, not copied
        changes["points"] = scene.points @ R.T
        if scene.normals is not None:
            changes["normals"] = scene.normals @ R.T
        if scene.cameras is not None:
            changes["cameras"] = np.einsum("ij,vjk->vik", R4, scene.cameras)
        elif scene.grid_shape is not None and (scene.camera_index is None
                                               or np.all(scene.camera_index == 0)):
            changes["cameras"] = R4[None]
            changes["camera_index"] = np.zeros(scene.n_points, np.int64)
    before = scene.metadata.get("gravity_rotation")
    total = R if before is None else R @ np.asarray(before, dtype=float)
    metadata = dict(scene.metadata, gravity_rotation=total, gravity_up=total[2].copy())
    return scene.replace(metadata=metadata, **changes)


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
