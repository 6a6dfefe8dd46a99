"""Readers and writers of the point files beside PCD and PLY: text, ``.npy``, LAS/LAZ, S3DIS.

:func:`~sklearn_scenecrf.pointcloud.read_scene` calls these for ``.xyz``,
``.pts``, ``.txt``, ``.npy``, ``.las`` and ``.laz`` files and for S3DIS room
folders, and :func:`~sklearn_scenecrf.pointcloud.write_scene` for the text
files and ``.npy``.  Each reader returns the file's per-point data as named
columns, which ``_io`` turns into a :class:`~sklearn_scenecrf.pointcloud.Scene`
by the same rules as the fields of a PCD or PLY file (``labels`` as stored,
``label`` with 0 for unlabelled, ``attr_<name>`` attributes, unknown columns
kept in ``metadata["extra_fields"]``).  The user guide page "Bringing your
own scans" lists what maps to what; the docstrings below say how.

Every reader parses with numpy (``np.loadtxt``'s C parser for text, one
``np.load`` for ``.npy``, laspy's chunks for LAS), never a Python loop over
the points; a Python loop runs only over the header lines of a text file,
and over its lines once a parse has failed, to name the bad line.  A
malformed file gives a ValueError naming it and the line (text, 1-based),
the row (0-based point index) or the field; nothing else comes out of a bad
file.  No reader runs code from a file: ``.npy`` headers are parsed with
:func:`ast.literal_eval` and the data read with ``allow_pickle=False``.
"""

import ast
import io
import os
import re
import struct
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

__all__ = []

#: Text point files (one point a line).
TEXT_EXTENSIONS = (".xyz", ".pts", ".txt")
_MAX_HEADER_LINES = 10_000
_MAX_NPY_HEADER = 2**20
# laspy decompresses LAZ in chunks of this many points: memory follows the points
# the file holds, not the count its header declares.
_LAS_CHUNK = 1_000_000
_LAZ_MAX_CHUNK_BYTES = 2**28
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf|infinity)",
                    re.IGNORECASE)
_INT = re.compile(r"[+-]?\d+")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.%\-]*")
_SPLIT = re.compile(r"[,;\s]+")
# header names read case-insensitively (CloudCompare writes //X,Y,Z,R,G,B)
_KNOWN_NAMES = {"x", "y", "z", "r", "g", "b", "red", "green", "blue", "nx", "ny", "nz",
                "normal_x", "normal_y", "normal_z", "intensity", "label", "labels",
                "segment", "segments", "camera_index", "rgb", "rgba"}
_COLOR_GROUPS = (("r", "g", "b"), ("red", "green", "blue"),
                 ("diffuse_red", "diffuse_green", "diffuse_blue"))
_S3DIS_NAME = re.compile(r"(.+)_(\d+)")
# exceptions that say nothing about a file being read
_NOT_THE_FILE = (MemoryError, KeyboardInterrupt, SystemExit, GeneratorExit)


# -- text --------------------------------------------------------------------------
def _default_columns(width, ext):
    """Column names of a text file or plain array without a header (module docs)."""
    if ext == ".pts" and width in (4, 7):  # Leica PTS: x y z intensity [r g b]
        return ["x", "y", "z", "intensity"] + (["r", "g", "b"] if width == 7 else [])
    if ext == ".npy" and width == 7:
        return ["x", "y", "z", "r", "g", "b", "labels"]
    names = ["x", "y", "z"] + (["r", "g", "b"] if width >= 6 else [])
    return names + [f"column_{k}" for k in range(len(names), width)]


def _check_columns(columns):
    """``columns=`` as a list of unique names holding x, y, z; a TypeError/ValueError if not."""
    if isinstance(columns, str) or not hasattr(columns, "__iter__"):
        raise TypeError(f"columns must be a sequence of column names, got "
                        f"{type(columns).__name__}")
    columns = list(columns)
    if not all(isinstance(c, str) and c and not any(ch.isspace() for ch in c)
               for c in columns):
        raise TypeError(f"columns must be non-empty names without spaces, got {columns}")
    if len(set(columns)) != len(columns):
        raise ValueError(f"columns repeat names: {columns}")
    missing = [a for a in "xyz" if a not in columns]
    if missing:
        raise ValueError(f"columns must name x, y and z; {', '.join(missing)} missing from "
                         f"{columns}")
    return columns


