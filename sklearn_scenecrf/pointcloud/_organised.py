"""Organised RGB-D frames: the sensor's pixel grid kept, holes and all, and segmented on it.

A Kinect-style frame is a ``height x width`` image of 3-D points, with holes
(NaN) where the sensor saw nothing.  A :class:`Scene` keeps such a grid as
``grid_shape`` and ``grid_index`` (its valid pixels); an :class:`OrganisedFrame`
holds it as ``(height, width, 3)`` arrays, NaN at the holes, which is what the
grid kernels take: :meth:`OrganisedFrame.from_scene` and
:meth:`OrganisedFrame.to_scene` go from one to the other.  :func:`read_organised`
reads a frame through :func:`~sklearn_scenecrf.read_scene` (re-gridding an
unorganised cloud through the camera's intrinsics), :func:`frame_from_rgbd`
back-projects a depth image (as :meth:`Scene.from_rgbd` does), and
:func:`segment_organised` over-segments the frame on its grid: normals from
pixel windows (:func:`organised_normals`), region growing over neighbouring
pixels, no k-d tree.  The criterion is :class:`SceneSegmenter`'s (smooth,
continuous surfaces; core points link, the others attach), with the grid
standing in for the radius search.

The loops that do not vectorise (pixel windows, union-find, the seeded region
growing that attaches the last pixels) are numba kernels, compiled on first
use and cached on disk; without numba they run as (slow) Python with the same
results.
"""

import heapq
import threading
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

from ..utils._checks import check_metadata, check_name, numeric_float_array
from ..utils._numba import compile_kernels
from ._io import read_scene
from ._scene import Scene, _back_project, _label_codes, _pinhole

__all__ = ["OrganisedFrame", "read_organised", "frame_from_rgbd", "organised_normals",
           "segment_organised"]

#: Largest distance in pixels of a re-gridded point's projection from its pixel's
#: centre (:func:`read_organised` on an unorganised cloud); beyond it the
#: intrinsics are not the ones the cloud was made with.
PIXEL_TOLERANCE = 0.05

# the 8 neighbours of a pixel, the 4 "forward" ones first (each pair once)
_FORWARD = np.array([[0, 1], [1, -1], [1, 0], [1, 1]], np.int64)
_NEIGHBOURS8 = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0],
                         [1, 1]], np.int64)
_NEIGHBOURS4 = np.array([[-1, 0], [0, -1], [0, 1], [1, 0]], np.int64)


