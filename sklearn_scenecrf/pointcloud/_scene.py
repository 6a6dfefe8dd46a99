"""The point-cloud scene: a picklable, numpy-backed record of one RGB-D scan.

Open3D objects do not pickle, so a :class:`Scene` holds plain arrays and
converts to and from Open3D with :meth:`Scene.from_open3d` and
:meth:`Scene.to_open3d`.
"""

import dataclasses
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Scene", "NO_COLOR", "check_scenes"]

#: Colour given to every point of a scan without colour (mid grey), so the
#: colour features of such a scan are constants (documented in NodeFeaturizer).
NO_COLOR = 0.5
_EMPTY_OPEN3D = ("the Open3D cloud has no points (Open3D's readers return an empty cloud "
                 "for a file they cannot read; read_scene(path) says what is wrong)")
_PER_POINT = ("points", "colors", "normals", "camera_index", "pixels", "segments", "labels")


def _numeric(name, value, dtype=float):
    """``value`` as a numeric array of ``dtype``; a TypeError naming ``name`` otherwise.

    Strings, booleans and complex numbers are refused rather than cast (numpy
    would parse ``"1.5"``, turn ``True`` into 1 and drop imaginary parts).
    """
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise TypeError(f"{name} must be a numeric array: {exc}") from None
    if arr.dtype.kind == "O":
        try:
            arr = arr.astype(dtype)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a numeric array, got {type(value).__name__} "
                            "holding non-numbers") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    return arr.astype(dtype, copy=False)


def _array(name, value, dtype, shape_tail, n=None, finite=True):
    if value is None:
        return None
    arr = _numeric(name, value, dtype)
    if arr.ndim != 1 + len(shape_tail) or any(
            t is not None and s != t for s, t in zip(arr.shape[1:], shape_tail)):
        want = ", ".join(["n"] + [str(t) if t is not None else "?" for t in shape_tail])
        raise ValueError(f"{name} must have shape ({want}), got {arr.shape}")
    if n is not None and len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} rows but the scene has {n} points")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.sum(~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1)))
        raise ValueError(f"{name} holds NaN or inf in {bad} rows; drop those points first "
                         "(Scene.drop_nonfinite(...) or read_scene(..., "
                         "remove_nonfinite=True) does)")
    return arr


