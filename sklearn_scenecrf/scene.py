"""The point-cloud scene: a picklable, numpy-backed record of one RGB-D scan.

Open3D objects do not pickle, so a :class:`Scene` holds plain arrays and
converts to and from Open3D with :meth:`Scene.from_open3d` and
:meth:`Scene.to_open3d`.
"""

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Scene", "NO_COLOR", "check_scenes"]

#: Colour given to every point of a scan without colour (mid grey), so the
#: colour features of such a scan are constants (documented in NodeFeaturizer).
NO_COLOR = 0.5
_PER_POINT = ("points", "colors", "normals", "camera_index", "pixels", "segments", "labels")


def _array(name, value, dtype, shape_tail, n=None, finite=True):
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}") from None
    if arr.ndim != 1 + len(shape_tail) or any(
            t is not None and s != t for s, t in zip(arr.shape[1:], shape_tail)):
        want = ", ".join(["n"] + [str(t) if t is not None else "?" for t in shape_tail])
        raise ValueError(f"{name} must have shape ({want}), got {arr.shape}")
    if n is not None and len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} rows but the scene has {n} points")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.sum(~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1)))
        raise ValueError(f"{name} holds NaN or inf in {bad} rows; drop those points first "
                         "(read_scene(..., remove_nonfinite=True) does)")
    return arr


@dataclass
class Scene:
    """One scanned scene: a coloured point cloud with its capture and labels.

    All arrays are numpy; the scene pickles and can be one sample of ``X``.

    Parameters
    ----------
    points : array-like of shape (n_points, 3)
        Coordinates in metres in a gravity-aligned frame (z up).
    colors : array-like of shape (n_points, 3), default=None
        RGB in [0, 1].  ``None`` for a scan without colour; the colour
        features then take the constant :data:`NO_COLOR`.
    normals : array-like of shape (n_points, 3), default=None
        Unit normals (estimated by the segmenter when absent).
    camera_index : array-like of shape (n_points,), int, default=None
        View that captured each point (index into ``cameras``).
    cameras : array-like of shape (n_views, 4, 4), default=None
        Camera-to-world poses; the translation is the view origin.  Camera
        axes follow the pinhole convention: x right, y down, z forward.
    intrinsics : array-like of shape (3, 3), default=None
        Pinhole matrix shared by every view (pixels of ``images``).
    pixels : array-like of shape (n_points, 2), int, default=None
        ``(u, v)`` = (column, row) of each point in its view's image.
    images : array-like of shape (n_views, height, width, 3), default=None
        RGB image of every view, floats in [0, 1] or uint8.
    segments : array-like of shape (n_points,), int, default=None
        Segment of each point, -1 for points in no segment.
    labels : array-like of shape (n_points,), default=None
        Class of each point (ints or strings); ``""`` or -1 for unlabelled.
    name : str, default=None
        Name of the scan (e.g. its file name), used in messages and as the
        graph's ``scene_id``.
    metadata : dict, default={}
        Free-form extras; :func:`~sklearn_scenecrf.read_scene` puts the
        file's path, format and class names here.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> s = Scene(np.random.default_rng(0).random((100, 3)))
    >>> s.n_points, s.has_colors
    (100, False)
    """

    points: np.ndarray
    colors: np.ndarray = None
    normals: np.ndarray = None
    camera_index: np.ndarray = None
    cameras: np.ndarray = None
    intrinsics: np.ndarray = None
    pixels: np.ndarray = None
    images: np.ndarray = None
    segments: np.ndarray = None
    labels: np.ndarray = None
    name: str = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.points is None:
            raise ValueError("points is required")
        self.points = _array("points", self.points, float, (3,))
        n = len(self.points)
        if n == 0:
            raise ValueError("the scene has no points")
        self.colors = _array("colors", self.colors, float, (3,), n)
        if self.colors is not None and (self.colors.min() < 0 or self.colors.max() > 1):
            if self.colors.min() >= 0 and self.colors.max() <= 255:
                raise ValueError("colors must lie in [0, 1]; divide 0-255 colours by 255")
            raise ValueError("colors must lie in [0, 1]")
        self.normals = _array("normals", self.normals, float, (3,), n)
        self.cameras = _array("cameras", self.cameras, float, (4, 4))
        if self.intrinsics is not None:
            self.intrinsics = np.asarray(self.intrinsics, dtype=float)
            if self.intrinsics.shape != (3, 3):
                raise ValueError(f"intrinsics must have shape (3, 3), got {self.intrinsics.shape}")
        self.camera_index = _int_array("camera_index", self.camera_index, n)
        if self.camera_index is not None:
            n_views = len(self.cameras) if self.cameras is not None else None
            if self.camera_index.min() < -1 or (
                    n_views is not None and self.camera_index.max() >= n_views):
                raise ValueError(f"camera_index must lie in -1..{(n_views or 0) - 1}")
        self.pixels = _int_array("pixels", self.pixels, n, (2,))
        if self.images is not None:
            self.images = np.asarray(self.images)
            if self.images.ndim != 4 or self.images.shape[-1] != 3:
                raise ValueError(f"images must have shape (n_views, height, width, 3), "
                                 f"got {self.images.shape}")
            if self.cameras is not None and len(self.images) != len(self.cameras):
                raise ValueError(f"{len(self.images)} images for {len(self.cameras)} cameras")
            if self.images.dtype == np.uint8:
                self.images = self.images.astype(np.float32) / 255.0
        if self.pixels is not None and (self.camera_index is None or self.images is None):
            raise ValueError("pixels need camera_index and images")
        self.segments = _int_array("segments", self.segments, n)
        if self.segments is not None and self.segments.min() < -1:
            raise ValueError("segments must be >= -1 (-1: in no segment)")
        if self.labels is not None:
            self.labels = np.asarray(self.labels)
            if self.labels.ndim != 1 or len(self.labels) != n:
                raise ValueError(f"labels must have shape ({n},), got {self.labels.shape}")
            if self.labels.dtype.kind == "O":
                self.labels = self.labels.astype(str)
            if self.labels.dtype.kind == "f":
                if not np.all(self.labels == np.round(self.labels)):
                    raise ValueError("labels must be ints or strings")
                self.labels = self.labels.astype(int)
        if self.metadata is None:
            self.metadata = {}

    # -- conveniences ----------------------------------------------------------
    @property
    def n_points(self):
        return len(self.points)

    @property
    def has_colors(self):
        return self.colors is not None

    @property
    def labelled(self):
        """Boolean mask of points with a label."""
        if self.labels is None:
            return np.zeros(self.n_points, bool)
        return self.labels != ("" if self.labels.dtype.kind in "US" else -1)

    def replace(self, **changes):
        """A copy with some fields replaced (arrays are shared, not copied)."""
        return replace(self, **changes)

    def subset(self, mask):
        """The scene restricted to the points where ``mask`` is True."""
        mask = np.asarray(mask)
        return replace(self, **{k: getattr(self, k)[mask] for k in _PER_POINT
                                if getattr(self, k) is not None})

    @property
    def colors_or_default(self):
        if self.colors is not None:
            return self.colors
        return np.full((self.n_points, 3), NO_COLOR)

    # -- Open3D ------------------------------------------------------------------
    @classmethod
    def from_open3d(cls, cloud, **kwargs):
        """A scene from an ``open3d.geometry.PointCloud`` (or tensor PointCloud).

        Extra per-point fields (camera index, segments, labels) and the
        capture go in ``kwargs``; the tensor API's extra attributes
        ``camera_index``, ``segments`` and ``labels`` are read when present.
        """
        import open3d as o3d

        if isinstance(cloud, o3d.t.geometry.PointCloud):
            attrs = {}
            for key in ("colors", "normals", "camera_index", "segments", "labels"):
                if key in cloud.point:
                    v = cloud.point[key].numpy()
                    attrs[key] = v.reshape(len(v)) if key in (
                        "camera_index", "segments", "labels") else v
            attrs.update(kwargs)
            return cls(cloud.point.positions.numpy().astype(float), **attrs)
        if not isinstance(cloud, o3d.geometry.PointCloud):
            raise TypeError(f"expected an open3d PointCloud, got {type(cloud).__name__}")
        attrs = {"colors": np.asarray(cloud.colors) if cloud.has_colors() else None,
                 "normals": np.asarray(cloud.normals) if cloud.has_normals() else None}
        attrs.update(kwargs)
        return cls(np.asarray(cloud.points).copy(), **attrs)

    def to_open3d(self, colors=None):
        """An ``open3d.geometry.PointCloud`` (points, colours, normals).

        ``colors`` overrides the scene's colours, e.g. colours by class.
        """
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        c = self.colors if colors is None else np.asarray(colors, dtype=float)
        if c is not None:
            cloud.colors = o3d.utility.Vector3dVector(c)
        if self.normals is not None:
            cloud.normals = o3d.utility.Vector3dVector(self.normals)
        return cloud