def _lines(raw, start=0):
    """Yield ``(begin, end)`` byte offsets of the lines of ``raw`` from ``start``."""
    pos = start
    n = len(raw)
    while pos < n:
        end = raw.find(b"\n", pos)
        if end < 0:
            end = n
        yield pos, end
        pos = end + 1


def _tokens(line, delimiter):
    line = line.split("#", 1)[0]
    if delimiter is None:
        return line.split()
    return [t.strip() for t in line.split(delimiter)]


def _sniff(path, raw):
    """The header of a text point file.

    Returns ``dict(comments, names, count, skip, first_line, delimiter,
    width, start)``: ``#`` comment lines, the column names of a ``//`` line
    or a line of names, the point count of a PTS count line, the number of
    lines before the first data line, its 1-based number, the delimiter
    (``,``, ``;`` or None for whitespace), its number of values and its byte
    offset.
    """
    head = {"comments": [], "names": None, "count": None}
    for k, (begin, end) in enumerate(_lines(raw)):
        if k >= _MAX_HEADER_LINES:
            break
        line = raw[begin:end].decode("latin-1").strip()
        where = f"{path}: line {k + 1}"
        if not line:
            continue
        if line.startswith("#"):
            head["comments"].append(line[1:].strip())
            continue
        if line.startswith("//"):
            head["names"] = _header_names(where, _SPLIT.split(line[2:].strip()), head)
            continue
        toks = [t for t in _SPLIT.split(line) if t]
        if all(_FLOAT.fullmatch(t) for t in toks):
            if len(toks) == 1 and _INT.fullmatch(toks[0]) and head["count"] is None:
                head["count"] = int(toks[0])  # PTS: the number of points
                head["count_line"] = k + 1
                if head["count"] < 0:
                    raise ValueError(f"{where}: a point count of {head['count']}")
                continue
            delimiter = "," if "," in line else ";" if ";" in line else None
            width = len(_tokens(line, delimiter))
            head.update(skip=k, first_line=k + 1, delimiter=delimiter, width=width,
                        start=begin)
            return head
        if all(_NAME.fullmatch(t) for t in toks):
            head["names"] = _header_names(where, toks, head)
            continue
        bad = next(t for t in toks if not _FLOAT.fullmatch(t))
        raise ValueError(f"{where}: {bad[:40]!r} is not a number (the line is "
                         f"{line[:60]!r}; a header line of column names starts with //)")
    if head["count"] == 0:
        raise ValueError(f"{path}: the file holds 0 points (its count line says 0)")
    raise ValueError(f"{path}: no data rows (only comments, header or blank lines)")


def _header_names(where, toks, head):
    if head["names"] is not None:
        raise ValueError(f"{where}: a second header line of column names")
    names = [t.lower() if t.lower() in _KNOWN_NAMES else t for t in toks if t]
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: the header repeats column names: {names}")
    return names


def _bad_line(path, raw, head, reason=None):
    """The ValueError for the first line of the data that is not ``width`` numbers.

    Runs only after a parse has failed: a Python loop over the lines.
    """
    width, delimiter = head["width"], head["delimiter"]
    for k, (begin, end) in enumerate(_lines(raw, head["start"]), start=head["first_line"]):
        line = raw[begin:end].decode("latin-1")
        toks = _tokens(line, delimiter)
        if not line.strip() or (delimiter is None and not toks):
            continue
        if len(toks) != width:
            return ValueError(f"{path}: line {k} holds {len(toks)} values, the rows before "
                              f"hold {width} (from line {head['first_line']}): "
                              f"{line.strip()[:60]!r}")
        for t in toks:
            try:
                float(t)
            except ValueError:
                return ValueError(f"{path}: line {k}: {t[:40]!r} is not a number")
    return ValueError(f"{path}: bad text data: {reason}")