# ----------------------------------------------------------------------------
# the frame
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class OrganisedFrame:
    """One organised frame: points on the sensor's pixel grid, NaN in the holes.

    Parameters
    ----------
    points : array-like of shape (height, width, 3)
        The 3-D point of every pixel in metres, in camera coordinates (``x``
        right, ``y`` down, ``z`` forward, as Kinect frames and PCL's
        organised clouds are); a pixel with a non-finite coordinate is a
        hole, and all three of its coordinates are set to NaN.
    colors : array-like of shape (height, width, 3), default=None
        RGB in ``[0, 1]`` (``uint8`` images are divided by 255).  Values at
        holes are not checked.
    labels : array-like of shape (height, width), default=None
        Integer ground-truth labels, ``-1`` for unlabelled pixels.
    name : str, default=None
    metadata : dict, default={}
        :func:`read_organised` puts the file's path, format and, for a
        re-gridded cloud, ``"regridded": True`` here.

    Attributes
    ----------
    shape : tuple of int
        ``(height, width)``.
    valid : ndarray of shape (height, width)
        True where the pixel holds a point.
    n_valid : int

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import OrganisedFrame
    >>> pts = np.ones((2, 3, 3))
    >>> pts[0, 0] = np.nan
    >>> f = OrganisedFrame(pts)
    >>> f.shape, f.n_valid
    ((2, 3), 5)
    """

    points: np.ndarray
    colors: np.ndarray = None
    labels: np.ndarray = None
    name: str = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        pts = numeric_float_array("points", self.points)
        if pts.ndim != 3 or pts.shape[2] != 3:
            raise ValueError(f"points must have shape (height, width, 3), got {pts.shape}")
        if pts.shape[0] < 1 or pts.shape[1] < 1:
            raise ValueError(f"points must have at least one row and column, got {pts.shape}")
        hole = ~np.isfinite(pts).all(axis=2)
        pts = np.ascontiguousarray(pts)  # one layout for the compiled kernels
        if hole.any():
            pts = pts.copy()
            pts[hole] = np.nan
        self.points = pts
        if self.colors is not None:
            raw = np.asarray(self.colors)
            c = numeric_float_array("colors", raw)
            if c.shape != pts.shape:
                raise ValueError(f"colors must have shape {pts.shape} like points, "
                                 f"got {c.shape}")
            if raw.dtype == np.uint8:
                c = c / 255.0
            seen = c[~hole]
            if seen.size and not (np.isfinite(seen).all() and seen.min() >= 0
                                  and seen.max() <= 1):
                raise ValueError("colors must lie in [0, 1] (or be a uint8 image) at the "
                                 "valid pixels")
            self.colors = c
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != pts.shape[:2]:
                raise ValueError(f"labels must have shape {pts.shape[:2]}, got {lab.shape}")
            if lab.dtype.kind == "f" and np.all(lab == np.round(lab)):
                lab = lab.astype(np.int64)
            if lab.dtype.kind not in "iu" or lab.dtype.kind == "b":
                raise ValueError(f"labels must be integers, got dtype {lab.dtype}")
            self.labels = lab.astype(np.int64)
        self.name = check_name("name", self.name)
        self.metadata = check_metadata(self.metadata)

    @property
    def shape(self):
        """``(height, width)`` of the grid."""
        return self.points.shape[:2]

    @property
    def valid(self):
        """Boolean ``(height, width)`` mask of the pixels that hold a point."""
        return ~np.isnan(self.points[..., 0])

    @property
    def n_valid(self):
        """Number of pixels that hold a point."""
        return int(self.valid.sum())

    def to_scene(self, segments=None):
        """The frame's valid pixels as a :class:`Scene` that keeps the grid.

        Parameters
        ----------
        segments : array-like of shape (height, width), default=None
            E.g. :func:`segment_organised`'s output, carried to the scene.

        Returns
        -------
        scene : Scene
            The valid pixels in row-major order, with colours and labels
            where the frame has them; ``grid_shape`` is ``(height, width)``
            and ``grid_index`` the flat pixel index (``row * width +
            column``) of every point.  The points stay in the frame's
            (camera) coordinates; the scene has no cameras.

        Raises
        ------
        ValueError
            If the frame has no valid pixel, or ``segments`` has the wrong
            shape.

        See Also
        --------
        OrganisedFrame.from_scene : The way back.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf.pointcloud import OrganisedFrame
        >>> pts = np.ones((2, 2, 3))
        >>> pts[1, 0] = np.nan
        >>> s = OrganisedFrame(pts).to_scene()
        >>> s.grid_shape, s.grid_index.tolist()
        ((2, 2), [0, 1, 3])
        """
        valid = self.valid
        if not valid.any():
            raise ValueError("the frame has no valid pixel")
        index = np.flatnonzero(valid)
        fields = {}
        if self.colors is not None:
            fields["colors"] = self.colors.reshape(-1, 3)[index]
        if self.labels is not None:
            fields["labels"] = self.labels.reshape(-1)[index]
        if segments is not None:
            seg = np.asarray(segments)
            if seg.shape != self.shape:
                raise ValueError(f"segments must have shape {self.shape}, got {seg.shape}")
            fields["segments"] = seg.reshape(-1)[index]
        return Scene(self.points.reshape(-1, 3)[index], name=self.name,
                     metadata=dict(self.metadata), grid_shape=tuple(self.shape),
                     grid_index=index, **fields)

    @classmethod
    def from_scene(cls, scene, *, intrinsics=None, shape=None):
        """The organised frame of a scene: its points back on their pixels, NaN at holes.

        A scene with a grid (``grid_shape``, ``grid_index``: read from an
        organised file, made by :meth:`Scene.from_rgbd` or
        :meth:`to_scene`) is put on it as it is.  A scene without one is
        re-gridded through the camera's ``intrinsics``: every point's
        projection must fall on a pixel centre (within
        :data:`PIXEL_TOLERANCE` pixels), inside the image, one point a pixel.

        The frame is in the camera's coordinates, as frames are: the points
        of a scene with cameras are moved into the coordinates of the one
        camera that saw them all (``cameras[k]``, ``k`` their
        ``camera_index``, or the only camera); those of a scene without
        cameras are taken as they are.

        Parameters
        ----------
        scene : Scene
        intrinsics : array-like, default=None
            A 3x3 camera matrix or ``(fx, fy, cx, cy)`` in pixels, for a
            scene without a grid; ``scene.intrinsics`` by default.  Pixel
            ``(row v, column u)`` sees ``x = (u - cx) z / fx``, ``y = (v -
            cy) z / fy``.
        shape : (int, int), default=None
            ``(height, width)`` of the grid of a scene without one; by
            default ``(2 cy + 1, 2 cx + 1)`` rounded (the principal point at
            the image's centre: 480 x 640 for PCL's Kinect ``cx = 319.5, cy
            = 239.5``).

        Returns
        -------
        frame : OrganisedFrame
            ``colors`` (0 at holes) and integer ``labels`` (-1 at holes)
            where the scene has them; string labels become their codes in
            ``scene.classes``, which go to ``metadata["classes"]``.  The
            metadata is the scene's without its per-point arrays, with
            ``regridded`` (True for a scene without a grid).

        Raises
        ------
        ValueError
            If the points of a scene with cameras come from several, a scene
            without a grid has no intrinsics, or its points do not project
            onto distinct pixel centres of the grid (or have ``z <= 0``).

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> from sklearn_scenecrf.pointcloud import OrganisedFrame
        >>> depth = np.full((3, 4), 2000, np.uint16)
        >>> depth[0, 0] = 0
        >>> f = OrganisedFrame.from_scene(Scene.from_rgbd(depth, intrinsics=(500, 500, 1.5, 1)))
        >>> f.shape, f.n_valid, bool(np.isnan(f.points[0, 0, 0]))
        ((3, 4), 11, True)
        """
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
        points = _camera_points(scene)
        regridded = scene.grid_shape is None
        if regridded:
            k = scene.intrinsics if intrinsics is None else intrinsics
            if k is None:
                raise ValueError("the scene has no grid: pass the camera's intrinsics to put "
                                 "its points back on their pixels")
            grid_shape, grid_index = _project_to_grid(points, k, shape)
            scene = scene.replace(grid_shape=grid_shape, grid_index=grid_index)
        grid = scene.to_grid(points)
        colors = None if scene.colors is None else scene.to_grid("colors", fill=0.0)
        metadata = {k: v for k, v in scene.metadata.items()
                    if k not in ("distance", "extra_fields")}
        labels = None
        if scene.labels is not None:
            codes = scene.labels
            if codes.dtype.kind in "US":
                metadata["classes"] = scene.classes
                codes = _label_codes(codes, metadata["classes"]).astype(np.int64)
            labels = scene.to_grid(codes, fill=-1)
        metadata["regridded"] = regridded
        return cls(grid, colors=colors, labels=labels, name=scene.name, metadata=metadata)