@dataclass
class Scene:
    """One scanned scene: a coloured point cloud with its capture and labels.

    All arrays are numpy; the scene pickles and can be one sample of ``X``.
    Every field is checked when the scene is made: a wrong type raises a
    TypeError, a wrong shape, range or a NaN/inf value a ValueError, each
    naming the field.  Non-finite points are refused, never propagated; drop
    them explicitly with :meth:`Scene.drop_nonfinite` (or
    ``read_scene(..., remove_nonfinite=True)``).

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
        View that captured each point (index into ``cameras`` and
        ``images``), -1 for none.
    cameras : array-like of shape (n_views, 4, 4), default=None
        Camera-to-world poses; the translation is the view origin.  Camera
        axes follow the pinhole convention: x right, y down, z forward.
    intrinsics : array-like of shape (3, 3), default=None
        Pinhole matrix shared by every view (pixels of ``images``).
    pixels : array-like of shape (n_points, 2), int, default=None
        ``(u, v)`` = (column, row) of each point in its view's image; must
        lie inside the image for points with ``camera_index >= 0``.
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

    See Also
    --------
    Scene.drop_nonfinite : Make a scene from arrays with NaN or inf.
    Scene.validate : Check the fields again after in-place changes.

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
            raise ValueError("points is empty: the scene has no points")
        self.colors = _array("colors", self.colors, float, (3,), n)
        if self.colors is not None and (self.colors.min() < 0 or self.colors.max() > 1):
            if self.colors.min() >= 0 and self.colors.max() <= 255:
                raise ValueError("colors must lie in [0, 1]; divide 0-255 colours by 255")
            raise ValueError("colors must lie in [0, 1]")
        self.normals = _array("normals", self.normals, float, (3,), n)
        self.cameras = _array("cameras", self.cameras, float, (4, 4))
        if self.intrinsics is not None:
            self.intrinsics = _numeric("intrinsics", self.intrinsics)
            if self.intrinsics.shape != (3, 3):
                raise ValueError(f"intrinsics must have shape (3, 3), got {self.intrinsics.shape}")
            if not np.all(np.isfinite(self.intrinsics)):
                raise ValueError("intrinsics holds NaN or inf")
        if self.images is not None:
            self.images = self._check_images(self.images)
        n_views = (len(self.cameras) if self.cameras is not None else
                   len(self.images) if self.images is not None else None)
        self.camera_index = _int_array("camera_index", self.camera_index, n)
        if self.camera_index is not None:
            if self.camera_index.min() < -1 or (
                    n_views is not None and self.camera_index.max() >= n_views):
                raise ValueError(f"camera_index must lie in -1..{(n_views or 0) - 1} "
                                 f"(-1: no view), got {self.camera_index.min()}.."
                                 f"{self.camera_index.max()}")
        self.pixels = _int_array("pixels", self.pixels, n, (2,))
        if self.pixels is not None:
            if self.camera_index is None or self.images is None:
                raise ValueError("pixels need camera_index and images")
            # HOG features look the pixels up in the images: an outside pixel
            # would be clipped to the border silently.
            seen = self.camera_index >= 0
            u, v = self.pixels[seen, 0], self.pixels[seen, 1]
            H, W = self.images.shape[1:3]
            if u.size and (u.min() < 0 or v.min() < 0 or u.max() >= W or v.max() >= H):
                raise ValueError(f"pixels (u, v) must lie inside the {W}x{H} images for the "
                                 f"points seen by a camera, got u in {u.min()}..{u.max()}, "
                                 f"v in {v.min()}..{v.max()}")
        self.segments = _int_array("segments", self.segments, n)
        if self.segments is not None and self.segments.min() < -1:
            raise ValueError(f"segments must be >= -1 (-1: in no segment), got "
                             f"{self.segments.min()}")
        if self.labels is not None:
            self.labels = self._check_labels(self.labels, n)
        if self.name is not None and not isinstance(self.name, str):
            raise TypeError(f"name must be a str or None, got {type(self.name).__name__}")
        if self.metadata is None:
            self.metadata = {}
        if not isinstance(self.metadata, dict):
            raise TypeError(f"metadata must be a dict, got {type(self.metadata).__name__}")

    def _check_images(self, images):
        try:
            images = np.asarray(images)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"images must be a numeric array: {exc}") from None
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"images must have shape (n_views, height, width, 3), "
                             f"got {images.shape}")
        if images.dtype == np.uint8:
            return images.astype(np.float32) / 255.0
        if images.dtype.kind != "f":
            raise TypeError(f"images must be floats in [0, 1] or uint8, got dtype {images.dtype}")
        if not np.all(np.isfinite(images)):
            raise ValueError("images holds NaN or inf")
        if images.size and (images.min() < 0 or images.max() > 1):
            raise ValueError("images must lie in [0, 1] (floats) or be uint8")
        if self.cameras is not None and len(images) != len(self.cameras):
            raise ValueError(f"{len(images)} images for {len(self.cameras)} cameras")
        return images

    @staticmethod
    def _check_labels(labels, n):
        try:
            labels = np.asarray(labels)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"labels must be a 1-D array of ints or strings: {exc}") from None
        if labels.ndim != 1 or len(labels) != n:
            raise ValueError(f"labels must have shape ({n},), got {labels.shape}")
        if labels.dtype.kind == "O":
            labels = labels.astype(str)
        if labels.dtype.kind == "f":
            if not np.all(labels == np.round(labels)):  # NaN fails too
                raise ValueError("labels must be ints or strings (float labels must be "
                                 "whole numbers, not NaN)")
            labels = labels.astype(int)
        if labels.dtype.kind == "b" or labels.dtype.kind not in "iuUS":
            raise TypeError(f"labels must be ints or strings, got dtype {labels.dtype}")
        return labels

    def validate(self):
        """Check every field again, e.g. after changing an array in place.

        The fields are checked when the scene is made; :func:`check_scenes`
        (so every transformer) calls this too, so that a NaN written into
        ``points`` later is not silently propagated.

        Returns
        -------
        self : Scene

        Raises
        ------
        ValueError, TypeError
            Naming the field and the problem.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.zeros((2, 3)))
        >>> s.points[0, 0] = np.nan
        >>> s.validate()
        Traceback (most recent call last):
        ...
        ValueError: points holds NaN or inf in 1 rows; ...
        """
        self.__post_init__()
        return self

    @classmethod
    def drop_nonfinite(cls, points, **fields):
        """A scene from arrays with NaN or inf, dropping the points that hold them.

        The explicit way to accept a sensor's holes: ``Scene(...)`` itself
        refuses non-finite values.  A point is dropped when any of its
        per-point fields (``points``, ``colors``, ``normals``, and
        ``camera_index``, ``pixels``, ``segments``, ``labels`` when given as
        floats) holds NaN or inf; every per-point field, and the per-point
        arrays ``metadata["distance"]`` and ``metadata["extra_fields"]``, are
        cut consistently (as :func:`~sklearn_scenecrf.read_scene` with
        ``remove_nonfinite=True`` does).

        Parameters
        ----------
        points : array-like of shape (n_points, 3)
        **fields
            Any other :class:`Scene` field.  The capture (``cameras``,
            ``intrinsics``, ``images``) must still be finite.

        Returns
        -------
        scene : Scene
            ``metadata["n_removed_nonfinite"]`` holds the number of points
            dropped.

        Raises
        ------
        ValueError
            If every point holds NaN or inf, or a per-point field has another
            length than ``points``.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> pts = np.array([[0.0, 0, 0], [np.nan, 0, 0], [1, 1, 1]])
        >>> s = Scene.drop_nonfinite(pts, labels=["a", "b", "c"])
        >>> s.labels.tolist(), s.metadata["n_removed_nonfinite"]
        (['a', 'c'], 1)
        """
        unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise TypeError(f"unknown Scene fields {sorted(unknown)}")
        if points is None:
            raise ValueError("points is required")
        arrays = {"points": _array("points", points, float, (3,), finite=False)}
        n = len(arrays["points"])
        if n == 0:
            raise ValueError("points is empty: the scene has no points")
        for key in _PER_POINT[1:]:
            if fields.get(key) is not None:
                v = np.asarray(fields.pop(key))
                if v.ndim == 0 or len(v) != n:
                    raise ValueError(f"{key} has shape {v.shape} but points has {n} rows")
                arrays[key] = v
        bad = np.zeros(n, bool)
        for v in arrays.values():
            if v.dtype.kind in "fc":
                bad |= ~np.isfinite(v.reshape(n, -1)).all(axis=1)
        if n and bad.all():
            raise ValueError(f"points: all {n} points hold NaN or inf: no finite points")
        keep = ~bad
        metadata = _subset_metadata(dict(fields.pop("metadata", None) or {}), keep, n)
        metadata["n_removed_nonfinite"] = int(bad.sum())
        return cls(**{k: v[keep] for k, v in arrays.items()}, metadata=metadata, **fields)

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
        """The scene restricted to the points where ``mask`` is True.

        Every per-point field is cut, and so are the per-point arrays
        ``metadata["distance"]`` and ``metadata["extra_fields"]``.

        Parameters
        ----------
        mask : array-like of shape (n_points,), bool
            Or integer indices of the points to keep.

        Returns
        -------
        scene : Scene
        """
        mask = np.asarray(mask)
        if mask.dtype == bool and mask.shape != (self.n_points,):
            raise ValueError(f"mask must have shape ({self.n_points},), got {mask.shape}")
        if mask.dtype != bool and (mask.dtype.kind not in "iu" or mask.ndim != 1):
            raise TypeError(f"mask must be a boolean mask or 1-D integer indices, got "
                            f"dtype {mask.dtype} and shape {mask.shape}")
        return replace(self, metadata=_subset_metadata(self.metadata, mask, self.n_points),
                       **{k: getattr(self, k)[mask] for k in _PER_POINT
                          if getattr(self, k) is not None})

    @property
    def colors_or_default(self):
        if self.colors is not None:
            return self.colors
        return np.full((self.n_points, 3), NO_COLOR)

    # -- Open3D ------------------------------------------------------------------
    @classmethod
    def from_open3d(cls, cloud, *, remove_nonfinite=False, **kwargs):
        """A scene from an ``open3d.geometry.PointCloud`` (or tensor PointCloud).

        Extra per-point fields (camera index, segments, labels) and the
        capture go in ``kwargs``; the tensor API's extra attributes
        ``camera_index``, ``segments`` and ``labels`` are read when present.
        8-bit colours (the tensor API's ``uint8``) are divided by 255.

        Parameters
        ----------
        cloud : open3d.geometry.PointCloud or open3d.t.geometry.PointCloud
        remove_nonfinite : bool, default=False
            Drop the points holding NaN or inf (:meth:`drop_nonfinite`);
            when False they raise a ValueError.
        **kwargs
            Other :class:`Scene` fields.

        Returns
        -------
        scene : Scene

        Raises
        ------
        ValueError
            If the cloud has no points: Open3D's readers return an empty
            cloud, with only a printed warning, for a file they cannot read
            (:func:`~sklearn_scenecrf.read_scene` says what is wrong).

        Examples
        --------
        >>> import numpy as np, open3d as o3d
        >>> from sklearn_scenecrf import Scene
        >>> cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.eye(3)))
        >>> Scene.from_open3d(cloud).n_points
        3
        """
        import open3d as o3d

        if isinstance(cloud, o3d.t.geometry.PointCloud):
            if "positions" not in cloud.point or len(cloud.point.positions) == 0:
                raise ValueError(_EMPTY_OPEN3D)
            attrs = {}
            for key in ("colors", "normals", "camera_index", "segments", "labels"):
                if key in cloud.point:
                    v = cloud.point[key].numpy()
                    attrs[key] = v.reshape(len(v)) if key in (
                        "camera_index", "segments", "labels") else v
            if "colors" in attrs and attrs["colors"].dtype == np.uint8:
                attrs["colors"] = attrs["colors"] / 255.0
            points = cloud.point.positions.numpy().astype(float)
        elif isinstance(cloud, o3d.geometry.PointCloud):
            if not cloud.has_points():
                raise ValueError(_EMPTY_OPEN3D)
            attrs = {"colors": np.asarray(cloud.colors) if cloud.has_colors() else None,
                     "normals": np.asarray(cloud.normals) if cloud.has_normals() else None}
            points = np.asarray(cloud.points).copy()
        else:
            raise TypeError(f"expected an open3d PointCloud, got {type(cloud).__name__}")
        attrs.update(kwargs)
        if remove_nonfinite:
            return cls.drop_nonfinite(points, **attrs)
        return cls(points, **attrs)

    def to_open3d(self, colors=None):
        """An ``open3d.geometry.PointCloud`` (points, colours, normals).

        ``colors`` overrides the scene's colours, e.g. colours by class.
        """
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        c = self.colors if colors is None else _array("colors", colors, float, (3,),
                                                       self.n_points)
        if c is not None:
            cloud.colors = o3d.utility.Vector3dVector(c)
        if self.normals is not None:
            cloud.normals = o3d.utility.Vector3dVector(self.normals)
        return cloud


def _subset_metadata(metadata, mask, n):
    """``metadata`` with its per-point arrays (distance, extra fields) cut by ``mask``."""
    out = dict(metadata)

    def cut(v):
        return v[mask] if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == n else v

    if "distance" in out and out["distance"] is not None:
        out["distance"] = cut(np.asarray(out["distance"]))
    if isinstance(out.get("extra_fields"), dict):
        out["extra_fields"] = {k: cut(np.asarray(v)) for k, v in out["extra_fields"].items()}
    return out


def _int_array(name, value, n, tail=()):
    if value is None:
        return None
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an integer array: {exc}") from None
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must hold integers (got NaN, inf or fractions)")
    elif arr.dtype.kind not in "iu":
        raise TypeError(f"{name} must be an integer array, got dtype {arr.dtype}")
    if arr.shape != (n, *tail):
        raise ValueError(f"{name} must have shape {(n, *tail)}, got {arr.shape}")
    if arr.dtype.kind == "u" and arr.size and arr.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{name} holds values too large for int64")
    return arr.astype(np.int64)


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
        If ``X`` is a single Scene or holds something else, or a scene's
        field has a wrong type (:meth:`Scene.validate`).
    ValueError
        If ``X`` is empty, or a scene's field is invalid, e.g. holds NaN
        after an in-place change.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import Scene, check_scenes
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
    for k, s in enumerate(X):
        try:
            s.validate()  # catches arrays changed in place since the scene was made
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{name}[{k}] (scene {s.name!r}): {exc}") from None
    return list(X)
