"""Read and write scenes as point files: PCD and PLY here, the others in ``_formats``.

:func:`read_scene` loads a ``.pcd`` (PCL) or ``.ply`` file into a
:class:`~sklearn_scenecrf.pointcloud.Scene`, :func:`write_scene` writes one back,
and :func:`write_labelled_scene` writes a cloud coloured by class for viewing.
The same two functions read text point files (``.xyz``, ``.pts``, ``.txt``),
``.npy`` arrays, LAS/LAZ and S3DIS room folders, and write the text files and
``.npy`` (``_formats``; their columns are interpreted by the rules below).

The parsers are our own numpy code, not Open3D's: Open3D cannot store
comments (where the class names go), quantises PCD colours to 8 bits, prints
only 6-10 digits in ASCII files, and accepts truncated ASCII PCD files or
returns an empty cloud with only a printed warning for broken ones.  Its
``binary_compressed`` reader trusts the header's counts: a ``POINTS`` line
that disagrees with the compressed data gives garbage points or a crash.  So
``DATA binary_compressed`` (LZF) is decoded here too, by a bounds-checked
numba kernel (pure Python, about 30 MB of output a second, without numba).

A bad file gives a ValueError naming it, never garbage: every count is
checked against the bytes there before anything is allocated.

* PCD: ``POINTS`` must equal ``WIDTH x HEIGHT``.  Binary data must hold
  ``POINTS`` records of the declared size, and no room for another (a few
  trailing bytes, such as a newline, are ignored).  In
  ``binary_compressed`` files the compressed block's own sizes must agree:
  it must decompress to exactly ``POINTS`` times the sum of the field sizes
  (``SIZE x COUNT``; PCL's padding fields ``_`` are not stored), and it
  must fit in the file.
* PLY: the vertex records (and the fixed-size elements before them) must
  fit in the file.
* ASCII (both formats): a declared count the file's size cannot hold (each
  value takes at least a byte) is refused before parsing; fewer data rows
  than declared is an error.
* Integer fields: ASCII values must be integers within the declared type
  (300 in a ``uchar``, -1 in an unsigned field, 2**31 in an ``int``), and
  labels, segments and camera indices must fit the int64 they are read
  into.  The error names the field and the first bad row (0-based point
  index).
* Memory stays in proportion to the file: at most a few times its size (up
  to 88 times for LZF, whose output is at most that much larger than its
  input).

:func:`write_scene` checks the same ranges on writing (a label beyond int32,
a value that does not fit the field's type) and writes atomically: to a
temporary file beside the target, renamed over it only once complete, so a
failed or interrupted write leaves the old file as it was.

Fields
------
Per-point fields are recognised by name (case-sensitive):

================  =================================  ==========================
Scene field       PCD field names                    PLY property names
================  =================================  ==========================
points            ``x y z``                          ``x y z``
colors            ``r g b`` (float, exact), else     ``red green blue`` (also
                  packed ``rgb`` / ``rgba``          ``r g b``, ``diffuse_*``)
normals           ``normal_x normal_y normal_z``     ``nx ny nz`` or ``normal_*``
camera_index      ``camera_index`` or ``cameraIndex``  same
segments          ``segments`` or ``segment``        same
labels            ``labels`` (as stored) or          same
                  ``label`` (0 = unlabelled)
================  =================================  ==========================

* Colours: integer colour channels are divided by their type's maximum (255
  for ``uchar``); float channels are taken as RGB in [0, 1].  The packed
  ``rgb`` field of PCL is a float32 (or uint32) whose bits are ``0x00RRGGBB``
  (the alpha byte is ignored); in ASCII files it may be printed as the float
  (old PCL, the Cornell files) or as the unsigned integer of its bits (PCL
  >= 1.8); both are read.
* Labels: a ``labels`` field holds Scene labels as they are, -1 for
  unlabelled.  A ``label`` field follows the Cornell / PCL / ScanNet
  convention that 0 means unlabelled: 0 becomes -1, other values are kept
  (so Cornell's 1-based classes stay 1-based).
* Class names: string labels are stored as int codes in ``labels`` (-1 for
  ``""``) plus one header comment listing the classes in code order,
  ``comment scenecrf_classes wall floor ...`` in PLY and
  ``# scenecrf_classes wall floor ...`` in PCD.  Each name is percent-encoded
  (:func:`urllib.parse.quote`), so names may hold spaces or any Unicode.
  The list is also returned as ``metadata["classes"]``.
* ``distance`` (Cornell) goes to ``metadata["distance"]``; any other field is
  kept, not dropped, in ``metadata["extra_fields"][name]``.  Both are written
  back by :func:`write_scene` when their length matches the scene's.
* Attributes: ``Scene.attributes`` column ``k`` is the field
  ``attr_<name k>`` (``uchar`` 0/1; the name percent-encoded like the class
  names), read back in field order with its names; a value other than 0 or
  1 is an error naming the field and row.
* The pixel grid (``Scene.grid_shape``, ``Scene.grid_index``): an organised
  PCD file (``HEIGHT`` > 1) is read with its grid, row ``r * WIDTH + c`` the
  pixel ``(r, c)``; a pixel whose coordinates are not all finite (PCL's NaN
  points) is a hole, left out of the scene whatever ``remove_nonfinite``
  says (only its coordinates are looked at), and the points dropped as
  non-finite with ``remove_nonfinite=True`` become holes too.
  :func:`write_scene` writes a scene with a grid to PCD as an organised
  cloud (``WIDTH x HEIGHT`` rows, NaN coordinates at the holes, -1 or 0 in
  their integer fields); to PLY and text files as a ``grid_index`` field
  (``int``) and a ``scenecrf_grid HEIGHT WIDTH`` comment, read back
  together.  ``.npy`` files cannot hold the shape: the grid is not written
  there (with a warning).

Precision: :func:`write_scene` stores coordinates, colours and normals as
float64 (PCD ``F 8``, PLY ``double``; ASCII files use the shortest decimal
that parses back to the same float64), so a round trip returns equal arrays.
Integer fields are written as int32.  PCD files also get a packed float32
``rgb`` field so PCL, Open3D and CloudCompare show the colours; on reading,
the exact ``r g b`` fields win over it.  Files from other tools keep their
precision (float32 coordinates become the float64 of that float32; ASCII
values are parsed as float64).

Not stored: ``cameras``, ``intrinsics``, ``images`` and ``pixels`` (the
capture; a scene with a grid and no cameras is taken to be in its camera's
coordinates), and any PLY element other than ``vertex`` (e.g. faces, which
are skipped when reading).
"""

import io as _stdio
import re
import struct
import warnings
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np

from ..utils._atomic import atomic_open
from ..utils._numba import kernel
from ._formats import (
    TEXT_EXTENSIONS,
    _check_columns,
    _read_las,
    _read_npy,
    _read_s3dis,
    _read_text,
    _write_npy,
    _write_text,
)
from ._scene import (
    UNLABELLED_COLOR,
    Scene,
    _class_list,
    _index_colors,
    _label_codes,
    _label_color_index,
    class_colors,
)

__all__ = ["read_scene", "write_scene", "write_labelled_scene", "class_colors",
           "SUPPORTED_EXTENSIONS", "UNLABELLED_COLOR"]

#: File extensions :func:`read_scene` understands (besides S3DIS room folders);
#: :func:`write_scene` writes all but ``.las`` and ``.laz``.
SUPPORTED_EXTENSIONS = (".pcd", ".ply", ".xyz", ".pts", ".txt", ".npy", ".las", ".laz")
# what write_scene writes
_WRITABLE = (".pcd", ".ply", ".xyz", ".pts", ".txt", ".npy")

_CLASSES_TAG = "scenecrf_classes"
# the pixel grid of a scene in a PLY or text file (a PCD file is organised instead)
_GRID_TAG = "scenecrf_grid"
# attribute k is the field attr_<percent-encoded name k>
_ATTR_PREFIX = "attr_"