def _frame_pose(scene):
    """The camera-to-world pose (4x4) of the one camera that saw the scene's points,
    the identity for a scene without cameras (already in camera coordinates)."""
    if scene.cameras is None:
        return np.eye(4)
    if scene.camera_index is not None:
        used = np.unique(scene.camera_index)
    else:
        used = np.arange(len(scene.cameras))
    if len(used) != 1 or used[0] < 0:
        raise ValueError(f"a frame is one camera's: the scene's points come from cameras "
                         f"{used.tolist()[:5]} (camera_index; -1: none)")
    return scene.cameras[used[0]]


def _camera_points(scene):
    """The scene's points in the coordinates of the one camera that saw them."""
    if scene.cameras is None:
        return scene.points
    pose = _frame_pose(scene)
    return (scene.points - pose[:3, 3]) @ pose[:3, :3]


def _grid_segments(scene, **params):
    """``(segments, normals)`` of a scene with a grid, one row a point, from
    :func:`segment_organised` (``params``) on its frame in camera coordinates.

    The normals are the segmentation's, turned back into the scene's coordinates
    and pointing towards the camera; a point whose window holds fewer than 3
    points gets the unit vector towards the camera.  What ``SceneSegmenter``
    does with a scene that has a grid.
    """
    if scene.grid_shape is None:
        raise ValueError("the scene has no grid (grid_shape and grid_index are None)")
    pose = _frame_pose(scene)
    frame = OrganisedFrame.from_scene(scene)
    seg, nrm = segment_organised(frame, return_normals=True, **params)
    rows = scene.grid_index
    normals = nrm.reshape(-1, 3)[rows]
    missing = ~np.isfinite(normals).all(axis=1)
    if missing.any():
        towards = -frame.points.reshape(-1, 3)[rows[missing]]
        normals[missing] = towards / np.linalg.norm(towards, axis=1, keepdims=True)
    return seg.reshape(-1)[rows], normals @ pose[:3, :3].T


def _project_to_grid(points, intrinsics, shape):
    """``(grid_shape, grid_index)`` of points in camera coordinates, by projection."""
    fx, fy, cx, cy = _pinhole(intrinsics)
    if shape is None:
        shape = (int(round(2 * cy + 1)), int(round(2 * cx + 1)))
    if (isinstance(shape, (str, bytes)) or not hasattr(shape, "__len__") or len(shape) != 2
            or not all(isinstance(s, Integral) and not isinstance(s, bool) and s > 0
                       for s in shape)):
        raise ValueError(f"shape must be (height, width), two integers > 0, got {shape!r}")
    height, width = int(shape[0]), int(shape[1])
    p = points
    if np.any(p[:, 2] <= 0):
        raise ValueError(f"{int(np.sum(p[:, 2] <= 0))} points have z <= 0: not in the "
                         "camera's coordinates (z forward)")
    u = p[:, 0] / p[:, 2] * fx + cx
    v = p[:, 1] / p[:, 2] * fy + cy
    ui, vi = np.round(u), np.round(v)
    off = np.maximum(np.abs(u - ui), np.abs(v - vi))
    if off.max() > PIXEL_TOLERANCE:
        raise ValueError(f"{int(np.sum(off > PIXEL_TOLERANCE))} of {len(p)} points project up "
                         f"to {off.max():.3g} pixels off a pixel centre (tolerance "
                         f"{PIXEL_TOLERANCE}): the intrinsics {fx, fy, cx, cy} are not the "
                         "cloud's")
    inside = (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height)
    if not inside.all():
        raise ValueError(f"{int(np.sum(~inside))} points project outside the {height} x "
                         f"{width} grid")
    flat = vi.astype(np.int64) * width + ui.astype(np.int64)
    n_same = len(flat) - len(np.unique(flat))
    if n_same:
        raise ValueError(f"{n_same} points fall on a pixel another point already holds")
    return (height, width), flat