def _int_array(name, value, n, tail=()):
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must hold integers")
    elif arr.dtype.kind not in "iub":
        raise TypeError(f"{name} must be an integer array, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if arr.shape != (n, *tail):
        raise ValueError(f"{name} must have shape {(n, *tail)}, got {arr.shape}")
    return arr


def check_scenes(X, name="X"):
    """Validate a list of Scene and return it as a list.

    Parameters
    ----------
    X : list or tuple of Scene
    name : str, default="X"
        Name of the argument in error messages.

    Returns
    -------
    scenes : list of Scene

    Raises
    ------
    TypeError
        If ``X`` is a single Scene or holds something else.
    ValueError
        If ``X`` is empty.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.scene import Scene, check_scenes
    >>> len(check_scenes((Scene(np.zeros((1, 3))),)))
    1
    """
    if isinstance(X, Scene):
        raise TypeError(f"{name} must be a list of Scene, got a single Scene; wrap it: [scene]")
    if not isinstance(X, (list, tuple)):
        raise TypeError(f"{name} must be a list of Scene, got {type(X).__name__}")
    for k, s in enumerate(X):
        if not isinstance(s, Scene):
            raise TypeError(f"{name}[{k}] is a {type(s).__name__}, not a Scene")
    if not X:
        raise ValueError(f"{name} is empty: need at least one Scene")
    return list(X)