def _line_of_row(raw, head, row):
    """The 1-based line number of data row ``row`` (0-based), for messages."""
    seen = -1
    for k, (begin, end) in enumerate(_lines(raw, head["start"]), start=head["first_line"]):
        line = raw[begin:end].split(b"#", 1)[0]
        if line.strip():
            seen += 1
            if seen == row:
                return k
    return None


def _load_table(path, raw, *, width=None):
    """``(table, head)``: the numbers of a text point file as a float64 array.

    ``width`` (S3DIS: 6) is the number of values a row must hold.
    """
    if not raw or raw.isspace():
        raise ValueError(f"{path}: the file is empty")
    head = _sniff(path, raw)
    if width is not None and head["width"] != width:
        raise ValueError(f"{path}: line {head['first_line']} holds {head['width']} values, "
                         f"not the {width} of x y z r g b")
    count = head["count"]
    if count is not None and 2 * head["width"] * count > len(raw):
        # each value takes a byte and its separator: refuse before parsing (and before
        # a count beyond int64 reaches numpy)
        raise ValueError(f"{path}: the count line (line {head['count_line']}) says {count} "
                         f"points of {head['width']} values, more than the {len(raw)}-byte "
                         "file can hold")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "input contained no data": checked below
        try:
            # numpy's C parser: about 0.7 s for a million points of six values
            table = np.loadtxt(path, dtype=np.float64, encoding="latin-1",
                               delimiter=head["delimiter"], comments="#", ndmin=2,
                               skiprows=head["skip"],
                               max_rows=None if count is None else count + 1)
        except ValueError as exc:
            raise _bad_line(path, raw, head, exc) from None
    if table.shape[1] != head["width"]:  # loadtxt keeps every row as wide as the first
        raise _bad_line(path, raw, head, f"rows of {table.shape[1]} values")
    if count is not None and len(table) != count:
        held = f"more than {count}" if len(table) > count else f"only {len(table)}"
        raise ValueError(f"{path}: the count line (line {head['count_line']}) says {count} "
                         f"points, the file holds {held} rows of data")
    return table, head


def _named(path, table, head, columns, ext):
    """``{name: column}`` of a text table, by ``columns=``, the header or the defaults."""
    width = table.shape[1]
    if columns is not None:
        names = columns
        if len(names) != width:
            raise ValueError(f"{path}: columns= names {len(names)} columns, the rows hold "
                             f"{width} values")
    elif head["names"] is not None:
        names = head["names"]
        if len(names) != width:
            raise ValueError(f"{path}: the header names {len(names)} columns ({' '.join(names)})"
                             f", the rows hold {width} values; pass columns=")
        if not all(a in names for a in "xyz"):
            raise ValueError(f"{path}: the header names no x, y and z columns "
                             f"({' '.join(names)}); pass columns=")
    else:
        if width < 3:
            raise ValueError(f"{path}: line {head['first_line']} holds {width} values; a "
                             "point needs x y z")
        names = _default_columns(width, ext)
    return {a: table[:, i] for i, a in enumerate(names)}


def _scale_colors(path, cols, where, *, color_range=None):
    """Colour columns as floats in [0, 1], the range detected; returns the range used.

    Float colours (and ints wider than 16 bits) are 0-1 when none exceeds 1,
    else 0-255; ``uint8`` and ``uint16`` are divided by 255 and 65535.
    ``color_range`` (255 for S3DIS) forces the range.  ``where(row)`` names
    a row in messages.
    """
    group = next((g for g in _COLOR_GROUPS if all(a in cols for a in g)), None)
    if group is None:
        return None
    v = np.column_stack([cols[a] for a in group])
    if color_range is None and v.dtype in (np.uint8, np.uint16):
        top = np.iinfo(v.dtype).max
        for i, a in enumerate(group):
            cols[a] = v[:, i] / top
        return f"0-{top}"
    v = v.astype(np.float64)
    finite = np.isfinite(v)
    if color_range is None:
        color_range = 255 if (finite & (v > 1)).any() else 1
    bad = finite & ((v < 0) | (v > color_range))
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{path}: {where(i)}: colour {group[j]!r} is {v[i, j]:g}, outside "
                         f"0-{color_range}" + ("" if color_range == 255 else
                                                " (colours are 0-1 or 0-255)"))
    for i, a in enumerate(group):
        cols[a] = v[:, i] / color_range
    return f"0-{color_range}"