def read_organised(path, *, intrinsics=None, shape=None, name=None):
    """Read an organised frame, holes kept, from a point file (or re-grid a cloud).

    :func:`~sklearn_scenecrf.read_scene` reads the file (any format it
    reads, with its checks; points holding NaN or inf dropped, as
    ``remove_nonfinite=True``), and :meth:`OrganisedFrame.from_scene` puts
    the points on their pixels: an organised PCD file (``HEIGHT`` > 1; any
    ``DATA``, compressed too) or a file :func:`~sklearn_scenecrf.write_scene`
    wrote from a scene with a grid has its grid; an unorganised cloud (cut
    out of such a frame, its holes dropped) is put back on its grid through
    the camera's ``intrinsics``: every point's projection must fall on a
    pixel centre (within :data:`PIXEL_TOLERANCE` pixels), inside the image,
    one point a pixel.

    Parameters
    ----------
    path : str or path-like
        A point file :func:`~sklearn_scenecrf.read_scene` reads, with ``x y
        z`` and optionally colours and integer labels (a ``label`` field's
        ``0`` read as ``-1``, unlabelled).
    intrinsics : array-like, default=None
        A 3x3 camera matrix or ``(fx, fy, cx, cy)`` in pixels; needed only
        for an unorganised cloud.  Pixel ``(row v, column u)`` sees
        ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``.
    shape : (int, int), default=None
        ``(height, width)`` of the grid of an unorganised cloud; by default
        ``(2 cy + 1, 2 cx + 1)`` rounded (the principal point at the image's
        centre: 480 x 640 for PCL's Kinect ``cx = 319.5, cy = 239.5``).
    name : str, default=None
        The file name without extension by default.

    Returns
    -------
    frame : OrganisedFrame
        ``metadata`` holds ``path``, ``format`` and ``regridded`` (and
        ``classes`` for string labels).

    Raises
    ------
    ValueError
        For a corrupt file (as :func:`~sklearn_scenecrf.read_scene`), an
        unorganised cloud without ``intrinsics``, or points that do not
        project onto distinct pixel centres of the grid.

    See Also
    --------
    read_scene : The same reading, as a :class:`Scene` that keeps the grid.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import Scene, write_scene
    >>> from sklearn_scenecrf.pointcloud import read_organised
    >>> u, v = np.meshgrid(np.arange(4.0), np.arange(3.0))
    >>> pts = np.c_[(u.ravel() - 1.5) / 500, (v.ravel() - 1.0) / 500, np.ones(12)]
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = write_scene(Scene(pts[1:]), os.path.join(d, "f.pcd"))  # pixel 0 dropped
    ...     f = read_organised(p, intrinsics=(500, 500, 1.5, 1.0))
    >>> f.shape, f.n_valid, bool(np.isnan(f.points[0, 0, 0]))
    ((3, 4), 11, True)
    """
    scene = read_scene(path, remove_nonfinite=True, name=name)
    if scene.grid_shape is None and intrinsics is None:
        raise ValueError(f"{scene.metadata['path']}: the cloud is not organised (HEIGHT 1, no "
                         "grid): pass the camera's intrinsics to put its points back on "
                         "their pixels")
    try:
        frame = OrganisedFrame.from_scene(scene, intrinsics=intrinsics, shape=shape)
    except ValueError as exc:
        raise ValueError(f"{scene.metadata['path']}: {exc}") from None
    keep = ("path", "format", "classes", "regridded")
    frame.metadata = {k: frame.metadata[k] for k in keep if k in frame.metadata}
    return frame


def frame_from_rgbd(depth, color=None, intrinsics=None, *, depth_scale=1000.0,
                    depth_trunc=None, labels=None, name=None):
    """An organised frame from a depth image by pinhole back-projection.

    Pixel ``(row v, column u)`` with depth ``d`` becomes the point
    ``z = d / depth_scale``, ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``
    (camera coordinates: ``x`` right, ``y`` down, ``z`` forward; Open3D's
    and PCL's convention).  A depth of 0, NaN or inf, or beyond
    ``depth_trunc``, is a hole.  :meth:`Scene.from_rgbd` is the same
    back-projection (one function), as a scene that keeps the grid.

    Parameters
    ----------
    depth : array-like of shape (height, width)
        Depth image, e.g. ``uint16`` millimetres.
    color : array-like of shape (height, width, 3), default=None
        ``uint8`` or floats in ``[0, 1]``, registered to the depth image.
    intrinsics : array-like
        A 3x3 camera matrix or ``(fx, fy, cx, cy)`` in pixels.
    depth_scale : float, default=1000.0
        Depth units per metre (1000 for millimetres, 1 for metres).
    depth_trunc : float, default=None
        Depths beyond this many metres become holes.
    labels : array-like of shape (height, width), default=None
        Integer labels carried to the frame.
    name : str, default=None

    Returns
    -------
    frame : OrganisedFrame

    Raises
    ------
    ValueError
        For a depth image that is not 2-D, negative depths, images of other
        shapes, or bad intrinsics or scales.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import frame_from_rgbd
    >>> depth = np.full((3, 4), 2000, np.uint16)
    >>> depth[0, 0] = 0
    >>> f = frame_from_rgbd(depth, intrinsics=(500, 500, 1.5, 1.0))
    >>> f.n_valid, f.points[1, 3].tolist()
    (11, [0.006, 0.0, 2.0])
    """
    pts, _ = _back_project(depth, intrinsics, depth_scale, depth_trunc)
    if color is not None and np.shape(color) != pts.shape:
        raise ValueError(f"color must have shape {pts.shape}, got {np.shape(color)}")
    return OrganisedFrame(pts, colors=color, labels=labels, name=name)


# ----------------------------------------------------------------------------
# compiled kernels (plain Python where numba does not import)
# ----------------------------------------------------------------------------
def _moments_kernel(points, valid, window, radius2, out):
    """Per valid pixel: count, mean offset and covariance of its window's points.

    The window is the ``(2 window + 1)^2`` pixels around, of which only the
    valid ones within ``sqrt(radius2)`` metres of the pixel's point count
    (the grid's version of a radius search).  ``out[i, j]`` gets ``(n, mx,
    my, mz, cxx, cxy, cxz, cyy, cyz, czz)``, offsets from the pixel's point.
    """
    height, width = valid.shape
    for i in range(height):
        for j in range(width):
            if not valid[i, j]:
                continue
            px, py, pz = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            n = 0.0
            sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
            for a in range(max(i - window, 0), min(i + window + 1, height)):
                for b in range(max(j - window, 0), min(j + window + 1, width)):
                    if not valid[a, b]:
                        continue
                    dx = points[a, b, 0] - px
                    dy = points[a, b, 1] - py
                    dz = points[a, b, 2] - pz
                    if dx * dx + dy * dy + dz * dz > radius2:
                        continue
                    n += 1.0
                    sx += dx
                    sy += dy
                    sz += dz
                    sxx += dx * dx
                    sxy += dx * dy
                    sxz += dx * dz
                    syy += dy * dy
                    syz += dy * dz
                    szz += dz * dz
            mx, my, mz = sx / n, sy / n, sz / n
            out[i, j, 0] = n
            out[i, j, 1] = mx
            out[i, j, 2] = my
            out[i, j, 3] = mz
            out[i, j, 4] = sxx / n - mx * mx
            out[i, j, 5] = sxy / n - mx * my
            out[i, j, 6] = sxz / n - mx * mz
            out[i, j, 7] = syy / n - my * my
            out[i, j, 8] = syz / n - my * mz
            out[i, j, 9] = szz / n - mz * mz


