"""The point-cloud scene: a picklable, numpy-backed record of one RGB-D scan.

Open3D objects do not pickle, so a :class:`Scene` holds plain arrays and
converts to and from Open3D with :meth:`Scene.from_open3d` and
:meth:`Scene.to_open3d`.
"""

import dataclasses
from dataclasses import dataclass, field, replace
from numbers import Integral, Real

import numpy as np

from ..utils._checks import check_metadata, check_name, numeric_float_array

__all__ = ["Scene", "NO_COLOR", "check_scenes", "class_colors", "UNLABELLED_COLOR"]

#: Colour given to every point of a scan without colour (mid grey), so the
#: colour features of such a scan are constants (documented in NodeFeaturizer).
NO_COLOR = 0.5
_EMPTY_OPEN3D = ("the Open3D cloud has no points (Open3D's readers return an empty cloud "
                 "for a file they cannot read; read_scene(path) says what is wrong)")
_OPEN3D_INTS = ("camera_index", "segments", "labels")
_PER_POINT = ("points", "colors", "normals", "camera_index", "pixels", "segments", "labels",
              "attributes", "grid_index")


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
    attributes : array-like of shape (n_points, n_attributes), default=None
        Multi-label attributes of each point, a 0/1 indicator matrix (bools,
        ints or whole floats 0 and 1), stored as int8.  Needs
        ``attribute_names``.  Cut by :meth:`subset` and
        :meth:`drop_nonfinite` like every per-point field, and written by
        :func:`~sklearn_scenecrf.write_scene` as one field ``attr_<name>``
        per attribute.
    attribute_names : sequence of str, default=None
        The name of every column of ``attributes``, unique and non-empty
        (e.g. :data:`~sklearn_scenecrf.crf.ATTRIBUTES`); stored as a tuple.
        Given exactly when ``attributes`` is.
    grid_shape : (int, int), default=None
        ``(height, width)`` of the pixel grid of an organised frame (a
        Kinect-style image of points) the points come from.  Given exactly
        when ``grid_index`` is.  Set by
        :func:`~sklearn_scenecrf.read_scene` for an organised PCD file
        (``HEIGHT`` > 1) or a file :func:`~sklearn_scenecrf.write_scene`
        wrote from a scene with a grid, by :meth:`from_rgbd` and by
        ``OrganisedFrame.to_scene``; stored as a tuple of ints.
    grid_index : array-like of shape (n_points,), int, default=None
        The pixel of every point on that grid, flat: ``row * width +
        column``; unique, in ``0 .. height * width - 1``.  Pixels no point
        holds are the frame's holes (its NaN points).  Cut by
        :meth:`subset` and :meth:`drop_nonfinite` like every per-point
        field, so a subset keeps where each of its points was;
        :meth:`to_grid` puts any per-point values back on the grid.  A
        grid with no cameras means the points are in that camera's
        coordinates (``x`` right, ``y`` down, ``z`` forward), as organised
        files store them.  ``scene.replace(grid_shape=None,
        grid_index=None)`` drops the grid.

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
    # appended after the 0.2 fields: positional construction is unchanged
    attributes: np.ndarray = None
    attribute_names: tuple = None
    # appended after the 0.3 fields
    grid_shape: tuple = None
    grid_index: np.ndarray = None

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
        self.name = check_name("name", self.name)
        self.metadata = check_metadata(self.metadata)
        self.attributes, self.attribute_names = _check_attributes(
            self.attributes, self.attribute_names, n)
        self.grid_shape, self.grid_index = _check_grid(self.grid_shape, self.grid_index, n)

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
        ``camera_index``, ``pixels``, ``segments``, ``labels``,
        ``attributes``, ``grid_index`` when given as floats) holds NaN or
        inf; every
        per-point field, and the per-point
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
        ``metadata["distance"]`` and ``metadata["extra_fields"]``.  A grid
        is kept: ``grid_index`` is cut with the points, so the pixels of the
        points left out become holes.

        Parameters
        ----------
        mask : array-like of shape (n_points,), bool
            Or integer indices of the points to keep.

        Returns
        -------
        scene : Scene

        Raises
        ------
        ValueError
            If ``mask`` has another length, or repeats a point of a scene
            with a grid (two points cannot hold one pixel: drop the grid
            first, ``scene.replace(grid_shape=None, grid_index=None)``).

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.ones((4, 3)), grid_shape=(2, 3), grid_index=[0, 1, 4, 5])
        >>> s.subset([True, False, True, True]).grid_index.tolist()
        [0, 4, 5]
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

    @property
    def classes(self):
        """The classes of the labels, in the order of their integer codes.

        String labels are stored as codes (:func:`~sklearn_scenecrf.write_scene`,
        :meth:`to_open3d`): label ``classes[k]`` is code ``k`` and ``""`` is
        -1.  The order is ``metadata["classes"]`` first (the class list of
        the file the scene was read from, so that codes stay stable), then
        every other label, sorted.  Integer labels are their own codes: the
        list holds the distinct labels ``>= 0``, sorted.

        Returns
        -------
        classes : list or None
            None when the scene has no labels.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> Scene(np.zeros((3, 3)), labels=["wall", "", "floor"]).classes
        ['floor', 'wall']
        """
        if self.labels is None:
            return None
        if self.labels.dtype.kind in "US":
            return _class_list(self.labels, self.metadata.get("classes"))
        return np.unique(self.labels[self.labels >= 0]).tolist()

    # -- organised frames --------------------------------------------------------
    def to_grid(self, values="points", *, fill=None):
        """Per-point values put back on the scene's pixel grid, ``fill`` at the holes.

        Parameters
        ----------
        values : str or array-like of shape (n_points, ...), default="points"
            The name of a per-point field (``"points"``, ``"colors"``,
            ``"normals"``, ``"segments"``, ``"labels"``, ...) or an array
            with one row a point.
        fill : scalar, default=None
            The value of the pixels no point holds: NaN for floats, ``-1``
            for integers, ``""`` for strings and False for booleans by
            default.  Integers filled with NaN become floats.

        Returns
        -------
        grid : ndarray of shape (height, width, ...)
            ``grid[r, c]`` is the value of the point whose ``grid_index`` is
            ``r * width + c``.

        Raises
        ------
        ValueError
            If the scene has no grid, the field is absent or unknown, or
            ``values`` has another number of rows than the scene's points.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.ones((3, 3)), segments=[4, 4, 7], grid_shape=(2, 2),
        ...           grid_index=[0, 1, 3])
        >>> s.to_grid("segments").tolist()
        [[4, 4], [-1, 7]]
        >>> bool(np.isnan(s.to_grid()[1, 0]).all())
        True
        """
        if self.grid_shape is None:
            raise ValueError("the scene has no grid (grid_shape and grid_index are None)")
        if isinstance(values, str):
            if values not in _PER_POINT:
                raise ValueError(f"values must be a per-point field ({', '.join(_PER_POINT)}) "
                                 f"or an array, got {values!r}")
            if getattr(self, values) is None:
                raise ValueError(f"the scene has no {values}")
            v = np.asarray(getattr(self, values))
        else:
            v = np.asarray(values)
            if v.ndim == 0 or len(v) != self.n_points:
                raise ValueError(f"values must have one row a point ({self.n_points}), got "
                                 f"shape {v.shape}")
        kind = v.dtype.kind
        if fill is None:
            fill = "" if kind in "US" else False if kind == "b" else -1 if kind in "iu" \
                else np.nan
        dtype = v.dtype if kind in "US" else np.result_type(v.dtype, np.asarray(fill).dtype)
        height, width = self.grid_shape
        out = np.full((height * width,) + v.shape[1:], fill, dtype=dtype)
        out[self.grid_index] = v
        return out.reshape((height, width) + v.shape[1:])

    @classmethod
    def from_rgbd(cls, depth, color=None, intrinsics=None, *, depth_scale=1000.0,
                  depth_trunc=None, camera_pose=None, labels=None, name=None):
        """An organised scene from a depth image (and its registered colour image).

        Pixel ``(row v, column u)`` with depth ``d`` is back-projected to the
        point ``z = d / depth_scale``, ``x = (u - cx) z / fx``, ``y = (v -
        cy) z / fy`` in the camera's coordinates (``x`` right, ``y`` down,
        ``z`` forward; Open3D's and PCL's convention), then moved to the
        world by ``camera_pose``.  A depth of 0, NaN or inf, or beyond
        ``depth_trunc``, is a hole: no point, its pixel left out of
        ``grid_index``.  :func:`~sklearn_scenecrf.pointcloud.frame_from_rgbd`
        is the same back-projection, holes kept.

        Parameters
        ----------
        depth : array-like of shape (height, width)
            Depth image, e.g. ``uint16`` millimetres.
        color : array-like of shape (height, width, 3), default=None
            ``uint8`` or floats in ``[0, 1]``, registered to the depth image.
            It gives the points' ``colors`` and is kept as the scene's one
            image, with every point's ``pixels``, for the image features
            (non-finite values at holes become 0 there).
        intrinsics : array-like
            A 3x3 camera matrix or ``(fx, fy, cx, cy)`` in pixels.
        depth_scale : float, default=1000.0
            Depth units per metre (1000 for millimetres, 1 for metres).
        depth_trunc : float, default=None
            Depths beyond this many metres become holes.
        camera_pose : array-like of shape (4, 4), default=None
            Camera-to-world pose (a rotation and a translation), as
            :class:`Scene` ``cameras`` are; the identity by default, the
            points then in the camera's coordinates.
        labels : array-like of shape (height, width), default=None
            Labels (ints or strings) of the pixels, carried to the points.
        name : str, default=None

        Returns
        -------
        scene : Scene
            The valid pixels in row-major order, with ``grid_shape`` and
            ``grid_index``, ``intrinsics`` (3x3), one camera
            (``cameras[0]`` the pose, every ``camera_index`` 0), and with
            ``color`` the ``colors``, ``images`` and ``pixels``.

        Raises
        ------
        ValueError
            For a depth image that is not 2-D or has no valid pixel,
            negative depths, images of other shapes, bad intrinsics, scales
            or pose.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> depth = np.full((3, 4), 2000, np.uint16)
        >>> depth[0, 0] = 0
        >>> s = Scene.from_rgbd(depth, intrinsics=(500, 500, 1.5, 1.0))
        >>> s.n_points, s.grid_shape, s.grid_index[:3].tolist()
        (11, (3, 4), [1, 2, 3])
        >>> s.points[s.grid_index == 7].tolist()  # row 1, column 3
        [[0.006, 0.0, 2.0]]
        """
        grid, K = _back_project(depth, intrinsics, depth_scale, depth_trunc)
        height, width = grid.shape[:2]
        index = np.flatnonzero(~np.isnan(grid[..., 0]))
        if not len(index):
            raise ValueError("depth has no valid pixel (every depth is 0, NaN, inf or beyond "
                             "depth_trunc)")
        pose = _camera_pose(camera_pose)
        points = grid.reshape(-1, 3)[index] @ pose[:3, :3].T + pose[:3, 3]
        fields = {}
        if color is not None:
            raw = np.asarray(color)
            c = numeric_float_array("color", raw)
            if c.shape != (height, width, 3):
                raise ValueError(f"color must have shape {(height, width, 3)}, got {c.shape}")
            if raw.dtype == np.uint8:
                c = c / 255.0
            fields["colors"] = c.reshape(-1, 3)[index]
            with np.errstate(invalid="ignore"):
                fields["images"] = np.where(np.isfinite(c), np.clip(c, 0, 1), 0.0)[None]
            fields["pixels"] = np.column_stack([index % width, index // width])
        if labels is not None:
            lab = np.asarray(labels)
            if lab.shape != (height, width):
                raise ValueError(f"labels must have shape {(height, width)}, got {lab.shape}")
            fields["labels"] = lab.reshape(-1)[index]
        return cls(points, camera_index=np.zeros(len(index), np.int64), cameras=pose[None],
                   intrinsics=K, name=name, grid_shape=(height, width), grid_index=index,
                   **fields)

    # -- Open3D ------------------------------------------------------------------
    @classmethod
    def from_open3d(cls, cloud, *, classes=None, remove_nonfinite=False, **kwargs):
        """A scene from an ``open3d.geometry.PointCloud`` or ``open3d.t.geometry.PointCloud``.

        From a tensor cloud, ``point.positions``, ``colors`` and ``normals``
        are read, and the integer attributes ``labels``, ``segments`` and
        ``camera_index`` when present (shape ``(n,)`` or ``(n, 1)``), as
        :meth:`to_open3d` writes them.  8-bit colours (``uint8``) are divided
        by 255.  A legacy cloud has only points, colours and normals.  Other
        per-point fields and the capture go in ``kwargs``.

        Parameters
        ----------
        cloud : open3d.geometry.PointCloud or open3d.t.geometry.PointCloud
        classes : sequence of str, default=None
            The class names of the ``labels`` codes (code ``k`` is
            ``classes[k]``, -1 is unlabelled and becomes ``""``), e.g. the
            :attr:`classes` of the scene given to :meth:`to_open3d`.  When
            None the labels stay integers.
        remove_nonfinite : bool, default=False
            Drop the points holding NaN or inf (:meth:`drop_nonfinite`);
            when False they raise a ValueError.
        **kwargs
            Other :class:`Scene` fields; they win over the cloud's.

        Returns
        -------
        scene : Scene

        Raises
        ------
        ValueError
            If the cloud has no points: Open3D's readers return an empty
            cloud, with only a printed warning, for a file they cannot read
            (:func:`~sklearn_scenecrf.read_scene` says what is wrong); if an
            integer attribute is not one value a point, or a label code lies
            outside ``-1 .. len(classes) - 1``.

        Examples
        --------
        >>> import numpy as np, open3d as o3d
        >>> from sklearn_scenecrf import Scene
        >>> cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.eye(3)))
        >>> Scene.from_open3d(cloud).n_points
        3
        >>> s = Scene(np.eye(3), labels=["wall", "", "floor"], segments=[0, 0, 1])
        >>> t = Scene.from_open3d(s.to_open3d(tensor=True), classes=s.classes)
        >>> t.labels.tolist(), t.segments.tolist()
        (['wall', '', 'floor'], [0, 0, 1])
        """
        import open3d as o3d

        if isinstance(cloud, o3d.t.geometry.PointCloud):
            if "positions" not in cloud.point or len(cloud.point.positions) == 0:
                raise ValueError(_EMPTY_OPEN3D)
            points = cloud.point.positions.numpy().astype(float)
            attrs = {}
            for key in ("colors", "normals", "camera_index", "segments", "labels"):
                if key in cloud.point:
                    v = cloud.point[key].numpy()
                    if key in _OPEN3D_INTS:
                        if v.ndim > 2 or (v.ndim == 2 and v.shape[1] != 1):
                            raise ValueError(f"the Open3D attribute {key!r} has shape "
                                             f"{v.shape}: need one value a point, (n,) or "
                                             "(n, 1)")
                        v = v.reshape(len(v))
                    attrs[key] = v
            if "colors" in attrs and attrs["colors"].dtype == np.uint8:
                attrs["colors"] = attrs["colors"] / 255.0
        elif isinstance(cloud, o3d.geometry.PointCloud):
            if not cloud.has_points():
                raise ValueError(_EMPTY_OPEN3D)
            attrs = {"colors": np.asarray(cloud.colors) if cloud.has_colors() else None,
                     "normals": np.asarray(cloud.normals) if cloud.has_normals() else None}
            points = np.asarray(cloud.points).copy()
        else:
            raise TypeError(f"expected an open3d PointCloud, got {type(cloud).__name__}")
        if classes is not None and attrs.get("labels") is not None and "labels" not in kwargs:
            attrs["labels"] = _names_of_codes(attrs["labels"], classes)
        attrs.update(kwargs)
        if remove_nonfinite:
            return cls.drop_nonfinite(points, **attrs)
        return cls(points, **attrs)

    def to_open3d(self, colors=None, *, tensor=False, label_colors=False):
        """The scene as an Open3D point cloud, with its labels and segments if asked.

        Parameters
        ----------
        colors : array-like of shape (n_points, 3), default=None
            Colours to give the cloud instead of the scene's (floats in
            [0, 1]).
        tensor : bool, default=False
            False: a legacy ``open3d.geometry.PointCloud`` (points, colours,
            normals only: it has no room for other fields).  True: an
            ``open3d.t.geometry.PointCloud`` with ``point.positions``,
            ``colors`` and ``normals`` (float64, the scene's values exactly)
            and, when the scene has them, the int32 attributes ``labels``
            (class codes: string labels as codes into :attr:`classes`, -1 for
            unlabelled; int labels as they are), ``segments`` and
            ``camera_index``, each of shape ``(n_points, 1)``.
            :meth:`from_open3d` reads it back (with ``classes=`` for string
            labels).
        label_colors : bool, default=False
            Colour the points by class instead: class ``k`` (code ``k`` as
            above) gets ``class_colors(...)[k]``, unlabelled points
            :data:`~sklearn_scenecrf.pointcloud.UNLABELLED_COLOR`, as
            :func:`~sklearn_scenecrf.write_labelled_scene` does.

        Returns
        -------
        cloud : open3d.geometry.PointCloud or open3d.t.geometry.PointCloud

        Raises
        ------
        ValueError
            If ``colors`` has another shape, or ``label_colors`` is asked
            of a scene without labels or together with ``colors``; if a
            label, segment or camera index does not fit int32.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.eye(3), labels=["wall", "", "floor"])
        >>> cloud = s.to_open3d(tensor=True)
        >>> cloud.point["labels"].numpy().ravel().tolist(), s.classes
        ([1, -1, 0], ['floor', 'wall'])
        >>> np.asarray(s.to_open3d(label_colors=True).colors)[1].tolist()
        [0.0, 0.0, 0.0]
        """
        import open3d as o3d

        for flag, value in (("tensor", tensor), ("label_colors", label_colors)):
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"{flag} must be True or False, got {value!r}")
        codes = None
        if self.labels is not None:
            if self.labels.dtype.kind in "US":
                codes = _label_codes(self.labels, self.classes).astype(np.int64)
            else:
                codes = self.labels
        if label_colors:
            if colors is not None:
                raise ValueError("pass colors or label_colors=True, not both")
            if codes is None:
                raise ValueError("label_colors=True needs a scene with labels")
            c = _index_colors(np.where(codes < 0, -1, codes))
        else:
            c = self.colors if colors is None else _array("colors", colors, float, (3,),
                                                          self.n_points)
        if not tensor:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
            if c is not None:
                cloud.colors = o3d.utility.Vector3dVector(c)
            if self.normals is not None:
                cloud.normals = o3d.utility.Vector3dVector(self.normals)
            return cloud
        cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(self.points)))
        if c is not None:
            cloud.point.colors = o3d.core.Tensor(np.ascontiguousarray(c, dtype=np.float64))
        if self.normals is not None:
            cloud.point.normals = o3d.core.Tensor(np.ascontiguousarray(self.normals))
        for key, value in (("labels", codes), ("segments", self.segments),
                           ("camera_index", self.camera_index)):
            if value is not None:
                if value.size and (value.min() < -2**31 or value.max() >= 2**31):
                    raise ValueError(f"{key} do not fit the int32 of an Open3D attribute "
                                     f"({value.min()}..{value.max()})")
                cloud.point[key] = o3d.core.Tensor(
                    np.ascontiguousarray(value, dtype=np.int32).reshape(-1, 1))
        return cloud

    # -- pandas ------------------------------------------------------------------
    def to_frame(self):
        """The points as a pandas DataFrame, one row a point.

        Columns, those of the fields the scene has, in this order: ``x y
        z``, ``r g b`` (colours in [0, 1]), ``nx ny nz``, ``camera_index``,
        ``segment``, ``label`` and ``attr_<name>`` (0/1, int8) for every
        attribute.  ``pixels``, the capture and ``metadata`` are left out.
        The index is the point index.

        Returns
        -------
        frame : pandas.DataFrame

        Raises
        ------
        ImportError
            If pandas is not installed.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.zeros((2, 3)), segments=[0, 1], labels=["wall", "floor"])
        >>> s.to_frame().columns.tolist()
        ['x', 'y', 'z', 'segment', 'label']
        """
        pd = _pandas("Scene.to_frame")
        cols = {a: self.points[:, i] for i, a in enumerate("xyz")}
        for key, names in (("colors", "rgb"), ("normals", ("nx", "ny", "nz"))):
            v = getattr(self, key)
            if v is not None:
                cols.update({a: v[:, i] for i, a in enumerate(names)})
        for key, name in (("camera_index", "camera_index"), ("segments", "segment"),
                          ("labels", "label")):
            if getattr(self, key) is not None:
                cols[name] = getattr(self, key)
        if self.attributes is not None:
            cols.update({f"attr_{a}": self.attributes[:, i]
                         for i, a in enumerate(self.attribute_names)})
        return pd.DataFrame(cols)

    def segments_frame(self):
        """One row a segment: its size, centroid, extent, colour and majority label.

        Columns: ``segment`` (the id; rows sorted by it, only ids that hold
        points; points in no segment, ``-1``, are left out), ``n_points``,
        ``cx cy cz`` (the mean of its points), ``dx dy dz`` (the extent of
        its axis-aligned box, max - min), ``r g b`` (mean colour, when the
        scene has colours), and with labels ``label`` (the majority label of
        its labelled points, ``""`` or -1 when none is labelled; ties go to
        the label that sorts first, as in
        :func:`~sklearn_scenecrf.pointcloud.segment_labels`), ``purity`` (the
        share of its labelled points with that label, NaN when none is) and
        ``n_labelled``.

        Returns
        -------
        frame : pandas.DataFrame

        Raises
        ------
        ValueError
            If the scene has no segments, or no point is in a segment.
        ImportError
            If pandas is not installed.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import Scene
        >>> s = Scene(np.array([[0.0, 0, 0], [2, 0, 0], [5, 5, 5], [9, 9, 9]]),
        ...           segments=[3, 3, 3, -1], labels=["wall", "wall", "floor", ""])
        >>> f = s.segments_frame()
        >>> f[["segment", "n_points", "cx", "dx", "label"]].values.tolist()
        [[3, 3, 2.3333333333333335, 5.0, 'wall']]
        >>> round(float(f.purity[0]), 3)
        0.667
        """
        pd = _pandas("Scene.segments_frame")
        if self.segments is None:
            raise ValueError("the scene has no segments: segment it first (SceneSegmenter)")
        inside = self.segments >= 0
        if not inside.any():
            raise ValueError("no point is in a segment (every segment is -1)")
        seg = self.segments[inside]
        order = np.argsort(seg, kind="stable")
        seg = seg[order]
        ids, starts, counts = np.unique(seg, return_index=True, return_counts=True)
        pts = self.points[inside][order]
        cols = {"segment": ids, "n_points": counts}
        centroid = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
        extent = np.maximum.reduceat(pts, starts, axis=0) - np.minimum.reduceat(pts, starts,
                                                                               axis=0)
        cols.update({f"c{a}": centroid[:, i] for i, a in enumerate("xyz")})
        cols.update({f"d{a}": extent[:, i] for i, a in enumerate("xyz")})
        if self.colors is not None:
            mean = np.add.reduceat(self.colors[inside][order], starts, axis=0) / counts[:, None]
            cols.update({a: mean[:, i] for i, a in enumerate("rgb")})
        if self.labels is not None:
            labels = self.labels[inside][order]
            is_str = labels.dtype.kind in "US"
            known = labels != ("" if is_str else -1)
            values, codes = np.unique(labels, return_inverse=True)  # sorted: ties -> first
            group = np.repeat(np.arange(len(ids)), counts)
            # count the (segment, label) pairs; a segment's majority is its largest count,
            # the smallest code among equal counts (codes sort like the labels)
            key, n_pair = np.unique(group[known] * len(values) + codes[known],
                                    return_counts=True)
            g, c = key // len(values), key % len(values)
            top = np.zeros(len(ids), np.int64)
            np.maximum.at(top, g, n_pair)
            best = n_pair == top[g]
            major = np.full(len(ids), len(values), np.int64)
            np.minimum.at(major, g[best], c[best])
            n_known = np.bincount(group[known], minlength=len(ids))
            out = np.full(len(ids), "" if is_str else -1, dtype=labels.dtype)
            has = n_known > 0
            out[has] = values[major[has]]
            with np.errstate(invalid="ignore", divide="ignore"):
                purity = np.where(has, top / np.maximum(n_known, 1), np.nan)
            cols.update({"label": out, "purity": purity, "n_labelled": n_known})
        return pd.DataFrame(cols)