# Field-name aliases, preferred first.
_XYZ = ("x", "y", "z")
_COLOR_GROUPS = (("r", "g", "b"), ("red", "green", "blue"),
                 ("diffuse_red", "diffuse_green", "diffuse_blue"))
_PACKED_COLOR = ("rgb", "rgba")
_NORMAL_GROUPS = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))
_CAMERA = ("camera_index", "cameraIndex")
_SEGMENTS = ("segments", "segment")

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2",
              ("I", 4): "i4", ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2",
              ("U", 4): "u4", ("U", 8): "u8"}
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
              "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
              "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort",
              "i4": "int", "u4": "uint", "f4": "float", "f8": "double"}

_MAX_HEADER_LINES = 10_000
# LZF's largest expansion: a 3-byte back reference writes 264 bytes.
_LZF_MAX_RATIO = 88
# String labels take 4 bytes a character a point: refuse class names that
# would make them out of proportion to the file (a corrupt comment line).
_LABEL_BUDGET_FACTOR = 16
_LABEL_BUDGET_MIN = 64 * 2**20
_INT = re.compile(r"[+-]?[0-9]+")


# -- public API -------------------------------------------------------------------
def read_scene(path, *, remove_nonfinite=False, name=None, columns=None,
               instances_as_segments=False):
    """Read a scene from a point file or an S3DIS room folder.

    The format follows the extension: ``.pcd`` (PCL), ``.ply``, the text
    point files ``.xyz``, ``.pts`` and ``.txt``, ``.npy`` arrays, ``.las``
    and ``.laz`` (through laspy, the ``[las]`` extra); a folder is read as an
    S3DIS room.  The user guide page "Bringing your own scans" has the
    mapping of each format; in short:

    * PCD / PLY: fields by name (module docstring), e.g. the Cornell layout
      ``x y z rgb cameraIndex distance segment label``.  An organised PCD
      file (``HEIGHT`` > 1, a Kinect frame) keeps its pixel grid:
      ``grid_shape`` is ``(HEIGHT, WIDTH)`` and ``grid_index`` each point's
      pixel; its NaN points are the grid's holes, left out without
      ``remove_nonfinite``.  A file :func:`write_scene` wrote from a scene
      with a grid has it back.
    * Text: one point a line, values separated by whitespace, commas or
      semicolons; ``#`` comments.  The columns are named by ``columns``, else
      by a header line (``//x y z r g b``, CloudCompare's, or a line of
      names), else by their number: ``x y z``, then ``r g b`` if there are
      at least 6, the rest ``column_<k>`` (``.pts``: 4 or 7 values are ``x y
      z intensity [r g b]``).  A first line holding one integer is a point
      count (PTS), checked against the rows.  Colours are 0-255 if any value
      exceeds 1, else 0-1 (``metadata["color_range"]`` says which).
    * ``.npy``: a structured array (fields by name, as in PCD) or an ``(n,
      k)`` array, named like a text file without header except that 7
      columns are ``x y z r g b labels``.  Object arrays are refused (they
      would need pickle).
    * LAS / LAZ: scaled ``x y z``, 16-bit RGB divided by 65535 (by 255 when
      no value exceeds 255), ``classification`` as int labels (0, never
      classified, is unlabelled); other dimensions in
      ``metadata["extra_fields"]``.
    * An S3DIS room folder (holding ``Annotations/<class>_<k>.txt``, each
      ``x y z r g b`` with colours 0-255): the union of the annotation
      files, labelled with their class names.  ``metadata["instances"]``
      lists the files' names (``chair_1``, ...) and each point's instance id
      (its file's position there) is ``metadata["extra_fields"]["instance"]``,
      or ``segments`` with ``instances_as_segments=True``.

    Parameters
    ----------
    path : str or path-like
        A file with one of :data:`SUPPORTED_EXTENSIONS`, or an S3DIS room
        folder (or its ``Annotations`` folder).
    remove_nonfinite : bool, default=False
        Drop the points whose coordinates, colours, normals or integer
        fields hold NaN or inf (every per-point field consistently).  When
        False such points raise a ValueError.  (The holes of an organised
        PCD file are left out either way; the points dropped become holes
        of its grid.)
    name : str, default=None
        The scene's name; the file name without extension (the folder's
        name for S3DIS) by default.
    columns : sequence of str, default=None
        Text files and plain ``.npy`` arrays only: the name of every column,
        e.g. ``("x", "y", "z", "r", "g", "b", "label")``.  Names map to
        Scene fields as PCD field names do (``label``: 0 is unlabelled;
        ``labels``: as stored, -1 unlabelled; ``nx ny nz``, ``segments``,
        ``attr_<name>``...); others go to ``metadata["extra_fields"]``.
    instances_as_segments : bool, default=False
        S3DIS folders only: the instance ids become the ``segments``.

    Returns
    -------
    scene : Scene
        With ``grid_shape`` and ``grid_index`` for an organised file, and
        ``metadata`` holding ``path``, ``format`` (e.g. ``"pcd
        binary"``), and when present ``classes``, ``distance``,
        ``extra_fields``, ``n_removed_nonfinite``, ``color_range``,
        ``columns`` (text and ``.npy``: the names given to the columns) and
        ``instances`` (S3DIS).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    OSError
        If the file cannot be read (permissions, I/O errors).
    ImportError
        For ``.las`` / ``.laz`` without laspy (or lazrs for LAZ): install the
        ``[las]`` extra.
    ValueError
        If the extension is not supported, or the file is corrupt: bad
        header, counts that disagree (``POINTS`` and ``WIDTH x HEIGHT``,
        the header and the compressed block, a PTS count and its rows, a LAS
        header and its points) or that the data cannot hold, fewer data than
        declared, non-numeric values, a row of another width than the rows
        before, integers outside their field's type, colours outside their
        range, no points, or non-finite points without
        ``remove_nonfinite``; an S3DIS folder without ``Annotations``; an
        option given for a format it does not apply to.  The message names
        the file, and the counts or the field and first bad row (text files:
        the 1-based line).  No other exception comes out of a bad file.

    Examples
    --------
    >>> import tempfile, os
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import Scene
    >>> from sklearn_scenecrf.pointcloud import read_scene, write_scene
    >>> s = Scene(np.arange(6.0).reshape(2, 3), labels=np.array(["wall", "floor"]))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     t = read_scene(write_scene(s, os.path.join(d, "s.pcd")))
    >>> t.labels.tolist(), bool(np.array_equal(t.points, s.points))
    (['wall', 'floor'], True)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with open(os.path.join(d, "s.xyz"), "w") as fh:
    ...         _ = fh.write("0 0 0 255 0 0 1\\n1 0 0 0 0 255 2\\n")
    ...     t = read_scene(os.path.join(d, "s.xyz"),
    ...                    columns=("x", "y", "z", "r", "g", "b", "labels"))
    >>> t.colors.tolist(), t.labels.tolist(), t.metadata["color_range"]
    ([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [1, 2], '0-255')
    """
    path = _as_path(path)
    if not isinstance(remove_nonfinite, (bool, np.bool_)):
        raise TypeError(f"remove_nonfinite must be True or False, got {remove_nonfinite!r}")
    if not isinstance(instances_as_segments, (bool, np.bool_)):
        raise TypeError(f"instances_as_segments must be True or False, got "
                        f"{instances_as_segments!r}")
    if name is not None and not isinstance(name, str):
        raise TypeError(f"name must be a str or None, got {type(name).__name__}")
    if columns is not None:
        columns = _check_columns(columns)
    if path.is_dir() and path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        ext = "s3dis"
    elif not path.suffix and not path.exists():
        raise FileNotFoundError(f"no such point-cloud file or S3DIS room folder: {path}")
    else:
        ext = _check_extension(path)
        if not path.is_file():
            if path.exists():
                raise ValueError(f"{path}: is not a file")
            raise FileNotFoundError(f"no such point-cloud file: {path}")
    if columns is not None and ext not in TEXT_EXTENSIONS + (".npy",):
        raise ValueError(f"{path}: columns= applies to {', '.join(TEXT_EXTENSIONS)} and .npy "
                         "files only")
    if instances_as_segments and ext != "s3dis":
        raise ValueError(f"{path}: instances_as_segments=True applies to S3DIS room folders "
                         "only")
    if name is None:
        name = path.stem if ext != "s3dis" else (
            path.parent.name if path.name == "Annotations" else path.name)
    if ext in (".pcd", ".ply"):
        raw = path.read_bytes()
        if not raw or raw.isspace():
            raise ValueError(f"{path}: the file is empty")
        # A float32 signalling NaN (a flipped bit) warns "invalid value" when widened; it
        # is a NaN like any other here, handled as such.
        with np.errstate(invalid="ignore"):
            layout = None
            if ext == ".pcd":
                cols, kinds, comments, fmt, layout = _read_pcd(path, raw)
            else:
                cols, kinds, comments, fmt = _read_ply(path, raw)
            return _scene_from_columns(path, cols, kinds, comments, fmt, size=len(raw),
                                       remove_nonfinite=remove_nonfinite, name=name,
                                       layout=layout)
    if ext == "s3dis":
        cols, comments, fmt, more = _read_s3dis(path,
                                                instances_as_segments=instances_as_segments)
        size = 0  # labels are class names there, not codes to keep in proportion
    else:
        size = path.stat().st_size
        if ext in TEXT_EXTENSIONS:
            cols, comments, fmt, more = _read_text(path, columns=columns)
        elif ext == ".npy":
            cols, comments, fmt, more = _read_npy(path, columns=columns)
        else:
            cols, comments, fmt, more = _read_las(path)
    kinds = {f: np.asarray(v).dtype for f, v in cols.items()}
    with np.errstate(invalid="ignore"):
        return _scene_from_columns(path, cols, kinds, comments, fmt, size=max(size, 1),
                                   remove_nonfinite=remove_nonfinite, name=name,
                                   more_metadata=more)