def _read_text(path, *, columns=None):
    """Columns of an ``.xyz``, ``.pts`` or ``.txt`` file.

    Returns ``(cols, comments, fmt, metadata)``.
    """
    raw = path.read_bytes()
    table, head = _load_table(path, raw)
    cols = _named(path, table, head, columns, path.suffix.lower())
    color_range = _scale_colors(path, cols, lambda i: f"line {_line_of_row(raw, head, i)}")
    delimiter = {None: "whitespace", ",": "comma", ";": "semicolon"}[head["delimiter"]]
    metadata = {"columns": list(cols)}
    if color_range is not None:
        metadata["color_range"] = color_range
    return cols, head["comments"], f"{path.suffix.lower()[1:]} text ({delimiter})", metadata


def _write_text(fh, n, columns, comments, *, count_line):
    """Write named columns as text: ``# comments``, a ``//names`` line, one point a line.

    ``columns`` is ``[(name, values of shape (n,), numpy type code)]``.
    Floats are printed as the shortest decimal that reads back to the same
    float64; a PTS file starts with its point count.
    """
    head = [str(n)] if count_line else []
    head += [f"# {c}" for c in comments]
    head.append("//" + " ".join(f for f, _, _ in columns))
    fh.write(("\n".join(head) + "\n").encode("ascii"))
    table = np.column_stack([np.asarray(v, dtype=np.float64) for _, v, _ in columns])
    fmt = ["%s" if np.dtype(c).kind == "f" else "%d" for _, _, c in columns]
    np.savetxt(fh, table, fmt=fmt, delimiter=" ", newline="\n")


# -- S3DIS -------------------------------------------------------------------------
def _s3dis_files(path):
    """The annotation folder of an S3DIS room and its ``<class>_<k>.txt`` files, in order."""
    if (path / "Annotations").is_dir():
        folder = path / "Annotations"
    elif path.name == "Annotations":
        folder = path
    else:
        raise ValueError(f"{path}: a folder is read as an S3DIS room, but it has no "
                         "Annotations folder (Annotations/<class>_<k>.txt, one file an "
                         "object)")
    files = []
    for f in folder.iterdir():
        if f.suffix.lower() != ".txt" or f.name.startswith("."):
            continue
        m = _S3DIS_NAME.fullmatch(f.stem)
        if m is None:
            raise ValueError(f"{f}: not an S3DIS annotation file name (<class>_<k>.txt, "
                             "e.g. chair_1.txt)")
        files.append((m.group(1), int(m.group(2)), f))
    if not files:
        raise ValueError(f"{folder}: no <class>_<k>.txt annotation files")
    return folder, sorted(files, key=lambda t: (t[0], t[1], t[2].name))


def _read_s3dis(path, *, instances_as_segments=False):
    """Columns of an S3DIS room: the union of its ``Annotations/<class>_<k>.txt`` files.

    Each file is ``x y z r g b`` (colours 0-255) and one object: its points
    get the label ``<class>`` and the instance id of the file (its position
    in the sorted list ``metadata["instances"]``).
    """
    folder, files = _s3dis_files(path)
    tables, labels, instances, names = [], [], [], []
    for i, (cls, _, f) in enumerate(files):
        raw = f.read_bytes()
        names.append(f.stem)
        if not raw.strip():  # an object without points: listed, so ids follow the files
            continue
        table, head = _load_table(f, raw, width=6)
        cols = {a: table[:, j] for j, a in enumerate("xyzrgb")}
        _scale_colors(f, cols, lambda r, raw=raw, head=head:
                      f"line {_line_of_row(raw, head, r)}", color_range=255)
        tables.append(np.column_stack([cols[a] for a in "xyzrgb"]))
        labels.append(np.full(len(table), cls))
        instances.append(np.full(len(table), i, dtype=np.int64))
    if not tables:
        raise ValueError(f"{folder}: every annotation file is empty: no points")
    table = np.concatenate(tables)
    cols = {a: table[:, j] for j, a in enumerate("xyzrgb")}
    cols["labels"] = np.concatenate(labels)
    cols["segments" if instances_as_segments else "instance"] = np.concatenate(instances)
    metadata = {"instances": names, "color_range": "0-255"}
    return cols, [], "s3dis", metadata