def _pandas(what):
    try:
        import pandas
    except ImportError:
        raise ImportError(f"{what} needs pandas, which is not installed: "
                          "pip install pandas") from None
    return pandas


def _names_of_codes(codes, classes):
    """String labels from int codes into ``classes`` (-1 -> ``""``)."""
    classes = [str(c) for c in classes]
    codes = np.asarray(codes)
    if codes.dtype.kind not in "iu":
        raise ValueError(f"labels must be integer codes to map to classes, got dtype "
                         f"{codes.dtype}")
    if codes.size and (codes.min() < -1 or codes.max() >= len(classes)):
        raise ValueError(f"label codes must lie in -1..{len(classes) - 1} for the "
                         f"{len(classes)} classes, got {codes.min()}..{codes.max()}")
    return np.array(classes + [""], dtype=str)[codes]


def _check_attributes(attributes, names, n):
    """``(attributes as int8, names as a tuple)``, both checked; ``(None, None)`` if absent."""
    if attributes is None:
        if names is not None:
            raise ValueError("attribute_names given without attributes")
        return None, None
    try:
        arr = np.asarray(attributes)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"attributes must be a 0/1 matrix: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"attributes must be a 0/1 matrix of bools or numbers, got dtype "
                        f"{arr.dtype}")
    if arr.ndim != 2 or len(arr) != n:
        raise ValueError(f"attributes must have shape ({n}, n_attributes), got {arr.shape}")
    bad = ~((arr == 0) | (arr == 1))  # NaN fails too
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"attributes must be a 0/1 indicator matrix: row {i}, column {j} "
                         f"holds {arr[i, j].item()!r}")
    if names is None:
        raise ValueError("attributes need attribute_names, one name a column")
    if isinstance(names, str) or not hasattr(names, "__iter__"):
        raise TypeError(f"attribute_names must be a sequence of str, got "
                        f"{type(names).__name__}")
    names = tuple(names)
    if not all(isinstance(a, str) and a for a in names):
        raise TypeError("attribute_names must be non-empty strings")
    if len(names) != arr.shape[1]:
        raise ValueError(f"{len(names)} attribute_names for the {arr.shape[1]} columns of "
                         "attributes")
    if len(set(names)) != len(names):
        dup = sorted({a for a in names if names.count(a) > 1})
        raise ValueError(f"attribute_names repeat {dup}")
    return arr.astype(np.int8), names