def write_scene(scene, path, *, colors=None, binary=True):
    """Write every per-point field of a scene to a PCD, PLY, text or ``.npy`` file.

    Points, colours, normals, ``camera_index``, ``segments``, ``labels``
    and ``attributes`` (one field ``attr_<name>`` each, 0/1) are written so
    that :func:`read_scene` gives back equal arrays; ``metadata["distance"]``
    and ``metadata["extra_fields"]`` too, and the pixel grid
    (``grid_shape``, ``grid_index``): a ``.pcd`` file is then organised
    (``HEIGHT x WIDTH`` rows, NaN at the holes, as PCL writes a Kinect
    frame), PLY and text files get a ``grid_index`` field and a
    ``scenecrf_grid HEIGHT WIDTH`` comment, and ``.npy`` files leave it out
    with a warning.  String labels are written as int
    codes plus a ``scenecrf_classes`` header comment (module docstring), or
    as strings in ``.npy``.

    * ``.xyz``, ``.txt``: a ``# created by ...`` comment, the class comment,
      a ``//x y z r g b nx ny nz camera_index segments labels ...`` line
      naming the columns, then one point a line, floats as the shortest
      decimal that reads back to the same float64 (colours as floats in [0,
      1]).  ``.pts`` is the same after a first line holding the point count.
    * ``.npy``: one structured array, a field a column (float64 ``x y z r g
      b nx ny nz``, int32 ``camera_index segments``, ``labels`` as int32 or
      as strings), read back with ``allow_pickle=False``.

    Parameters
    ----------
    scene : Scene
    path : str or path-like
        Ending in ``.pcd``, ``.ply``, ``.xyz``, ``.pts``, ``.txt`` or
        ``.npy``; overwritten if it exists.  (LAS/LAZ are read, not written.)
    colors : array-like of shape (n_points, 3), default=None
        Colours to write instead of ``scene.colors`` (floats in [0, 1] or
        uint8), e.g. colours by class.
    binary : bool, default=True
        PCD ``DATA binary`` / PLY ``binary_little_endian``; else ASCII.
        Text files are always text and ``.npy`` always binary.

    Returns
    -------
    path : pathlib.Path

    Raises
    ------
    ValueError
        If a value does not fit the type of its field (labels, segments or
        camera indices beyond int32, an extra field's value beyond the type
        written), or ``colors`` lie outside [0, 1]; the message names the
        file, the field and the first bad row.  Nothing is written then.

    Notes
    -----
    The write is atomic: the file is written beside ``path`` under a
    temporary name and renamed over ``path`` once complete, so ``path``
    holds either its old content or the whole new file, never a part.

    Examples
    --------
    >>> import tempfile, os
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import Scene
    >>> from sklearn_scenecrf.pointcloud import read_scene, write_scene
    >>> s = Scene(np.random.default_rng(0).random((5, 3)), segments=[0, 0, 1, 1, -1])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     t = read_scene(write_scene(s, os.path.join(d, "s.ply"), binary=False))
    >>> bool(np.array_equal(t.points, s.points)), t.segments.tolist(), t.colors
    (True, [0, 0, 1, 1, -1], None)
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    scene.validate()  # a field changed in place would otherwise be written as it is
    path = _as_path(path)
    if not isinstance(binary, (bool, np.bool_)):
        raise TypeError(f"binary must be True or False, got {binary!r}")
    ext = _check_extension(path, writing=True)
    n = scene.n_points
    if colors is not None:
        colors = np.asarray(colors)
        if colors.dtype == np.uint8:
            colors = colors / 255.0
        colors = np.asarray(colors, dtype=float)
        if colors.shape != (n, 3):
            raise ValueError(f"colors must have shape ({n}, 3), got {colors.shape}")
        bad = ~(np.isfinite(colors) & (colors >= 0) & (colors <= 1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{path}: colors must be finite and lie in [0, 1] (uint8 "
                             f"colours: pass a uint8 array); row {i} holds "
                             f"{colors[i].tolist()}")
    else:
        colors = scene.colors

    # (name, array of shape (n,) or (n, count), numpy type code) in file order.
    columns = [(a, scene.points[:, i], "f8") for i, a in enumerate(_XYZ)]
    if colors is not None:
        if ext == ".pcd":
            # Packed float32 rgb for PCL-aware viewers, exact floats for us.
            columns.append(("rgb", _pack_rgb(colors), "f4"))
        elif ext == ".ply":
            # 8-bit red green blue for other viewers (Open3D, MeshLab and CloudCompare
            # take double colours for 0-255 ones: near black), exact floats for us as
            # r g b, which read_scene prefers
            columns += [(a, np.round(255 * colors[:, i]), "u1")
                        for i, a in enumerate(_COLOR_GROUPS[1])]
        columns += [(a, colors[:, i], "f8") for i, a in enumerate(_COLOR_GROUPS[0])]
    if scene.normals is not None:
        names = _NORMAL_GROUPS[0] if ext == ".pcd" else _NORMAL_GROUPS[1]
        columns += [(a, scene.normals[:, i], "f8") for i, a in enumerate(names)]
    for key, value in (("camera_index", scene.camera_index), ("segments", scene.segments)):
        if value is not None:
            columns.append((key, value, "i4"))
    classes = None
    if scene.labels is not None:
        if scene.labels.dtype.kind in "US" and ext == ".npy":
            labels = scene.labels.astype(str)
            columns.append(("labels", labels, labels.dtype.str))
        elif scene.labels.dtype.kind in "US":
            classes = _class_list(scene.labels, scene.metadata.get("classes"))
            columns.append(("labels", _label_codes(scene.labels, classes), "i4"))
        else:
            columns.append(("labels", scene.labels, "i4"))
    if scene.attributes is not None:
        columns += [(_ATTR_PREFIX + quote(a, safe=""), scene.attributes[:, j], "u1")
                    for j, a in enumerate(scene.attribute_names)]
    comments = ["created by sklearn-scenecrf"]
    grid = scene.grid_shape
    if grid is not None and ext == ".npy":
        warnings.warn(f"{path}: the scene's grid (grid_shape, grid_index) is not written: .npy "
                      "files have no room for it (PCD, PLY and text files keep it)",
                      stacklevel=2)
        grid = None
    elif grid is not None and ext != ".pcd":
        columns.append(("grid_index", scene.grid_index, "i4"))
        comments.append(f"{_GRID_TAG} {grid[0]} {grid[1]}")
    columns += _metadata_columns(scene, ext, grid_taken=grid is not None)
    # Every value must fit its field's type (no wraparound), checked before writing.
    columns = [(f, _fit(path, f, v, c), c) for f, v, c in columns]
    rows = n
    if grid is not None and ext == ".pcd":  # organised: a row a pixel, NaN at the holes
        rows = grid[0] * grid[1]
        columns = [(f, _on_grid(f, v, scene.grid_index, rows), c) for f, v, c in columns]

    if classes is not None:
        comments.append(" ".join([_CLASSES_TAG] + [quote(str(c), safe="") for c in classes]))
    with atomic_open(path, "wb") as fh:  # the old file stays until the new one is whole
        if ext == ".pcd":
            _write_pcd(fh, rows, columns, comments, binary,
                       layout=(1, n) if grid is None else grid)
        elif ext == ".ply":
            _write_ply(fh, n, columns, comments, binary)
        elif ext == ".npy":
            _write_npy(fh, n, columns)
        else:
            _write_text(fh, n, columns, comments, count_line=ext == ".pts")
    return path


def write_labelled_scene(scene, path, labels_per_point=None, *, classes=None, binary=True):
    """Write a scene coloured by class, with the labels stored as a field.

    For viewing predictions or ground truth in any point-cloud viewer.  The
    file holds everything :func:`write_scene` writes, except that the colours
    are the class colours (:func:`class_colors`; :data:`UNLABELLED_COLOR` for
    unlabelled points) and the labels are ``labels_per_point``.

    Parameters
    ----------
    scene : Scene
    path : str or path-like
        Ending in ``.pcd`` or ``.ply``.
    labels_per_point : array-like of shape (n_points,), default=None
        Labels to write (e.g. predictions); ``scene.labels`` by default.
    classes : sequence, default=None
        Every class, in colour order: class ``classes[k]`` gets colour ``k``.
        Pass the same list for several files to colour them alike.  By
        default int labels ``k >= 0`` get colour ``k`` and string labels are
        coloured in the order of ``scene.metadata["classes"]`` (when it holds
        them all) or sorted.
    binary : bool, default=True

    Returns
    -------
    path : pathlib.Path

    Examples
    --------
    >>> import tempfile, os
    >>> import numpy as np
    >>> from sklearn_scenecrf.pointcloud import Scene
    >>> from sklearn_scenecrf.pointcloud import read_scene, write_labelled_scene
    >>> s = Scene(np.random.default_rng(0).random((4, 3)))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     t = read_scene(write_labelled_scene(s, os.path.join(d, "p.ply"),
    ...                                         ["wall", "floor", "wall", ""]))
    >>> t.labels.tolist(), t.metadata["classes"]
    (['wall', 'floor', 'wall', ''], ['floor', 'wall'])
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    labels = scene.labels if labels_per_point is None else labels_per_point
    if labels is None:
        raise ValueError("the scene has no labels: pass labels_per_point")
    labelled = scene.replace(labels=labels)  # validates length and type
    labels = labelled.labels
    is_str = labels.dtype.kind in "US"
    index, classes = _label_color_index(labels, classes, scene.metadata.get("classes"))
    colors = _index_colors(index)
    metadata = dict(scene.metadata)
    if is_str:
        metadata["classes"] = list(classes)
    return write_scene(labelled.replace(metadata=metadata), path, colors=colors, binary=binary)