# -- .npy --------------------------------------------------------------------------
def _npy_header(path, fh, size):
    """``(dtype, shape, fortran_order, data offset)`` of a ``.npy`` file, checked.

    The header is parsed with :func:`ast.literal_eval` (no code runs), and
    the data it declares must be in the file before anything is allocated.
    """
    magic = fh.read(8)
    if len(magic) < 8 or magic[:6] != b"\x93NUMPY":
        raise ValueError(f"{path}: not a .npy file (no \\x93NUMPY magic)")
    major = magic[6]
    if major == 1:
        (length,), enc = struct.unpack("<H", fh.read(2)), "latin-1"
    elif major in (2, 3):
        raw = fh.read(4)
        if len(raw) < 4:
            raise ValueError(f"{path}: truncated .npy header")
        (length,), enc = struct.unpack("<I", raw), "latin-1" if major == 2 else "utf-8"
    else:
        raise ValueError(f"{path}: unsupported .npy format version {major}.{magic[7]}")
    if length > _MAX_NPY_HEADER:
        raise ValueError(f"{path}: a .npy header of {length} bytes (corrupt)")
    text = fh.read(length)
    try:
        d = ast.literal_eval(text.decode(enc))
        dtype = np.lib.format.descr_to_dtype(d["descr"])
        shape, fortran = tuple(int(k) for k in d["shape"]), bool(d["fortran_order"])
    except Exception as exc:  # any malformed header: SyntaxError, KeyError, TypeError...
        raise ValueError(f"{path}: bad .npy header {text[:80]!r}: {exc}") from None
    if dtype.hasobject:
        raise ValueError(f"{path}: the array holds Python objects (dtype {dtype}); loading "
                         "them needs pickle, which can run code from the file: refused")
    if any(k < 0 for k in shape):
        raise ValueError(f"{path}: bad .npy header: shape {shape}")
    needed = int(np.prod(shape, dtype=object)) * dtype.itemsize
    offset = fh.tell()
    if size - offset < needed:
        raise ValueError(f"{path}: truncated: the header declares an array of shape {shape} "
                         f"and dtype {dtype} ({needed} bytes), the file holds "
                         f"{max(size - offset, 0)} bytes of data")
    return dtype, shape, fortran, offset


def _read_npy(path, *, columns=None):
    """Columns of a ``.npy`` array: a structured array, or a plain ``(n, k)`` table."""
    size = path.stat().st_size
    if size == 0:
        raise ValueError(f"{path}: the file is empty")
    with open(path, "rb") as fh:
        dtype, shape, _, _ = _npy_header(path, fh, size)
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:
        raise ValueError(f"{path}: bad .npy data: {exc}") from None
    if dtype.names is not None:
        if columns is not None:
            raise ValueError(f"{path}: the array has named fields ({', '.join(dtype.names)}); "
                             "columns= is for plain (n, k) arrays")
        if arr.ndim != 1:
            raise ValueError(f"{path}: a structured array of shape {arr.shape}: need one "
                             "record a point, shape (n,)")
        cols = {}
        for f in dtype.names:
            v = arr[f]
            if v.dtype.kind in "US" and f == "label":  # strings have "" for unlabelled
                f = "labels"
            elif v.dtype.kind not in "biufUS" or (v.dtype.kind in "US" and f != "labels"
                                                 and v.ndim != 1):
                raise ValueError(f"{path}: field {f!r} has dtype {v.dtype}: only numbers "
                                 "(and string labels) are read")
            cols[f] = v.astype(v.dtype.newbyteorder("="), copy=True)
        fmt = "npy structured"
    else:
        if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] < 3:
            raise ValueError(f"{path}: an array of shape {arr.shape} and dtype {arr.dtype}: "
                             "need numbers of shape (n, k), k >= 3 (x y z ...), or a "
                             "structured array with named fields")
        names = columns if columns is not None else _default_columns(arr.shape[1], ".npy")
        if len(names) != arr.shape[1]:
            raise ValueError(f"{path}: columns= names {len(names)} columns, the array has "
                             f"{arr.shape[1]}")
        arr = arr.astype(np.float64) if arr.dtype.kind != "f" else arr
        cols = {a: np.array(arr[:, i], dtype=np.float64) for i, a in enumerate(names)}
        fmt = "npy array"
    if len(next(iter(cols.values()))) == 0:
        raise ValueError(f"{path}: the array holds 0 points")
    color_range = _scale_colors(path, cols, lambda i: f"row {i} (0-based point index)")
    metadata = {"columns": list(cols)}
    if color_range is not None:
        metadata["color_range"] = color_range
    return cols, [], fmt, metadata