def _check_grid(shape, index, n):
    """``(grid_shape as a tuple, grid_index as int64)``, both checked; ``(None, None)``."""
    if shape is None and index is None:
        return None, None
    if shape is None:
        raise ValueError("grid_index given without grid_shape")
    if index is None:
        raise ValueError("grid_shape given without grid_index")
    if isinstance(shape, (str, bytes)) or not hasattr(shape, "__len__") or len(shape) != 2:
        raise TypeError(f"grid_shape must be (height, width), two integers, got {shape!r}")
    if not all(isinstance(v, Integral) and not isinstance(v, bool) for v in shape):
        raise TypeError(f"grid_shape must be (height, width), two integers, got {shape!r}")
    height, width = int(shape[0]), int(shape[1])
    if height < 1 or width < 1:
        raise ValueError(f"grid_shape must be two integers >= 1, got {shape!r}")
    index = _int_array("grid_index", index, n)
    if index.min() < 0 or index.max() >= height * width:
        raise ValueError(f"grid_index must lie in 0..{height * width - 1} (the pixels of the "
                         f"{height} x {width} grid), got {index.min()}..{index.max()}")
    ordered = np.sort(index)
    same = ordered[1:] == ordered[:-1]
    if same.any():
        pixel = int(ordered[1:][same][0])
        raise ValueError(f"grid_index must be unique (one point a pixel): pixel {pixel} "
                         f"holds {int(np.sum(index == pixel))} points, {int(same.sum())} "
                         "repeats in all")
    return (height, width), index