# -- reading ----------------------------------------------------------------------
def _as_path(path):
    if not isinstance(path, (str, bytes)) and not hasattr(path, "__fspath__"):
        raise TypeError(f"path must be a str or path-like, got {type(path).__name__}")
    return Path(path.decode() if isinstance(path, bytes) else path)


def _check_extension(path, writing=False):
    ext = path.suffix.lower()
    if writing and ext not in _WRITABLE:
        why = " (read only)" if ext in SUPPORTED_EXTENSIONS else ""
        raise ValueError(f"{path}: unsupported point-cloud extension {path.suffix!r} for "
                         f"writing{why}; write_scene writes: {', '.join(_WRITABLE)}")
    if ext not in SUPPORTED_EXTENSIONS:
        raise ValueError(f"{path}: unsupported point-cloud extension {path.suffix!r}; "
                         f"supported: {', '.join(SUPPORTED_EXTENSIONS)}, or an S3DIS room "
                         "folder")
    return ext


def _header_lines(path, raw, kind, stop):
    """Yield ``(line, end)`` for the header, ``end`` the offset after the line.

    Stops after the line for which ``stop(line)`` holds; raises if the header
    never ends (garbage or truncated file).
    """
    pos = 0
    for _ in range(_MAX_HEADER_LINES):
        end = raw.find(b"\n", pos)
        if end < 0:
            end = len(raw) - 1  # last line without newline: accept if it ends the header
        try:
            line = raw[pos:end + 1].decode("ascii").strip()
        except UnicodeDecodeError:
            raise ValueError(f"{path}: bad {kind} header: non-text bytes in line "
                             f"{raw[pos:end + 1][:40]!r}") from None
        yield line, end + 1
        if stop(line):
            return
        if end + 1 >= len(raw):
            break
        pos = end + 1
    raise ValueError(f"{path}: bad {kind} header: it never ends "
                     f"(no {'DATA' if kind == 'PCD' else 'end_header'} line)")