def _write_npy(fh, n, columns):
    """Write named columns as one structured array (a field a column, subarrays for 2-D).

    ``columns`` is ``[(name, values of shape (n,) or (n, k), numpy type code)]``.
    """
    record = np.dtype([(f, np.dtype(c).newbyteorder("<"), np.shape(v)[1:])
                       for f, v, c in columns])
    rec = np.empty(n, dtype=record)
    for f, v, _ in columns:
        rec[f] = v
    np.lib.format.write_array(fh, rec, allow_pickle=False)


# -- LAS / LAZ ---------------------------------------------------------------------
def _laspy(path):
    try:
        import laspy
    except ImportError:
        raise ImportError(f"reading {path.suffix} files needs laspy (and lazrs for .laz), "
                          "which are not installed: pip install 'sklearn-scenecrf[las]'"
                          ) from None
    return laspy


def _check_las_header(path, raw):
    """Refuse a LAS header whose counts the file cannot hold, before laspy reads it.

    laspy trusts them: a corrupt count of variable-length records makes it loop
    for billions of records, a corrupt point count allocate its points.
    Returns ``(compressed, n_points, record_size)``.
    """
    if len(raw) < 227 or raw[:4] != b"LASF":
        raise ValueError(f"{path}: bad LAS header: " + (
            f"{len(raw)} bytes, fewer than the 227 of a LAS header" if raw[:4] == b"LASF"
            else f"no LASF signature (the file starts with {raw[:4]!r})"))
    major, minor = raw[24], raw[25]
    header_size, offset, n_vlrs = struct.unpack_from("<HII", raw, 94)
    record = struct.unpack_from("<H", raw, 105)[0]
    compressed = bool(raw[104] & 0xC0)
    if offset > len(raw) or header_size > offset:
        raise ValueError(f"{path}: bad LAS header: the point data starts at byte {offset}, "
                         f"after a {header_size}-byte header, in a {len(raw)}-byte file")
    if n_vlrs * 54 > offset - header_size:  # a VLR header alone is 54 bytes
        raise ValueError(f"{path}: bad LAS header: {n_vlrs} variable-length records cannot "
                         f"fit in the {offset - header_size} bytes before the point data")
    n = struct.unpack_from("<I", raw, 107)[0]
    if (major, minor) >= (1, 4) and len(raw) >= 375:
        evlr_start, n_evlrs, n14 = struct.unpack_from("<QIQ", raw, 235)
        n = n14 or n
        if n_evlrs and (evlr_start > len(raw) or n_evlrs * 60 > len(raw) - evlr_start):
            raise ValueError(f"{path}: bad LAS header: {n_evlrs} extended variable-length "
                             f"records from byte {evlr_start} cannot fit in the "
                             f"{len(raw)}-byte file")
    if compressed:
        _check_laz_chunk_table(path, raw, offset)
        _check_laszip_vlr(path, raw, header_size, n_vlrs, record)
    if not compressed and n * record > len(raw) - offset:
        room = len(raw) - offset
        raise ValueError(f"{path}: truncated: the header declares {n} points of {record} "
                         f"bytes ({n * record} bytes), the data holds {room} bytes "
                         f"({room // max(record, 1)} points)")
    return compressed, n, record