def _linked(normals, anchors, a0, a1, b0, b1, cos_t, dist):
    """The smoothness and continuity test of two pixels (SceneSegmenter's)."""
    dot = (normals[a0, a1, 0] * normals[b0, b1, 0] + normals[a0, a1, 1] * normals[b0, b1, 1]
           + normals[a0, a1, 2] * normals[b0, b1, 2])
    if dot < cos_t:
        return False
    dx = anchors[b0, b1, 0] - anchors[a0, a1, 0]
    dy = anchors[b0, b1, 1] - anchors[a0, a1, 1]
    dz = anchors[b0, b1, 2] - anchors[a0, a1, 2]
    da = normals[a0, a1, 0] * dx + normals[a0, a1, 1] * dy + normals[a0, a1, 2] * dz
    db = normals[b0, b1, 0] * dx + normals[b0, b1, 1] * dy + normals[b0, b1, 2] * dz
    return abs(da) <= dist and abs(db) <= dist


def _alike(colors, color2, a0, a1, b0, b1):
    """Whether two pixels' colours lie within ``sqrt(color2)`` (always, if negative)."""
    if color2 < 0:
        return True
    c0 = colors[a0, a1, 0] - colors[b0, b1, 0]
    c1 = colors[a0, a1, 1] - colors[b0, b1, 1]
    c2 = colors[a0, a1, 2] - colors[b0, b1, 2]
    return c0 * c0 + c1 * c1 + c2 * c2 <= color2


def _continuous(points, rel, a0, a1, b0, b1):
    """Whether neighbouring pixels' depths differ by at most ``rel`` times the nearer."""
    za, zb = points[a0, a1, 2], points[b0, b1, 2]
    return abs(za - zb) <= rel * min(za, zb)


def _core_kernel(normals, anchors, has, offsets, cos_t, dist, npass, ntot):
    """Per pixel: how many of its stencil neighbours exist, and how many link to it."""
    height, width = has.shape
    for i in range(height):
        for j in range(width):
            if not has[i, j]:
                continue
            for k in range(offsets.shape[0]):
                a, b = i + offsets[k, 0], j + offsets[k, 1]
                if a < 0 or a >= height or b < 0 or b >= width or not has[a, b]:
                    continue
                ntot[i, j] += 1
                if _linked(normals, anchors, i, j, a, b, cos_t, dist):
                    npass[i, j] += 1


def _find(parent, x):
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:  # path compression
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


def _link_kernel(points, normals, anchors, core, colors, color2, rel, offsets, cos_t, dist,
                 parent):
    """Union-find over the linked pairs of neighbouring core pixels (flat ``parent``)."""
    height, width = core.shape
    for i in range(height):
        for j in range(width):
            if not core[i, j]:
                continue
            for k in range(offsets.shape[0]):
                a, b = i + offsets[k, 0], j + offsets[k, 1]
                if a < 0 or a >= height or b < 0 or b >= width or not core[a, b]:
                    continue
                if not (_continuous(points, rel, i, j, a, b)
                        and _linked(normals, anchors, i, j, a, b, cos_t, dist)
                        and _alike(colors, color2, i, j, a, b)):
                    continue
                ra = _find(parent, i * width + j)
                rb = _find(parent, a * width + b)
                if ra != rb:  # the smaller index becomes the root: order-free roots
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
    for x in range(height * width):
        parent[x] = _find(parent, x)


def _plane_gap(points, normals, anchors, i, j, r0, r1):
    """Distance of pixel ``(i, j)``'s point from pixel ``(r0, r1)``'s tangent plane."""
    return abs(normals[r0, r1, 0] * (points[i, j, 0] - anchors[r0, r1, 0])
               + normals[r0, r1, 1] * (points[i, j, 1] - anchors[r0, r1, 1])
               + normals[r0, r1, 2] * (points[i, j, 2] - anchors[r0, r1, 2]))