def _pinhole(intrinsics):
    """``(fx, fy, cx, cy)`` from a 3x3 camera matrix or a 4-sequence, checked."""
    if intrinsics is None:
        raise ValueError("intrinsics are required: a 3x3 camera matrix or (fx, fy, cx, cy)")
    k = numeric_float_array("intrinsics", intrinsics)
    if k.shape == (3, 3):
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    elif k.shape == (4,):
        fx, fy, cx, cy = k
    else:
        raise ValueError(f"intrinsics must be a 3x3 camera matrix or (fx, fy, cx, cy), "
                         f"got shape {k.shape}")
    if not np.all(np.isfinite([fx, fy, cx, cy])) or fx <= 0 or fy <= 0:
        raise ValueError(f"intrinsics need finite focal lengths > 0 and a finite principal "
                         f"point, got fx={fx}, fy={fy}, cx={cx}, cy={cy}")
    return float(fx), float(fy), float(cx), float(cy)


def _back_project(depth, intrinsics, depth_scale, depth_trunc):
    """``(points of shape (height, width, 3), NaN at holes; the 3x3 camera matrix)``.

    The one back-projection of a depth image (:meth:`Scene.from_rgbd` and
    ``frame_from_rgbd`` call it): pixel ``(v, u)`` at depth ``z`` is ``((u - cx)
    z / fx, (v - cy) z / fy, z)``.
    """
    d = numeric_float_array("depth", depth)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth must be a non-empty (height, width) image, got shape "
                         f"{d.shape}")
    fx, fy, cx, cy = _pinhole(intrinsics)
    if (isinstance(depth_scale, bool) or not isinstance(depth_scale, Real)
            or not np.isfinite(depth_scale) or depth_scale <= 0):
        raise ValueError(f"depth_scale must be a number > 0, got {depth_scale!r}")
    if depth_trunc is not None and (isinstance(depth_trunc, bool)
                                    or not isinstance(depth_trunc, Real)
                                    or not depth_trunc > 0):
        raise ValueError(f"depth_trunc must be a number > 0 or None, got {depth_trunc!r}")
    with np.errstate(invalid="ignore"):
        if np.any(d < 0):
            raise ValueError(f"depth holds {int(np.sum(d < 0))} negative values")
        z = d / float(depth_scale)
        hole = ~np.isfinite(z) | (z <= 0)
        if depth_trunc is not None:
            hole |= z > depth_trunc
    z = np.where(hole, np.nan, z)
    v, u = np.indices(d.shape, dtype=float)
    points = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=2)
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return points, K