def _check_laz_chunk_table(path, raw, offset):
    """Refuse a LAZ chunk table whose count of chunks the file cannot hold.

    lazrs allocates the table from that count before reading it, and aborts
    the process (no exception) when the allocation fails.  The point data
    starts with the table's offset (-1: in the last 8 bytes of the file);
    the table starts with its version and number of chunks, each chunk
    taking a byte of the file at least.
    """
    if len(raw) < offset + 8:
        raise ValueError(f"{path}: truncated LAZ: no chunk table offset at byte {offset}")
    (table,) = struct.unpack_from("<q", raw, offset)
    if table == -1:
        (table,) = struct.unpack_from("<q", raw, len(raw) - 8)
    if not offset + 8 <= table <= len(raw) - 8:
        raise ValueError(f"{path}: corrupt LAZ: the chunk table offset {table} lies outside "
                         f"the {len(raw)}-byte file's point data")
    version, n_chunks = struct.unpack_from("<II", raw, table)
    if n_chunks > len(raw):
        raise ValueError(f"{path}: corrupt LAZ: a chunk table of {n_chunks} chunks in a "
                         f"{len(raw)}-byte file")


def _check_laszip_vlr(path, raw, header_size, n_vlrs, record):
    """Refuse a LAZ whose chunks (points a chunk, from the laszip VLR) would be too big.

    lazrs allocates a chunk's points before reading them (and aborts the
    process when that fails): LAZ writers use 50,000 points a chunk, or
    variable chunks (``2**32 - 1``); more than ``_LAZ_MAX_CHUNK_BYTES`` a
    chunk is taken for corruption.
    """
    pos = header_size
    for _ in range(n_vlrs):
        if pos + 54 > len(raw):
            raise ValueError(f"{path}: bad LAS header: the variable-length records run past "
                             "the end of the file")
        user_id = raw[pos + 2:pos + 18].rstrip(b"\0")
        record_id, length = struct.unpack_from("<HH", raw, pos + 18)
        if user_id == b"laszip encoded" and record_id == 22204:
            if length < 34 or pos + 54 + length > len(raw):
                raise ValueError(f"{path}: corrupt LAZ: a laszip record of {length} bytes")
            (chunk,) = struct.unpack_from("<I", raw, pos + 54 + 12)
            if chunk != 2**32 - 1 and chunk * record > _LAZ_MAX_CHUNK_BYTES:
                raise ValueError(f"{path}: corrupt LAZ: chunks of {chunk} points of {record} "
                                 f"bytes ({chunk * record} bytes); writers use 50,000 points")
            return
        pos += 54 + length
    raise ValueError(f"{path}: corrupt LAZ: compressed points but no laszip record")


# Decompresses a LAZ file into an uncompressed LAS file, in a child process: lazrs aborts
# the process (no exception) when a corrupt chunk makes it allocate more than it can.
_LAZ_CHILD = r"""
import sys
src, dst, n, cap = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
try:
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
except (ImportError, ValueError, OSError):
    pass
import laspy
got = 0
try:
    with laspy.open(src) as reader:
        with laspy.open(dst, mode="w", header=reader.header, do_compress=False) as writer:
            for chunk in reader.chunk_iterator(%d):
                writer.write_points(chunk)
                got += len(chunk)
except BaseException as exc:
    sys.stderr.write(f"corrupt point data after {got} of the {n} points the header "
                     f"declares: {exc}\n")
    sys.exit(3)
if got != n:
    sys.stderr.write(f"truncated: the header declares {n} points, the data holds {got}\n")
    sys.exit(3)
""" % _LAS_CHUNK