def _attach_kernel(points, normals, anchors, valid, seg, anchor_of, rel, offsets, dist):
    """Give unsegmented valid pixels the segment of a neighbour, best fit first.

    Seeded region growing (Adams and Bischof 1994): every unsegmented valid
    pixel next to a segmented one is a candidate of that neighbour's segment,
    at the distance of its point from the tangent plane of the neighbour's
    core pixel (``anchor_of``; a pixel that joins inherits it); candidates
    beyond ``dist`` or across a depth step are not.  The candidate of least
    distance joins first (ties: smaller pixel index, then smaller anchor), and
    its own unsegmented neighbours become candidates.  The order is fixed by
    the values alone, so the result does not depend on the scan order.
    Returns the number of pixels that joined.
    """
    height, width = valid.shape
    heap = [(0.0, np.int64(0), np.int64(0))]
    heap.pop()
    for i in range(height):
        for j in range(width):
            if seg[i, j] < 0:
                continue
            r = anchor_of[i * width + j]
            for k in range(offsets.shape[0]):
                a, b = i + offsets[k, 0], j + offsets[k, 1]
                if (a < 0 or a >= height or b < 0 or b >= width or not valid[a, b]
                        or seg[a, b] >= 0 or not _continuous(points, rel, a, b, i, j)):
                    continue
                e = _plane_gap(points, normals, anchors, a, b, r // width, r % width)
                if e <= dist:
                    heapq.heappush(heap, (e, np.int64(a * width + b), np.int64(r)))
    joined = 0
    while len(heap) > 0:
        e, q, r = heapq.heappop(heap)
        i, j = q // width, q % width
        if seg[i, j] >= 0:
            continue
        seg[i, j] = seg[r // width, r % width]
        anchor_of[q] = r
        joined += 1
        for k in range(offsets.shape[0]):
            a, b = i + offsets[k, 0], j + offsets[k, 1]
            if (a < 0 or a >= height or b < 0 or b >= width or not valid[a, b]
                    or seg[a, b] >= 0 or not _continuous(points, rel, a, b, i, j)):
                continue
            e2 = _plane_gap(points, normals, anchors, a, b, r // width, r % width)
            if e2 <= dist:
                heapq.heappush(heap, (e2, np.int64(a * width + b), r))
    return joined


_KERNEL_NAMES = ("_moments_kernel", "_linked", "_alike", "_continuous", "_core_kernel",
                 "_find", "_link_kernel", "_plane_gap", "_attach_kernel")
_loaded = False
_lock = threading.Lock()


def _load():
    """Make every kernel of the module a numba function (compiled on first call, cached
    on disk), all at once so that kernels calling kernels see numba functions; where
    numba does not import, the Python functions stay (same results, much slower)."""
    global _loaded
    if _loaded:
        return
    with _lock:
        if not _loaded:
            compile_kernels(globals(), _KERNEL_NAMES)
            _loaded = True


# ----------------------------------------------------------------------------
# normals and segments on the grid
# ----------------------------------------------------------------------------
def _grid_points(frame, name="frame"):
    """The ``(height, width, 3)`` points (float64, C order) of a frame or an array."""
    if isinstance(frame, OrganisedFrame):
        return frame.points
    pts = numeric_float_array(name, frame)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise ValueError(f"{name} must be an OrganisedFrame or points of shape (height, "
                         f"width, 3), got shape {pts.shape}")
    pts = np.ascontiguousarray(pts)
    hole = ~np.isfinite(pts).all(axis=2)
    if hole.any():
        pts = pts.copy()
        pts[hole] = np.nan
    return pts


def _check_positive(name, value, integer=False, low=0, closed=False):
    kind = Integral if integer else Real
    bad = (isinstance(value, bool) or not isinstance(value, kind)
           or not np.isfinite(value) or (value < low if closed else value <= low))
    if bad:
        what = "an integer" if integer else "a number"
        raise ValueError(f"{name} must be {what} {'>=' if closed else '>'} {low}, "
                         f"got {value!r}")
    return int(value) if integer else float(value)


def _smallest_eigenvector(a00, a01, a02, a11, a12, a22):
    """Unit eigenvector of the smallest eigenvalue of symmetric 3x3 matrices.

    Closed form (trigonometric eigenvalues, then the largest cross product
    of two rows of ``A - lambda I``), about twice as fast as batched
    :func:`numpy.linalg.eigh`.  Arguments are the six distinct entries, each
    of shape ``(n,)``; a matrix without a unique smallest direction gets
    some unit vector orthogonal to its larger eigenvectors (or ``+z``).
    The grid normals and :func:`~sklearn_scenecrf.pointcloud.estimate_up`'s
    cloud normals use it (here, below the segmenter, which imports these).
    """
    q = (a00 + a11 + a22) / 3
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6
    p = np.sqrt(p2)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))
    r = det / (2 * np.where(p > 0, p * p2, 1.0))
    lam = q + 2 * p * np.cos(np.arccos(np.clip(r, -1, 1)) / 3 + 2 * np.pi / 3)
    m00, m11, m22 = a00 - lam, a11 - lam, a22 - lam
    cross = np.stack([  # (candidate, coordinate, matrix)
        np.stack([a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01]),
        np.stack([a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02]),
        np.stack([m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02]),
    ])
    sq = np.einsum("cin,cin->cn", cross, cross)
    best = np.argmax(sq, axis=0)
    cols = np.arange(len(best))
    v = cross[best, :, cols]
    length = np.sqrt(sq[best, cols])
    good = length > 0
    v[good] /= length[good, None]
    v[~good] = (0.0, 0.0, 1.0)
    return v


def _grid_geometry(points, window, radius, viewpoint):
    """Normals (towards ``viewpoint``), anchors and the mask of pixels that have them.

    A pixel's normal is the smallest principal direction of its window's points
    (:func:`_moments_kernel`), its anchor their centroid, the point its tangent
    plane passes through.  Pixels with fewer than 3 points in the window get none.
    """
    _load()
    valid = ~np.isnan(points[..., 0])
    mom = np.zeros(points.shape[:2] + (10,))
    _moments_kernel(points, valid, np.int64(window), float(radius) ** 2, mom)
    has = valid & (mom[..., 0] >= 3)
    c = mom[has]
    nrm = _smallest_eigenvector(c[:, 4], c[:, 5], c[:, 6], c[:, 7], c[:, 8], c[:, 9])
    p = points[has]
    flip = np.einsum("ij,ij->i", nrm, viewpoint - p) < 0
    nrm[flip] *= -1
    normals = np.full(points.shape, np.nan)
    normals[has] = nrm
    anchors = np.full(points.shape, np.nan)
    anchors[has] = p + c[:, 1:4]
    return normals, anchors, has, valid


def _viewpoint(viewpoint):
    v = numeric_float_array("viewpoint", viewpoint)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"viewpoint must be 3 finite coordinates, got {viewpoint!r}")
    return v