def _camera_pose(pose, name="camera_pose"):
    """A checked 4x4 rigid camera-to-world pose (the identity for None)."""
    if pose is None:
        return np.eye(4)
    T = numeric_float_array(name, pose)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{name} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            or np.linalg.det(R) <= 0):
        raise ValueError(f"{name} must be a rigid pose: a rotation (orthonormal, determinant "
                         "+1) and a translation, last row (0, 0, 0, 1)")
    return T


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


_SPARSE_FORMATS = ("csr", "csc", "coo", "bsr", "dia", "dok", "lil")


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
    if getattr(X, "format", None) in _SPARSE_FORMATS and hasattr(X, "nnz"):
        # scipy.sparse without importing it: the matrices' format names
        raise TypeError(f"{name} must be a list of Scene, got a sparse {type(X).__name__}: "
                        "sparse input is not supported")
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


# -- class colours (shared by write_labelled_scene and Scene.to_open3d) -------------
#: Colour of unlabelled points in :func:`write_labelled_scene` (black: it is
#: in no class palette, unlike grey).
UNLABELLED_COLOR = (0.0, 0.0, 0.0)


# matplotlib's tab20, the ten strong colours first (tab10 order), then their
# light partners: the first classes get the most distinct colours.
_TAB20 = ("1f77b4 ff7f0e 2ca02c d62728 9467bd 8c564b e377c2 7f7f7f bcbd22 17becf "
          "aec7e8 ffbb78 98df8a ff9896 c5b0d5 c49c94 f7b6d2 c7c7c7 dbdb8d 9edae5").split()