def _decompress_laz(path, n, record):
    """The bytes of ``path`` decompressed to an uncompressed LAS file (a child process).

    The child's address space is capped (POSIX) at 2 GiB plus eight chunks of
    points, so a corrupt chunk fails there, as a ValueError here.
    """
    cap = 2**31 + 8 * _LAS_CHUNK * max(record, 1)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    with tempfile.TemporaryDirectory(prefix="scenecrf-laz-") as tmp:
        out = Path(tmp) / "points.las"
        proc = subprocess.run([sys.executable, "-c", _LAZ_CHILD, str(path), str(out), str(n),
                               str(cap)], capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
            if proc.returncode == 3 and lines:
                raise ValueError(f"{path}: {lines[-1]}")
            first = lines[0] if lines else "no message"
            raise ValueError(f"{path}: corrupt LAZ: the decompressor (lazrs) failed with exit "
                             f"status {proc.returncode}: {first[:200]}")
        return out.read_bytes()


def _read_las(path):
    """Columns of a LAS or LAZ file, read in chunks by laspy.

    ``x y z`` are the scaled coordinates (float64), ``red green blue`` the
    16-bit colours divided by 65535 (by 255 when none exceeds 255: 8-bit
    values in the 16-bit fields, as many writers store them), and
    ``classification`` the labels (0, "never classified", is unlabelled;
    left out when every point has 0).  Every other dimension is kept by name.
    LAZ is first decompressed to LAS in a child process (:func:`_decompress_laz`).
    """
    laspy = _laspy(path)
    raw = path.read_bytes()
    if not raw:
        raise ValueError(f"{path}: the file is empty")
    compressed, n, record = _check_las_header(path, raw)
    if compressed:
        if not laspy.LazBackend.detect_available():
            raise ImportError(f"{path}: reading LAZ needs lazrs, which is not installed: "
                              "pip install 'sklearn-scenecrf[las]'")
        if n == 0:
            raise ValueError(f"{path}: the LAS file holds 0 points")
        raw = _decompress_laz(path, n, record)
        _check_las_header(path, raw)
    # from memory: a read of a corrupt length returns what there is, allocates no more
    with io.BytesIO(raw) as fh:
        try:
            reader = laspy.open(fh, closefd=False)
        except BaseException as exc:  # laspy's errors for a bad header are of several types
            if isinstance(exc, _NOT_THE_FILE):
                raise
            raise ValueError(f"{path}: bad LAS header: {exc}") from None
        with reader:
            header = reader.header
            n = int(header.point_count)
            if n == 0:
                raise ValueError(f"{path}: the LAS file holds 0 points")
            dims = list(header.point_format.dimension_names)
            parts = {d: [] for d in dims}
            xyz = []
            got = 0
            try:
                for chunk in reader.chunk_iterator(_LAS_CHUNK):
                    xyz.append(np.column_stack([np.asarray(chunk.x, dtype=np.float64),
                                                np.asarray(chunk.y, dtype=np.float64),
                                                np.asarray(chunk.z, dtype=np.float64)]))
                    for d in dims:
                        parts[d].append(np.asarray(chunk[d]))
                    got += len(chunk)
            except BaseException as exc:  # laspy / lazrs errors of a corrupt point block
                if isinstance(exc, _NOT_THE_FILE):  # lazrs' Rust panics are BaseExceptions
                    raise
                raise ValueError(f"{path}: corrupt point data after {got} of the {n} points "
                                 f"the header declares: {exc}") from None
            if got != n:
                raise ValueError(f"{path}: truncated: the header declares {n} points, the "
                                 f"data holds {got}")
            fmt = (f"{'laz' if compressed else 'las'} {header.version} point format "
                   f"{header.point_format.id}")
            metadata = {"las_scales": [float(s) for s in header.scales],
                        "las_offsets": [float(s) for s in header.offsets]}
    xyz = np.concatenate(xyz)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    data = {d: np.concatenate(parts[d]) for d in dims}
    if all(c in data for c in ("red", "green", "blue")):
        rgb = np.column_stack([data.pop(c) for c in ("red", "green", "blue")])
        top = 255 if rgb.max() <= 255 else 65535
        metadata["color_range"] = "0-255 (8-bit values in 16-bit fields)" if top == 255 \
            else "0-65535"
        for i, c in enumerate(("r", "g", "b")):
            cols[c] = rgb[:, i] / top
    cls = data.pop("classification", None)
    for d in ("X", "Y", "Z"):
        data.pop(d, None)
    if cls is not None and cls.any():
        cols["label"] = np.asarray(cls, dtype=np.int64)  # 0 -> unlabelled, as for "label"
    for d, v in data.items():
        cols[d if d not in cols else f"las_{d}"] = v
    return cols, [], fmt, metadata