def _read_pcd(path, raw):
    head = {}
    comments = []
    keys = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
            "VIEWPOINT", "POINTS", "DATA"}
    offset = 0
    is_data = lambda s: s.split(" ", 1)[0].upper() == "DATA"  # noqa: E731
    for line, offset in _header_lines(path, raw, "PCD", is_data):  # noqa: B007 - read after
        if not line:
            continue
        if line.startswith("#"):
            comments.append(line[1:].strip())
            continue
        key, _, rest = line.partition(" ")
        if key.upper() not in keys:
            raise ValueError(f"{path}: bad PCD header: unexpected line {line[:60]!r}")
        head[key.upper()] = rest.split()

    def ints(key, default=None):
        if key not in head:
            if default is None:
                raise ValueError(f"{path}: bad PCD header: no {key} line")
            return default
        if not all(_INT.fullmatch(t) for t in head[key]):
            raise ValueError(f"{path}: bad PCD header: {key} {' '.join(head[key])[:60]!r} "
                             "is not integers")
        return [int(t) for t in head[key]]

    def one(key, default=None):
        v = ints(key, None if default is None else [default])
        if len(v) != 1 or v[0] < 0:
            raise ValueError(f"{path}: bad PCD header: {key} {' '.join(head[key])[:60]!r} "
                             "is not one integer >= 0")
        return v[0]

    if "FIELDS" not in head or not head["FIELDS"]:
        raise ValueError(f"{path}: bad PCD header: no FIELDS line")
    names = head["FIELDS"]
    sizes = ints("SIZE")
    types = head.get("TYPE")
    counts = ints("COUNT", [1] * len(names))
    if types is None:
        raise ValueError(f"{path}: bad PCD header: no TYPE line")
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise ValueError(f"{path}: bad PCD header: {len(names)} FIELDS but {len(sizes)} SIZE, "
                         f"{len(types)} TYPE and {len(counts)} COUNT entries")
    height = one("HEIGHT", 1)
    if "WIDTH" in head:
        width = one("WIDTH")
        n = one("POINTS", width * height)
        if n != width * height:  # PCL refuses these files too
            raise ValueError(f"{path}: bad PCD header: POINTS {n} is not WIDTH x HEIGHT = "
                             f"{width} x {height} = {width * height}")
    else:
        n = one("POINTS")
    fmt = head["DATA"][0].lower() if head["DATA"] else ""
    dtypes = []
    for f, t, s, c in zip(names, types, sizes, counts):
        code = _PCD_TYPES.get((t.upper(), s))
        if code is None or c < 1:
            raise ValueError(f"{path}: bad PCD header: field {f!r} has TYPE {t} SIZE {s} "
                             f"COUNT {c}")
        dtypes.append(code)
    # PCL pads records with fields named "_"; give them unique names to drop.
    names = [f"__pad{i}" if f == "_" else f for i, f in enumerate(names)]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: bad PCD header: repeated field names in {names}")
    if n <= 0:
        raise ValueError(f"{path}: the PCD file holds 0 points")

    if fmt == "ascii":
        cols = _parse_ascii(path, raw[offset:], n, names, dtypes, counts, exact_rows=True)
    elif fmt == "binary":
        record_size = sum(s * c for s, c in zip(sizes, counts))
        _check_room(path, n, record_size, len(raw) - offset)
        extra = len(raw) - offset - n * record_size
        if extra >= record_size:  # room for more records: a count or size is wrong
            raise ValueError(f"{path}: bad PCD header: it declares {n} points of "
                             f"{record_size} bytes ({n * record_size} bytes), but the data "
                             f"holds {len(raw) - offset} bytes, room for "
                             f"{(len(raw) - offset) // record_size} points")
        record = np.dtype([(f, "<" + d, (c,)) if c > 1 else (f, "<" + d)
                           for f, d, c in zip(names, dtypes, counts)])
        cols = _parse_binary(path, raw, offset, n, record)
    elif fmt == "binary_compressed":
        cols = _read_compressed_pcd(path, raw, offset, n, names, dtypes, counts)
    else:
        raise ValueError(f"{path}: bad PCD header: DATA {fmt!r} is not ascii, binary or "
                         "binary_compressed")
    cols = {f: v for f, v in cols.items() if not f.startswith("__pad")}
    kinds = {f: np.dtype(d) for f, d in zip(names, dtypes)}
    # (HEIGHT, WIDTH): the grid of an organised cloud (HEIGHT > 1), as stored
    layout = (height, width) if "WIDTH" in head else (1, n)
    return cols, kinds, comments, f"pcd {fmt}", layout


def _check_room(path, n, record_size, available):
    """Refuse ``n`` binary records of ``record_size`` bytes that ``available`` cannot hold."""
    needed = n * record_size  # Python ints: no overflow, whatever the header says
    available = max(available, 0)
    if available < needed:
        raise ValueError(f"{path}: truncated: the header declares {n} points of "
                         f"{record_size} bytes ({needed} bytes), the data holds "
                         f"{available} bytes ({available // record_size} points)")


def _parse_ascii(path, data, n, names, dtypes, counts, exact_rows, skip_rows=0):
    """Columns from whitespace-separated rows (numpy's C parser, no Python loop)."""
    width = int(sum(counts))
    if not data.strip():
        raise ValueError(f"{path}: truncated: the header declares {n} points, "
                         "but there are no data rows")
    # Each value takes at least a byte, each skipped line its newline: refuse a
    # count the file cannot hold before numpy allocates anything for it.  (A
    # tighter bound, two bytes a value, would preempt loadtxt's better messages
    # for a short row.)
    least = skip_rows + n * width
    if least > len(data):
        lines = data.count(b"\n") + (not data.endswith(b"\n"))
        raise ValueError(f"{path}: truncated: the header declares {n} points of {width} "
                         f"values{f' after {skip_rows} other rows' if skip_rows else ''}, "
                         f"at least {least} bytes of text, but the data holds {len(data)} "
                         f"bytes in {lines} lines")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no data" / blank-line warnings: we check below
        try:
            table = np.loadtxt(_stdio.StringIO(data.decode("latin-1")), dtype=np.float64,
                               ndmin=2, comments="#", skiprows=skip_rows,
                               max_rows=n + 1 if exact_rows else n)
        except ValueError as exc:
            raise ValueError(f"{path}: bad ASCII data: {exc}") from None
    if len(table) == 0:
        raise ValueError(f"{path}: truncated: the header declares {n} points, "
                         "but there are no data rows")
    if table.shape[1] != width:
        raise ValueError(f"{path}: bad ASCII data: rows hold {table.shape[1]} values, "
                         f"the header declares {width}")
    if len(table) < n:
        raise ValueError(f"{path}: truncated: the header declares {n} points, "
                         f"the data has {len(table)} rows")
    if len(table) > n:
        raise ValueError(f"{path}: bad ASCII data: more data rows than the {n} points "
                         "the header declares")
    cols = {}
    start = 0
    for f, d, c in zip(names, dtypes, counts):
        v = table[:, start] if c == 1 else table[:, start:start + c]
        start += c
        d = np.dtype(d)
        if f in _PACKED_COLOR and d.kind == "f":
            v = _ascii_packed_bits(v)
        elif d.kind in "iu":
            # NaN / inf rows stay float (dropped with remove_nonfinite); every other
            # value must be an integer of the declared type: no silent wraparound.
            finite = np.isfinite(v)
            bad = _out_of_range(np.where(finite, v, 0), d)
            if bad.any() and not f.startswith("__pad"):
                raise _range_error(path, f, v, d, bad, "bad ASCII data in")
            if finite.all():
                v = v.astype(d)
        # Floats stay float64: the text is the value (no rounding to float32).
        cols[f] = v
    return cols


def _ascii_packed_bits(v):
    """The uint32 bits of an ASCII ``rgb`` column declared ``TYPE F``.

    Old PCL (the Cornell files) prints the float32 itself (a tiny number
    such as ``2.3418052e-38``); PCL >= 1.8 prints its bits as an unsigned
    integer, because opaque colours are NaN as floats.  A packed float is
    never an integer >= 1, so integral values are taken as the bits.
    """
    as_int = np.isfinite(v) & (v == np.round(v)) & (v >= 0) & (v < 2.0 ** 32)
    with np.errstate(over="ignore", invalid="ignore"):
        float_bits = v.astype(np.float32).view(np.uint32)
    return np.where(as_int, np.where(as_int, v, 0).astype(np.uint32), float_bits)


def _parse_binary(path, raw, offset, n, record):
    _check_room(path, n, record.itemsize, len(raw) - offset)
    arr = np.frombuffer(raw, dtype=record, count=n, offset=offset)
    # Copy to owned, native-endian arrays (frombuffer views are read-only).
    return {f: arr[f].astype(arr[f].dtype.newbyteorder("="), copy=True) for f in record.names}


def _read_compressed_pcd(path, raw, offset, n, names, dtypes, counts):
    """Columns of ``DATA binary_compressed``: every count checked, then LZF-decoded.

    The data is two little-endian uint32 (compressed and decompressed size),
    then the LZF block, which decompresses to the fields one after the other
    (all x, then all y, ...), PCL's padding fields ``_`` left out.
    """
    fields = [(f, d, c) for f, d, c in zip(names, dtypes, counts) if not f.startswith("__pad")]
    record = sum(np.dtype(d).itemsize * c for _, d, c in fields)
    declared = n * record
    available = len(raw) - offset
    if available < 8:
        raise ValueError(f"{path}: truncated binary_compressed data: {max(available, 0)} "
                         "bytes after the header, not even the 8 bytes of the block's sizes")
    compressed, decompressed = struct.unpack_from("<II", raw, offset)
    if decompressed != declared:
        raise ValueError(f"{path}: corrupt binary_compressed data: the header declares {n} "
                         f"points of {record} bytes ({declared} bytes), but the compressed "
                         f"block says it decompresses to {decompressed} bytes "
                         f"({decompressed / record:g} points)")
    if compressed > available - 8:
        raise ValueError(f"{path}: truncated binary_compressed data: the compressed block "
                         f"declares {compressed} bytes, the file holds {available - 8}")
    if decompressed > _LZF_MAX_RATIO * compressed:
        raise ValueError(f"{path}: corrupt binary_compressed data: {compressed} compressed "
                         f"bytes cannot decompress to {decompressed} (LZF expands at most "
                         f"{_LZF_MAX_RATIO} times)")
    buf = _lzf_decompress(path, raw, offset + 8, compressed, decompressed)
    cols = {}
    start = 0
    for f, d, c in fields:
        v = np.frombuffer(buf, dtype="<" + d, count=n * c, offset=start)
        start += v.nbytes
        v = v.astype(np.dtype(d), copy=True)
        cols[f] = v.reshape(n, c) if c > 1 else v
    return cols