def organised_normals(frame, *, window=4, radius=0.02, viewpoint=(0.0, 0.0, 0.0)):
    """Surface normals of an organised frame from pixel windows.

    A pixel's normal is the direction of least spread (PCA) of the valid
    points in the ``(2 window + 1) x (2 window + 1)`` pixels around it that
    lie within ``radius`` metres of its own point, so that a window across a
    depth step takes only the pixel's own surface; it points towards
    ``viewpoint`` (the camera).  On a plane the normals are the plane's
    normal exactly (up to rounding).

    Parameters
    ----------
    frame : OrganisedFrame or array-like of shape (height, width, 3)
        NaN (or any non-finite coordinate) marks a hole.
    window : int, default=4
        Half-width in pixels of the window (9 x 9 pixels by default).
    radius : float, default=0.02
        Largest distance in metres of a window's point from the pixel's.
    viewpoint : array-like of shape (3,), default=(0, 0, 0)
        The sensor's position (the origin in camera coordinates).

    Returns
    -------
    normals : ndarray of shape (height, width, 3)
        Unit normals; NaN at holes and at pixels with fewer than 3 points in
        their window.

    Raises
    ------
    ValueError
        For points of another shape or parameters out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import organised_normals
    >>> v, u = np.indices((20, 20)) * 0.002
    >>> plane = np.stack([u, v, 1.0 + 0.5 * u], axis=2)  # z rises along x
    >>> n = organised_normals(plane)
    >>> (np.round(n[10, 10], 4) + 0.0).tolist()  # + 0.0: no "-0.0"
    [0.4472, 0.0, -0.8944]
    """
    points = _grid_points(frame)
    window = _check_positive("window", window, integer=True)
    radius = _check_positive("radius", radius)
    return _grid_geometry(points, window, radius, _viewpoint(viewpoint))[0]


def _stencil(steps):
    """The 8 directions at each of ``steps`` pixels: the core test's neighbours."""
    return np.array([(dy * s, dx * s) for s in steps for dy, dx in _NEIGHBOURS8], np.int64)


def _by_size(seg, min_size):
    """Segments renumbered 0.. by decreasing size (ties: first pixel), small ones -1."""
    flat = seg.reshape(-1)
    inside = flat >= 0
    out = np.full(flat.shape, -1, np.int64)
    if not inside.any():
        return out.reshape(seg.shape)
    ids, first, inverse, counts = np.unique(flat[inside], return_index=True,
                                            return_inverse=True, return_counts=True)
    order = np.lexsort((first, -counts))
    order = order[counts[order] >= min_size]
    rank = np.full(len(ids), -1, np.int64)
    rank[order] = np.arange(len(order))
    out[inside] = rank[inverse.reshape(-1)]
    return out.reshape(seg.shape)