_PALETTE = np.array([[int(h[i:i + 2], 16) for i in (0, 2, 4)] for h in _TAB20]) / 255.0


def class_colors(classes):
    """Distinct colours for ``classes`` classes (a fixed qualitative palette).

    The first 20 are matplotlib's ``tab20`` (its ten strong colours, then
    their light partners), hard-coded so matplotlib is not needed; beyond 20,
    hues follow the golden ratio.  Colour ``k`` is always the same, so
    classes keep their colours across scenes.

    Parameters
    ----------
    classes : int or sequence
        The number of classes ``K``, or the classes themselves.

    Returns
    -------
    colors : ndarray of shape (K, 3)
        RGB floats in [0, 1].

    Examples
    --------
    >>> from sklearn_scenecrf.pointcloud import class_colors
    >>> class_colors(["wall", "floor", "table"]).round(3)
    array([[0.122, 0.467, 0.706],
           [1.   , 0.498, 0.055],
           [0.173, 0.627, 0.173]])
    """
    k = classes if isinstance(classes, (int, np.integer)) else len(classes)
    if k < 0:
        raise ValueError(f"the number of classes must be >= 0, got {k}")
    if k <= len(_PALETTE):
        return _PALETTE[:k].copy()
    extra = np.arange(k - len(_PALETTE))
    # Golden-ratio hue steps spread any number of hues; vary value/saturation
    # in a short cycle so neighbouring extra colours differ in more than hue.
    hue = (0.13 + extra * 0.6180339887498949) % 1.0
    sat = 0.55 + 0.35 * ((extra // 3) % 2)
    val = 0.95 - 0.25 * (extra % 3) / 2
    return np.vstack([_PALETTE, _hsv_to_rgb(hue, sat, val)])



def _class_list(labels, known=None):
    """Classes in code order: ``known`` first (kept stable), then the rest sorted."""
    present = np.unique(labels[labels != ""]).tolist()
    known = [str(c) for c in known] if known is not None else []
    known = [c for c in dict.fromkeys(known) if c != ""]
    return known + [c for c in present if c not in set(known)]


def _label_codes(labels, classes):
    """Int codes of string labels (``""`` -> -1)."""
    classes = [str(c) for c in classes]
    order = np.argsort(classes)
    sorted_classes = np.asarray(classes, dtype=str)[order]
    labels = np.asarray(labels, dtype=str)
    pos = np.clip(np.searchsorted(sorted_classes, labels), 0, max(len(classes) - 1, 0))
    found = (sorted_classes[pos] == labels) if len(classes) else np.zeros(len(labels), bool)
    unknown = ~found & (labels != "")
    if unknown.any():
        raise ValueError(f"labels {sorted(set(labels[unknown].tolist()))[:5]} are not in "
                         "classes")
    return np.where(found, order[pos], -1).astype(np.int32)


def _int_codes(labels, classes):
    """Positions of int labels in ``classes`` (-1 for unlabelled -1)."""
    classes = np.asarray(classes)
    order = np.argsort(classes, kind="stable")
    pos = np.clip(np.searchsorted(classes[order], labels), 0, max(len(classes) - 1, 0))
    found = (classes[order][pos] == labels) if len(classes) else np.zeros(len(labels), bool)
    unknown = ~found & (labels != -1)
    if unknown.any():
        raise ValueError(f"labels {np.unique(labels[unknown])[:5].tolist()} are not in classes")
    return np.where(found, order[pos], -1)



def _label_color_index(labels, classes=None, known=None):
    """``(index, classes)``: each label's colour index (-1 unlabelled) and the class list.

    ``classes`` given: class ``classes[k]`` is colour ``k``.  Else int labels
    ``k >= 0`` are colour ``k`` and string labels follow ``known`` (the
    scene's ``metadata["classes"]``), then the others sorted.
    """
    is_str = labels.dtype.kind in "US"
    if classes is not None:
        classes = list(classes)
        index = _label_codes(labels, classes) if is_str else _int_codes(labels, classes)
    elif is_str:
        classes = _class_list(labels, known)
        index = _label_codes(labels, classes)
    else:
        index = labels.astype(np.int64)
    return np.where(index < 0, -1, index), classes


def _index_colors(index):
    """Colour ``class_colors(...)[k]`` for index ``k``, :data:`UNLABELLED_COLOR` for -1."""
    index = np.asarray(index, dtype=np.int64)
    palette = np.vstack([class_colors(int(index.max()) + 1 if index.size else 0),
                         [UNLABELLED_COLOR]])
    return palette[index]  # -1 picks the appended unlabelled colour


def _hsv_to_rgb(h, s, v):
    """Vectorised HSV -> RGB (all arrays in [0, 1])."""
    h = np.asarray(h) * 6.0
    i = np.floor(h).astype(int) % 6
    f = h - np.floor(h)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    v = np.broadcast_to(v, h.shape)
    table = np.stack([np.stack(x, axis=-1) for x in
                      ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))])
    return table[i, np.arange(len(h))]