def _lzf_decompress(path, src, start, length, size):
    """:func:`_lzf_decompress_python`'s bytes, by a numba kernel where numba imports.

    The kernel checks every read and copy too; on a corrupt block it stops, and the
    Python decoder runs to say what is wrong, and where, in the same words.
    """
    compiled = _lzf_kernel()
    if compiled is not None:
        out = np.empty(size, np.uint8)
        ok = compiled(np.frombuffer(src, np.uint8, count=length, offset=start), out)
        if ok:
            return out.tobytes()
    return _lzf_decompress_python(path, src, start, length, size)


def _lzf_kernel():
    """The compiled LZF decoder (``(src, out) -> bool``: whether ``src`` decodes to
    exactly ``len(out)`` bytes), or None without numba."""
    return kernel(_lzf_decode)


def _lzf_decode(src, out):
    ip, op, end, size = 0, 0, len(src), len(out)
    while ip < end:
        ctrl = np.int64(src[ip])
        ip += 1
        if ctrl < 32:
            k = ctrl + 1
            if ip + k > end or op + k > size:
                return False
            for t in range(k):
                out[op + t] = src[ip + t]
            ip += k
            op += k
        else:
            k = ctrl >> 5
            if k == 7:
                if ip >= end:
                    return False
                k += np.int64(src[ip])
                ip += 1
            if ip >= end:
                return False
            back = ((ctrl & 31) << 8) + np.int64(src[ip]) + 1
            ip += 1
            k += 2
            if back > op or op + k > size:
                return False
            for t in range(k):  # byte by byte: an overlapping copy repeats
                out[op + t] = out[op - back + t]
            op += k
    return op == size