def segment_organised(frame, *, window=4, radius=0.02, angle_threshold=20.0,
                      distance_threshold=0.01, depth_threshold=0.02, core_steps=(2, 4),
                      core_fraction=0.8,
                      color_threshold=None, min_size=100, connectivity=8,
                      viewpoint=(0.0, 0.0, 0.0), colors=None, return_normals=False):
    """Over-segment an organised frame into smooth, continuous surfaces on its grid.

    :class:`SceneSegmenter`'s criterion with pixel neighbourhoods instead of
    a radius search:

    1. Normals and anchors (window centroids) from the pixel windows
       (:func:`organised_normals`: ``window``, ``radius``).
    2. Two pixels are *linked* when their normals differ by less than
       ``angle_threshold`` and each one's anchor lies within
       ``distance_threshold`` of the other's tangent plane (smoothness and
       continuity; a depth step fails the plane test).
    3. A pixel is *core* when at least ``core_fraction`` of its valid
       neighbours ``core_steps`` pixels away in the 8 directions are linked
       to it: pixels on creases, at depth steps and on clutter are not.
    4. Segments are the connected components of the links between
       neighbouring core pixels (``connectivity`` 4 or 8; optionally only
       between pixels whose colours differ by at most ``color_threshold``),
       by union-find.  Components smaller than ``min_size`` pixels are
       dissolved.
    5. Every other valid pixel joins a neighbouring segment by seeded region
       growing (Adams and Bischof 1994): candidates are ranked by the
       distance of the pixel's point from the tangent plane of the core
       pixel the neighbour descends from, the best fit joins first, and
       candidates beyond ``distance_threshold`` or across a depth step do
       not join; pixels that reach no segment stay out (``-1``).

    Two neighbouring pixels are never linked or attached across a depth
    step: depths (``z``) differing by more than ``depth_threshold`` times
    the nearer one (PCL's organised segmentation uses the same relative
    test).

    Segments are numbered ``0..S-1`` by decreasing size (ties: first pixel
    in row-major order).  The result is deterministic: it does not depend on
    the scan order of any step.

    Parameters
    ----------
    frame : OrganisedFrame or array-like of shape (height, width, 3)
        Points in camera coordinates; non-finite coordinates mark holes.
    window : int, default=4
        Half-width in pixels of the normal windows (9 x 9 pixels).
    radius : float, default=0.02
        Largest distance in metres of a window's point from its pixel's.
    angle_threshold : float, default=20
        Largest angle in degrees between the normals of linked pixels.
    distance_threshold : float, default=0.01
        Largest distance in metres of a pixel's anchor from a linked
        pixel's tangent plane, and of an attached pixel from its core
        pixel's plane.  Keep it at two or more times the depth noise.
    depth_threshold : float or None, default=0.02
        Largest relative depth step between neighbouring pixels that are
        linked or attached.  It needs camera coordinates (``z`` > 0 at every
        valid pixel); ``None`` turns the test off.
    core_steps : sequence of int, default=(2, 4)
        Distances in pixels of the neighbours of the core test.
    core_fraction : float, default=0.8
        Share of those neighbours that must be linked to a core pixel.
    color_threshold : float, default=None
        If set, neighbouring core pixels whose RGB colours (in ``[0, 1]``)
        lie farther apart than this Euclidean distance are not linked.
    min_size : int, default=100
        Fewest pixels of a segment: connected components of core pixels
        smaller than this are dissolved before the attachment (their pixels
        may join other segments), so every segment has at least as many.
    connectivity : {4, 8}, default=8
        The pixel neighbourhood of the region growing and the attachment.
    viewpoint : array-like of shape (3,), default=(0, 0, 0)
        The sensor's position, towards which normals point.
    colors : array-like of shape (height, width, 3), default=None
        The colours when ``frame`` is an array (a frame brings its own).
    return_normals : bool, default=False
        Also return the normals the segmentation used.

    Returns
    -------
    segments : ndarray of shape (height, width)
        ``int64`` segment ids, ``-1`` at holes and at pixels in no segment.
    normals : ndarray of shape (height, width, 3)
        With ``return_normals=True``: :func:`organised_normals` with the
        same ``window``, ``radius`` and ``viewpoint`` (unit, towards the
        viewpoint; NaN at holes and at pixels with fewer than 3 points in
        their window).

    Raises
    ------
    ValueError
        For points of another shape, parameters out of range, a
        ``color_threshold`` without colours, or valid pixels with ``z <= 0``
        while ``depth_threshold`` is set.

    See Also
    --------
    SceneSegmenter : The same criterion for unorganised clouds.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import frame_from_rgbd, segment_organised
    >>> depth = np.full((60, 80), 1000.0)
    >>> depth[:, 40:] = 1200.0  # a 20 cm step: two surfaces
    >>> f = frame_from_rgbd(depth, intrinsics=(525, 525, 39.5, 29.5))
    >>> seg = segment_organised(f)
    >>> sorted(np.unique(seg).tolist())
    [0, 1]
    """
    points = _grid_points(frame)
    window = _check_positive("window", window, integer=True)
    radius = _check_positive("radius", radius)
    angle = _check_positive("angle_threshold", angle_threshold)
    if angle > 90:
        raise ValueError(f"angle_threshold must lie in (0, 90] degrees, got {angle_threshold!r}")
    dist = _check_positive("distance_threshold", distance_threshold)
    rel = (np.inf if depth_threshold is None
           else _check_positive("depth_threshold", depth_threshold))
    steps = tuple(core_steps) if np.iterable(core_steps) else (core_steps,)
    if not steps:
        raise ValueError("core_steps must hold at least one distance in pixels")
    steps = tuple(_check_positive("core_steps", s, integer=True) for s in steps)
    fraction = _check_positive("core_fraction", core_fraction)
    if fraction > 1:
        raise ValueError(f"core_fraction must lie in (0, 1], got {core_fraction!r}")
    min_size = _check_positive("min_size", min_size, integer=True, low=1, closed=True)
    if connectivity not in (4, 8) or isinstance(connectivity, bool):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")
    view = _viewpoint(viewpoint)
    if not isinstance(return_normals, (bool, np.bool_)):
        raise TypeError(f"return_normals must be True or False, got {return_normals!r}")
    if isinstance(frame, OrganisedFrame):
        if colors is not None:
            raise ValueError("colors are given with an array frame; an OrganisedFrame "
                             "brings its own")
        colors = frame.colors
    elif colors is not None:
        colors = OrganisedFrame(points, colors=colors).colors
    if color_threshold is not None:
        color_threshold = _check_positive("color_threshold", color_threshold)
        if colors is None:
            raise ValueError("color_threshold is set but the frame has no colours")
    height, width = points.shape[:2]
    if depth_threshold is not None and np.any(points[..., 2] <= 0):
        raise ValueError(f"{int(np.sum(points[..., 2] <= 0))} valid pixels have z <= 0: "
                         "depth_threshold needs camera coordinates (z forward); pass "
                         "depth_threshold=None for a frame in other coordinates")

    normals, anchors, has, valid = _grid_geometry(points, window, radius, view)
    cos_t = float(np.cos(np.deg2rad(angle)))
    npass = np.zeros((height, width), np.int64)
    ntot = np.zeros((height, width), np.int64)
    col = (np.zeros((1, 1, 3)) if color_threshold is None
           else np.ascontiguousarray(colors, dtype=float))
    color2 = -1.0 if color_threshold is None else color_threshold ** 2
    _core_kernel(normals, anchors, has, _stencil(steps), cos_t, dist, npass, ntot)
    core = has & (ntot > 0) & (npass >= fraction * ntot)

    forward = _FORWARD if connectivity == 8 else _FORWARD[[0, 2]]
    parent = np.arange(height * width, dtype=np.int64)
    _link_kernel(points, normals, anchors, core, col, color2, rel, forward, cos_t, dist, parent)
    seg = _by_size(np.where(core, parent.reshape(height, width), -1), min_size)

    anchor_of = np.where(seg.reshape(-1) >= 0, np.arange(height * width), -1)
    neighbours = _NEIGHBOURS8 if connectivity == 8 else _NEIGHBOURS4
    _attach_kernel(points, normals, anchors, valid, seg, anchor_of, rel, neighbours, dist)
    seg = _by_size(seg, 1)
    return (seg, normals) if return_normals else seg