def _lzf_decompress_python(path, src, start, length, size):
    """Decompress the LZF block ``src[start:start + length]``, which must give ``size`` bytes.

    liblzf's format: a control byte below 32 starts a run of ``ctrl + 1``
    literal bytes; above, its top 3 bits (7: plus the next byte) are the
    length - 2 of a copy from ``((ctrl & 31) << 8) + next byte + 1`` bytes
    back in the output.  Every read and copy is bounds-checked.
    """
    out = bytearray()
    ip, end = start, start + length

    def corrupt(why):
        return ValueError(f"{path}: corrupt binary_compressed data: {why} at byte "
                          f"{ip - start} of the {length}-byte compressed block")

    while ip < end:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:
            k = ctrl + 1
            if ip + k > end:
                raise corrupt(f"a literal run of {k} bytes goes past the end")
            out += src[ip:ip + k]
            ip += k
        else:
            k = ctrl >> 5
            if k == 7:
                if ip >= end:
                    raise corrupt("the block ends inside a back reference")
                k += src[ip]
                ip += 1
            if ip >= end:
                raise corrupt("the block ends inside a back reference")
            back = ((ctrl & 31) << 8) + src[ip] + 1
            ip += 1
            k += 2
            if back > len(out):
                raise corrupt(f"a back reference {back} bytes back, before the start")
            ref = len(out) - back
            if back >= k:
                out += out[ref:ref + k]
            else:  # overlapping copy: the last ``back`` bytes repeat
                out += (bytes(out[ref:]) * (k // back + 1))[:k]
        if len(out) > size:
            raise corrupt(f"the output runs past the declared {size} bytes")
    if len(out) != size:
        raise ValueError(f"{path}: corrupt binary_compressed data: the block decompresses to "
                         f"{len(out)} bytes, the header declares {size}")
    return bytes(out)


def _read_ply(path, raw):
    if not raw.startswith(b"ply"):
        raise ValueError(f"{path}: bad PLY header: the file does not start with 'ply'")
    fmt = None
    comments = []
    elements = []  # [name, count, [(prop, dtype code or None for a list)]]
    offset = 0
    for i, (line, offset) in enumerate(_header_lines(path, raw, "PLY",  # noqa: B007
                                                     lambda s: s == "end_header")):
        toks = line.split()
        if i == 0:
            if line != "ply":
                raise ValueError(f"{path}: bad PLY header: first line {line[:60]!r}")
            continue
        if not toks or toks[0] == "end_header":
            continue
        bad = ValueError(f"{path}: bad PLY header: unexpected line {line[:60]!r}")
        if toks[0] == "comment":
            comments.append(line[len("comment"):].strip())
        elif toks[0] == "obj_info":
            pass
        elif toks[0] == "format":
            if len(toks) != 3 or toks[1] not in ("ascii", "binary_little_endian",
                                                 "binary_big_endian"):
                raise bad
            fmt = toks[1]
        elif toks[0] == "element":
            if len(toks) != 3 or not _INT.fullmatch(toks[2]) or toks[2][0] in "+-":
                raise bad
            elements.append([toks[1], int(toks[2]), []])
        elif toks[0] == "property":
            if not elements:
                raise bad
            if len(toks) == 5 and toks[1] == "list":
                elements[-1][2].append((toks[4], None))
            elif len(toks) == 3 and toks[1] in _PLY_TYPES:
                elements[-1][2].append((toks[2], _PLY_TYPES[toks[1]]))
            else:
                raise bad
        else:
            raise bad
    if fmt is None:
        raise ValueError(f"{path}: bad PLY header: no format line")
    names_ = [e[0] for e in elements]
    if "vertex" not in names_:
        raise ValueError(f"{path}: bad PLY header: no vertex element")
    iv = names_.index("vertex")
    _, n, props = elements[iv]
    if n <= 0:
        raise ValueError(f"{path}: the PLY file holds 0 points")
    if not props:
        raise ValueError(f"{path}: bad PLY header: the vertex element has no properties")
    if any(d is None for _, d in props):
        raise ValueError(f"{path}: PLY vertex list properties are not supported")
    names = [p for p, _ in props]
    dtypes = [d for _, d in props]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: bad PLY header: repeated vertex properties in {names}")
    before = elements[:iv]
    if fmt == "ascii":
        # One line per element instance: skip the elements before the vertices.
        cols = _parse_ascii(path, raw[offset:], n, names, dtypes, [1] * len(names),
                            exact_rows=False, skip_rows=sum(e[1] for e in before))
    else:
        if any(d is None for e in before for _, d in e[2]):
            raise ValueError(f"{path}: binary PLY with list properties before the vertex "
                             "element is not supported")
        order = "<" if fmt == "binary_little_endian" else ">"
        for e in before:  # sizes as Python ints: a huge count cannot overflow
            offset += e[1] * sum(np.dtype(d).itemsize for _, d in e[2])
        record = np.dtype([(p, order + d) for p, d in zip(names, dtypes)])
        cols = _parse_binary(path, raw, offset, n, record)
    kinds = {f: np.dtype(d) for f, d in zip(names, dtypes)}
    return cols, kinds, comments, f"ply {fmt}"


def _scene_from_columns(path, cols, kinds, comments, fmt, *, size, remove_nonfinite, name,
                        more_metadata=None, layout=None):
    """Interpret named per-point columns as a Scene (see the module docstring).

    ``size`` is the file's size in bytes, to keep the string labels in proportion;
    ``more_metadata`` goes into the scene's metadata; ``layout`` is a PCD file's
    ``(HEIGHT, WIDTH)``, a grid when ``HEIGHT > 1``.
    """
    missing = [a for a in _XYZ if a not in cols]
    if missing:
        raise ValueError(f"{path}: no {' '.join(missing)} field(s); fields: {' '.join(cols)}")
    used = set(_XYZ)
    n = len(cols["x"])
    per_point = {"points": np.column_stack([cols[a] for a in _XYZ]).astype(float)}

    group = next((g for g in _COLOR_GROUPS if all(a in cols for a in g)), None)
    if group is not None:
        c = np.column_stack([cols[a] for a in group]).astype(float)
        kind = kinds[group[0]]
        if kind.kind in "iu":
            c = c / np.iinfo(kind).max  # uchar 0-255 -> [0, 1]
        per_point["colors"] = c
        used.update(group)
        # redundant 8-bit copies (a PLY of write_scene has red green blue beside r g b)
        used.update(a for a in _PACKED_COLOR if a in cols)
        used.update(a for g in _COLOR_GROUPS[1:] for a in g if a in cols)
    else:
        packed = next((a for a in _PACKED_COLOR if a in cols), None)
        if packed is not None:
            per_point["colors"] = _unpack_rgb(cols[packed])
            used.add(packed)
    group = next((g for g in _NORMAL_GROUPS if all(a in cols for a in g)), None)
    if group is not None:
        per_point["normals"] = np.column_stack([cols[a] for a in group]).astype(float)
        used.update(group)
    source = {}  # Scene field -> the file's field, for the messages
    for key, aliases in (("camera_index", _CAMERA), ("segments", _SEGMENTS)):
        a = next((a for a in aliases if a in cols), None)
        if a is not None:
            per_point[key] = cols[a]
            source[key] = a
            used.add(a)

    classes = None
    for c in comments:
        toks = c.split()
        if toks and toks[0] == _CLASSES_TAG:
            classes = [unquote(t) for t in toks[1:]]
    if "labels" in cols:
        labels = cols["labels"]
        used.add("labels")
        source["labels"] = "labels"
    elif "label" in cols:
        labels = cols["label"]
        used.add("label")
        source["labels"] = "label"
        if np.issubdtype(labels.dtype, np.integer):
            _check_int64(path, "label", labels)  # a uint64 beyond int64 would wrap
            labels = labels.astype(np.int64)
        labels = np.where(labels == 0, -1, labels)  # Cornell/PCL/ScanNet: 0 = unlabelled
    else:
        labels = None
    if labels is not None:
        per_point["labels"] = labels
    attr_fields = [f for f in cols if f.startswith(_ATTR_PREFIX) and np.ndim(cols[f]) == 1]
    if attr_fields:
        per_point["attributes"] = np.column_stack([cols[f] for f in attr_fields])
        used.update(attr_fields)

    grid_shape = None
    organised = layout is not None and layout[0] > 1
    if organised:  # the rows are the pixels, row after row
        grid_shape = tuple(layout)
        per_point["grid_index"] = np.arange(n, dtype=np.int64)
    else:
        grid_shape = _grid_comment(path, comments)
        if grid_shape is not None:
            if "grid_index" not in cols:
                raise ValueError(f"{path}: the {_GRID_TAG} comment needs a grid_index field")
            per_point["grid_index"] = cols["grid_index"]
            source["grid_index"] = "grid_index"
            used.add("grid_index")
    extra = {f: v for f, v in cols.items() if f not in used}
    if organised:
        # A pixel without a point (any coordinate NaN, as PCL writes them) is a hole of
        # the grid, not a bad point: it is left out whatever remove_nonfinite says.
        hole = ~np.isfinite(per_point["points"]).all(axis=1)
        if hole.all():
            raise ValueError(f"{path}: every pixel of the {layout[0]} x {layout[1]} organised "
                             "cloud is a hole (NaN coordinates): no points")
        if hole.any():
            per_point = {k: v[~hole] for k, v in per_point.items()}
            extra = {k: v[~hole] for k, v in extra.items()}
            n = len(per_point["points"])

    # Non-finite rows: the float fields, and ASCII int fields that failed to cast.
    bad = np.zeros(n, bool)
    for v in per_point.values():
        if v.dtype.kind == "f":
            bad |= ~np.isfinite(v.reshape(n, -1)).all(axis=1)
    n_bad = int(bad.sum())
    if n_bad:
        if not remove_nonfinite:
            raise ValueError(f"{path}: {n_bad} of {n} points hold NaN or inf (coordinates, "
                             "colours, normals or integer fields); pass "
                             "remove_nonfinite=True to drop them")
        if n_bad == n:
            raise ValueError(f"{path}: all {n} points hold NaN or inf: no finite points")
        keep = ~bad
        per_point = {k: v[keep] for k, v in per_point.items()}
        extra = {k: v[keep] for k, v in extra.items()}
    # The int fields go into int64 arrays: integers that do not fit (a uint64
    # beyond 2**63, a float such as 1e30) would wrap around in the cast.
    for key in ("camera_index", "segments", "grid_index"):
        if key in per_point and key in source:
            _check_int64(path, source[key], per_point[key])

    if "attributes" in per_point:
        att = per_point["attributes"]
        for j, f in enumerate(attr_fields):
            bad = ~((att[:, j] == 0) | (att[:, j] == 1))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{path}: attribute field {f!r}: row {i} (0-based point "
                                 f"index) holds {att[i, j].item()!r}, not 0 or 1")
        per_point["attribute_names"] = [unquote(f[len(_ATTR_PREFIX):]) for f in attr_fields]

    if "labels" in per_point:
        labels = per_point["labels"]
        if labels.dtype.kind == "f" and np.all(labels == np.round(labels)):
            _check_int64(path, source["labels"], labels)
            labels = labels.astype(np.int64)
        if labels.dtype.kind in "iu":
            _check_int64(path, source["labels"], labels)
            labels = labels.astype(np.int64)
            if classes is not None:
                if labels.size and (labels.min() < -1 or labels.max() >= len(classes)):
                    raise ValueError(f"{path}: label codes must lie in -1..{len(classes) - 1} "
                                     f"for the {len(classes)} classes of the "
                                     f"{_CLASSES_TAG} comment")
                longest = max((len(c) for c in classes), default=0)
                budget = max(_LABEL_BUDGET_MIN, _LABEL_BUDGET_FACTOR * size)
                if 4 * longest * len(labels) > budget:
                    raise ValueError(f"{path}: a class name of {longest} characters in the "
                                     f"{_CLASSES_TAG} comment would make the {len(labels)} "
                                     f"string labels take {4 * longest * len(labels)} bytes, "
                                     f"out of proportion to the {size}-byte file")
                labels = np.array(classes + [""], dtype=str)[labels]  # -1 -> ""
        per_point["labels"] = labels

    metadata = {"path": str(path), "format": fmt}
    if classes is not None:
        metadata["classes"] = classes
    if "distance" in extra:
        metadata["distance"] = extra.pop("distance")
    if extra:
        metadata["extra_fields"] = extra
    if n_bad:
        metadata["n_removed_nonfinite"] = n_bad
    metadata.update(more_metadata or {})
    if grid_shape is not None:
        per_point["grid_shape"] = grid_shape
    try:
        return Scene(name=name, metadata=metadata, **per_point)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def _grid_comment(path, comments):
    """``(height, width)`` of a ``scenecrf_grid HEIGHT WIDTH`` comment, or None."""
    for c in comments:
        toks = c.split()
        if toks and toks[0] == _GRID_TAG:
            if len(toks) != 3 or not all(_INT.fullmatch(t) and int(t) >= 1 for t in toks[1:]):
                raise ValueError(f"{path}: bad {_GRID_TAG} comment {c[:60]!r}: it must hold "
                                 "the grid's height and width, two integers >= 1")
            return int(toks[1]), int(toks[2])
    return None


def _check_int64(path, field, values):
    bad = _out_of_range(values, np.int64)
    if bad.any():
        raise _range_error(path, field, values, np.int64, bad, "bad value in")


def _unpack_rgb(v):
    """Colours in [0, 1] from PCL's packed ``0x00RRGGBB`` float32 or uint32."""
    v = np.asarray(v)
    if v.dtype.kind == "f":
        bits = v.astype("<f4").view("<u4")  # the float's bit pattern is the colour
    else:
        bits = v.astype(np.int64) & 0xFFFFFFFF
    rgb = np.column_stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255])
    return rgb / 255.0


# -- writing ----------------------------------------------------------------------
def _pack_rgb(colors):
    """PCL's packed float32 ``rgb`` (bits ``0x00RRGGBB``) from colours in [0, 1]."""
    c = np.round(np.asarray(colors) * 255).astype(np.uint32)
    bits = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    return bits.astype("<u4").view("<f4")


def _out_of_range(values, dtype):
    """Rows of ``values`` that are not exact values of the integer ``dtype``.

    NaN and inf count as bad; floats must be integral.  The comparisons are
    exact for every numpy integer type (no cast that could wrap around).
    """
    v = np.asarray(values)
    info = np.iinfo(dtype)
    if v.dtype.kind == "b":
        bad = np.zeros(v.shape, bool) if info.max >= 1 else v.copy()
    elif v.dtype.kind in "iu":
        bad = (v < info.min) | (v > info.max)
    else:
        with np.errstate(invalid="ignore"):
            # max + 1 is a power of two, so exact as a float, unlike max itself
            bad = ~np.isfinite(v) | (v != np.round(v)) | (v < info.min) | (v >= info.max + 1)
    return bad.reshape(len(v), -1).any(axis=1) if v.ndim else bad.reshape(1)


def _range_error(path, field, values, dtype, bad, action):
    i = int(np.argmax(bad))
    info = np.iinfo(dtype)
    value = np.asarray(values)[i]
    value = value.tolist() if hasattr(value, "tolist") else value
    return ValueError(f"{path}: {action} field {field!r}: row {i} (0-based point index) "
                      f"holds {value!r}, not an integer in {info.min}..{info.max} "
                      f"({np.dtype(dtype).name}); {int(bad.sum())} of {len(bad)} rows do not fit")


def _fit(path, field, values, code):
    """``values`` cast to ``code``; a ValueError naming the first row that does not fit."""
    d = np.dtype(code)
    v = np.asarray(values)
    if d.kind in "iu":
        bad = _out_of_range(v, d)
        if bad.any():
            raise _range_error(path, field, v, d, bad, "cannot write")
    return v.astype(d)


def _on_grid(field, values, index, rows):
    """A column's values on the rows of an organised PCD: the points' pixels filled,
    the holes NaN (floats), -1 (camera index, segments, labels: none) or 0."""
    v = np.asarray(values)
    if v.dtype.kind == "f" and field not in _PACKED_COLOR:
        fill = np.nan
    elif field in ("camera_index", "segments", "labels") and v.dtype.kind == "i":
        fill = -1
    else:
        fill = 0
    out = np.full((rows,) + v.shape[1:], fill, dtype=v.dtype)
    out[index] = v
    return out


def _metadata_columns(scene, ext, grid_taken=False):
    """``metadata["distance"]`` and ``metadata["extra_fields"]`` as file columns."""
    n = scene.n_points
    wanted = []
    if scene.metadata.get("distance") is not None:
        wanted.append(("distance", scene.metadata["distance"]))
    wanted += list((scene.metadata.get("extra_fields") or {}).items())
    taken = {"x", "y", "z", "rgb", "rgba", "camera_index", "segments", "labels",
             *_COLOR_GROUPS[0], *_COLOR_GROUPS[1], *_NORMAL_GROUPS[0], *_NORMAL_GROUPS[1]}
    if grid_taken:
        taken.add("grid_index")
    columns = []
    for key, value in wanted:
        v = np.asarray(value)
        why = None
        if not isinstance(key, str) or not key or any(ch.isspace() for ch in key) or \
                key in taken or key.startswith(_ATTR_PREFIX) or key.startswith("#") or \
                key.startswith("//") or (ext in TEXT_EXTENSIONS and any(c in key for c in ",;")):
            why = "its name cannot be a field name"
        elif v.dtype.kind not in "biuf":
            why = f"its dtype {v.dtype} is not numeric"
        elif len(v) != n or v.ndim not in (1, 2):
            why = f"its shape {v.shape} is not ({n},) or ({n}, k) (subset scene?)"
        elif v.ndim == 2 and ext not in (".pcd", ".npy"):
            why = f"{ext[1:].upper()} columns are scalars"
        if why is not None:
            warnings.warn(f"metadata field {key!r} not written: {why}", stacklevel=3)
            continue
        if v.dtype.kind == "f":
            code = "f4" if v.dtype.itemsize == 4 else "f8"
        elif v.dtype.kind == "b" or (v.dtype.itemsize == 1 and v.dtype.kind == "u"):
            code = "u1"
        else:  # 64-bit ints are written as int32 (PLY has no 64-bit type): range-checked
            code = v.dtype.kind + str(v.dtype.itemsize) if v.dtype.itemsize < 8 else "i4"
        taken.add(key)
        columns.append((key, v, code))  # cast by write_scene, after its range check
    return columns


def _pcd_type(code):
    d = np.dtype(code)
    return {"f": "F", "i": "I", "u": "U"}[d.kind], d.itemsize


def _write_pcd(fh, n, columns, comments, binary, layout):
    counts = [1 if v.ndim == 1 else v.shape[1] for _, v, _ in columns]
    header = ["# .PCD v0.7 - Point Cloud Data file format"]
    header += [f"# {c}" for c in comments]
    header += ["VERSION 0.7",
               "FIELDS " + " ".join(f for f, _, _ in columns),
               "SIZE " + " ".join(str(_pcd_type(c)[1]) for _, _, c in columns),
               "TYPE " + " ".join(_pcd_type(c)[0] for _, _, c in columns),
               "COUNT " + " ".join(map(str, counts)),
               f"WIDTH {layout[1]}", f"HEIGHT {layout[0]}", "VIEWPOINT 0 0 0 1 0 0 0",
               f"POINTS {n}",
               f"DATA {'binary' if binary else 'ascii'}"]
    fh.write(("\n".join(header) + "\n").encode("ascii"))
    _write_data(fh, n, columns, counts, binary)


def _write_ply(fh, n, columns, comments, binary):
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    header += [f"comment {c}" for c in comments]
    header += [f"element vertex {n}"]
    header += [f"property {_PLY_NAMES[c]} {f}" for f, _, c in columns]
    header += ["end_header"]
    fh.write(("\n".join(header) + "\n").encode("ascii"))
    _write_data(fh, n, columns, [1] * len(columns), binary)


def _write_data(fh, n, columns, counts, binary):
    if binary:
        record = np.dtype([(f, "<" + c, (k,)) if k > 1 else (f, "<" + c)
                           for (f, _, c), k in zip(columns, counts)])
        rec = np.empty(n, dtype=record)
        for f, v, _ in columns:
            rec[f] = v
        fh.write(rec.tobytes())
        return
    # ASCII: one float64 table; "%s" prints numpy's shortest round-trip decimal,
    # so float64 values (and float32 ones, widened exactly) parse back unchanged.
    table = np.column_stack([v.astype(np.float64).reshape(n, -1) for _, v, _ in columns])
    fmt = [("%s" if np.dtype(c).kind == "f" else "%d")
           for (_, _, c), k in zip(columns, counts) for _ in range(k)]
    np.savetxt(fh, table, fmt=fmt, delimiter=" ", newline="\n")
