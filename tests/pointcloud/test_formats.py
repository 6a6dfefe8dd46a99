"""The point files beside PCD and PLY: XYZ/PTS/TXT, .npy, LAS/LAZ, S3DIS rooms (read_scene)."""

import struct
import sys
import tracemalloc

import numpy as np
import pytest

from sklearn_scenecrf.pointcloud import Scene, _formats, read_scene, write_scene

FIELDS = ("points", "colors", "normals", "camera_index", "segments", "labels", "attributes")


def _full_scene(rng, n=40):
    return Scene(rng.normal(size=(n, 3)), colors=rng.random((n, 3)),
                 normals=rng.normal(size=(n, 3)), camera_index=rng.integers(-1, 3, n),
                 segments=rng.integers(-1, 6, n),
                 labels=rng.choice(["wall", "floor", "", "table top", "sofá"], n),
                 metadata={"distance": rng.random(n),
                           "extra_fields": {"intensity": rng.integers(0, 4000, n)}},
                 attributes=rng.integers(0, 2, (n, 3)),
                 attribute_names=["heavy", "flat surface", "électronique"])


def _assert_same(a, b, fields=FIELDS):
    for key in fields:
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            assert x.shape == y.shape and np.array_equal(x, y), key


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


# -- text: round trips ----------------------------------------------------------------
@pytest.mark.parametrize("ext", ["xyz", "txt", "pts"])
def test_text_round_trip_keeps_every_field(tmp_path, rng, ext):
    s = _full_scene(rng)
    path = write_scene(s, tmp_path / f"s.{ext}")
    t = read_scene(path)
    _assert_same(s, t)  # float64 exact: the shortest decimal that reads back the same
    assert t.labels.dtype.kind == "U" and t.metadata["classes"] == sorted(
        {"wall", "floor", "table top", "sofá"})
    assert t.attribute_names == ("heavy", "flat surface", "électronique")
    np.testing.assert_array_equal(t.metadata["distance"], s.metadata["distance"])
    np.testing.assert_array_equal(t.metadata["extra_fields"]["intensity"],
                                  s.metadata["extra_fields"]["intensity"])
    assert t.metadata["format"] == f"{ext} text (whitespace)" and t.name == "s"
    lines = path.read_text().splitlines()
    if ext == "pts":  # a PTS file starts with its point count
        assert lines[0] == str(s.n_points)
    assert any(line.startswith("//x y z r g b nx ny nz camera_index segments labels")
               for line in lines[:5])


def test_text_round_trip_int_labels_without_colours(tmp_path, rng):
    s = Scene(rng.random((7, 3)), labels=[-1, 0, 1, 2, 0, -1, 5])
    t = read_scene(write_scene(s, tmp_path / "s.xyz"))
    _assert_same(s, t)
    assert t.colors is None and t.labels.dtype == np.int64 and "classes" not in t.metadata


def test_text_colours_0_255_and_0_1_are_detected(tmp_path):
    t = read_scene(_write(tmp_path, "a.xyz", "0 0 0 255 0 51\n1 1 1 0 255 0\n"))
    np.testing.assert_array_equal(t.colors, [[1, 0, 0.2], [0, 1, 0]])
    assert t.metadata["color_range"] == "0-255"
    t = read_scene(_write(tmp_path, "b.xyz", "0 0 0 0.5 0.25 1\n1 1 1 0 1 0\n"))
    np.testing.assert_array_equal(t.colors, [[0.5, 0.25, 1], [0, 1, 0]])
    assert t.metadata["color_range"] == "0-1"


@pytest.mark.parametrize("text, delimiter", [
    ("1,2,3,255,0,0\n4, 5, 6, 0, 0, 255\n", "comma"),
    ("1;2;3;255;0;0\n4;5;6;0;0;255\n", "semicolon"),
    ("1\t2  3 255 0 0\n  4 5\t6 0 0 255  \n", "whitespace"),
])
def test_text_delimiters(tmp_path, text, delimiter):
    t = read_scene(_write(tmp_path, "d.txt", text))
    np.testing.assert_array_equal(t.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(t.colors, [[1, 0, 0], [0, 0, 1]])
    assert t.metadata["format"] == f"txt text ({delimiter})"


def test_text_header_lines_name_the_columns(tmp_path):
    # CloudCompare's header (upper case, commas), a plain line of names, our own //names
    t = read_scene(_write(tmp_path, "cc.txt", "//X,Y,Z,R,G,B,Nx,Ny,Nz,Scalar_field\n"
                                              "1,2,3,255,0,0,0,0,1,7.5\n"))
    np.testing.assert_array_equal(t.normals, [[0, 0, 1]])
    np.testing.assert_array_equal(t.colors, [[1, 0, 0]])
    assert t.metadata["extra_fields"]["Scalar_field"].tolist() == [7.5]
    t = read_scene(_write(tmp_path, "n.xyz", "# a comment\nz y x label\n3 2 1 0\n6 5 4 2\n"))
    np.testing.assert_array_equal(t.points, [[1, 2, 3], [4, 5, 6]])
    assert t.labels.tolist() == [-1, 2]  # "label": 0 is unlabelled, as in PCD/PLY


def test_pts_count_line_and_intensity(tmp_path):
    t = read_scene(_write(tmp_path, "s.pts", "2\n1 2 3 -120 255 0 0\n4 5 6 300 0 0 255\n"))
    np.testing.assert_array_equal(t.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(t.colors, [[1, 0, 0], [0, 0, 1]])
    assert t.metadata["extra_fields"]["intensity"].tolist() == [-120, 300]
    t = read_scene(_write(tmp_path, "i.pts", "1\n1 2 3 17\n"))
    assert t.colors is None and t.metadata["extra_fields"]["intensity"].tolist() == [17]
    # without a count line a .pts file is read too
    assert read_scene(_write(tmp_path, "n.pts", "1 2 3\n")).n_points == 1


def test_columns_option_names_every_column(tmp_path):
    path = _write(tmp_path, "s.txt", "0 0 0 255 0 0 3 1 9\n1 1 1 0 255 0 0 -1 8\n")
    t = read_scene(path, columns=("x", "y", "z", "r", "g", "b", "label", "segments", "temp"))
    assert t.labels.tolist() == [3, -1] and t.segments.tolist() == [1, -1]
    np.testing.assert_array_equal(t.colors, [[1, 0, 0], [0, 1, 0]])
    assert t.metadata["extra_fields"]["temp"].tolist() == [9, 8]
    # by default the columns after r g b are kept as column_<k>
    t = read_scene(path)
    assert sorted(t.metadata["extra_fields"]) == ["column_6", "column_7", "column_8"]
    assert t.labels is None
    with pytest.raises(ValueError, match=r"s\.txt: columns= names 4 columns, the rows hold 9"):
        read_scene(path, columns=("x", "y", "z", "w"))
    with pytest.raises(ValueError, match="columns must name x, y and z; z missing"):
        read_scene(path, columns=("x", "y", "q"))
    with pytest.raises(TypeError, match="columns must be a sequence"):
        read_scene(path, columns="xyz")
    with pytest.raises(ValueError, match="columns repeat"):
        read_scene(path, columns=("x", "y", "z", "x"))


def test_reading_text_runs_no_python_loop_over_the_lines(tmp_path, rng, monkeypatch):
    # the lines of a text file are walked in Python only up to the first data line
    # (the header); the data goes to numpy's parser in one call
    n = 20_000
    path = tmp_path / "big.xyz"
    path.write_text("# header\n" + "".join(f"{a:.4f} {b:.4f} {c:.4f}\n"
                                           for a, b, c in rng.random((n, 3))))
    walked = []
    real = _formats._lines

    def counting(raw, start=0):
        for item in real(raw, start):
            walked.append(item)
            yield item

    monkeypatch.setattr(_formats, "_lines", counting)
    t = read_scene(path)
    assert t.n_points == n
    assert len(walked) <= 2, len(walked)


# -- text: malformed files ------------------------------------------------------------
@pytest.mark.parametrize("name, text, message", [
    ("w.xyz", "1 2 3\n4 5 6\n\n# note\n7 8\n9 9 9\n",
     r"w\.xyz: line 5 holds 2 values, the rows before hold 3 \(from line 1\): '7 8'"),
    ("w.xyz", "# one\n# two\n1 2 3\n4 5 6 7\n",
     r"w\.xyz: line 4 holds 4 values, the rows before hold 3 \(from line 3\)"),
    ("c.txt", "1,2,3\n4,5\n", r"c\.txt: line 2 holds 2 values"),
    ("x.xyz", "1 2 3\n4 five 6\n", r"x\.xyz: line 2: 'five' is not a number"),
    ("h.xyz", "1 2 3\n//x y z\n", r"h\.xyz: line 2: '//x' is not a number"),
    ("r.txt", "1 2 3 0 0 0\n\n1 2 3 10 20 30\n1 2 3 10 300 30\n",
     r"r\.txt: line 4: colour 'g' is 300, outside 0-255"),
    ("n.txt", "1 2 3 -1 0 0.5\n", r"n\.txt: line 1: colour 'r' is -1, outside 0-1"),
    ("e.xyz", "", r"e\.xyz: the file is empty"),
    ("e.xyz", "\n \n", r"e\.xyz: the file is empty"),
    ("o.xyz", "# only a comment\n", r"o\.xyz: no data rows"),
    ("t.xyz", "1 2\n3 4\n", r"t\.xyz: line 1 holds 2 values; a point needs x y z"),
    ("q.xyz", "x y q\n1 2 3\n", r"q\.xyz: the header names no x, y and z columns"),
    ("q.xyz", "x y z r\n1 2 3\n", r"q\.xyz: the header names 4 columns \(x y z r\), the rows "
                                  "hold 3 values"),
    ("g.xyz", "1 2 3\x00\x01\n", r"g\.xyz: line 1: '3\\x00\\x01' is not a number"),
    ("p.pts", "3\n1.5 2.5 3.5\n4.5 5.5 6.5\n", r"p\.pts: the count line \(line 1\) says 3 "
                                             "points, the file holds only 2 rows"),
    ("p.pts", "# c\n99999999999999999999999\n1 2 3\n",
     r"p\.pts: the count line \(line 2\) says 99999999999999999999999 points of 3 values, "
     "more than the 34-byte file can hold"),
    ("p.pts", "1\n1 2 3\n4 5 6\n", r"p\.pts: the count line \(line 1\) says 1 points, the file "
                                   "holds more than 1 rows"),
    ("p.pts", "0\n", r"p\.pts: the file holds 0 points"),
    ("s.xyz", "0 0 0\nnan 1 1\n", r"s\.xyz: 1 of 2 points hold NaN or inf"),
])
def test_malformed_text_names_file_and_line(tmp_path, name, text, message):
    with pytest.raises(ValueError, match=message):
        read_scene(_write(tmp_path, name, text))


def test_text_nonfinite_points_dropped_on_request(tmp_path):
    t = read_scene(_write(tmp_path, "s.xyz", "0 0 0 1\nnan 1 1 2\n2 2 2 3\n"),
                   columns=("x", "y", "z", "labels"), remove_nonfinite=True)
    assert t.labels.tolist() == [1, 3] and t.metadata["n_removed_nonfinite"] == 1


def test_writing_text_is_atomic_and_range_checked(tmp_path):
    path = write_scene(Scene(np.zeros((2, 3))), tmp_path / "s.xyz")
    before = path.read_bytes()
    with pytest.raises(ValueError, match=r"s\.xyz: cannot write field 'labels': row 1"):
        write_scene(Scene(np.zeros((2, 3)), labels=[0, 2**40]), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.xyz"]  # no temporary left


# -- .npy -----------------------------------------------------------------------------
def test_npy_round_trip_keeps_every_field(tmp_path, rng):
    s = _full_scene(rng)
    s = s.replace(metadata=dict(s.metadata, extra_fields={"hist": rng.random((40, 4))}))
    t = read_scene(write_scene(s, tmp_path / "s.npy"))
    _assert_same(s, t)
    assert t.labels.dtype.kind == "U"  # strings stored as strings
    np.testing.assert_array_equal(t.metadata["extra_fields"]["hist"],
                                  s.metadata["extra_fields"]["hist"])
    arr = np.load(tmp_path / "s.npy", allow_pickle=False)  # any numpy reads it, no pickle
    assert arr.dtype.names[:6] == ("x", "y", "z", "r", "g", "b")
    assert t.metadata["format"] == "npy structured"


@pytest.mark.parametrize("width", [3, 6, 7])
def test_npy_plain_arrays(tmp_path, rng, width):
    pts = rng.normal(size=(9, 3))
    rgb = rng.integers(0, 256, (9, 3))
    lab = rng.integers(-1, 4, (9, 1))
    arr = np.hstack([pts, rgb, lab])[:, :width]
    np.save(tmp_path / "a.npy", arr)
    t = read_scene(tmp_path / "a.npy")
    np.testing.assert_array_equal(t.points, pts)
    if width >= 6:
        np.testing.assert_array_equal(t.colors, rgb / 255)
    else:
        assert t.colors is None
    if width == 7:  # x y z r g b labels, labels as stored (-1 unlabelled)
        assert t.labels.tolist() == lab.ravel().tolist()
    else:
        assert t.labels is None


def test_npy_plain_array_columns_and_0_1_colours(tmp_path, rng):
    arr = np.hstack([rng.random((5, 3)), rng.random((5, 3)), rng.integers(0, 3, (5, 1))])
    np.save(tmp_path / "a.npy", arr.astype(np.float32))
    t = read_scene(tmp_path / "a.npy", columns=["x", "y", "z", "r", "g", "b", "segments"])
    np.testing.assert_array_equal(t.colors, arr[:, 3:6].astype(np.float32))  # 0-1 kept
    assert t.segments.tolist() == arr[:, 6].astype(int).tolist()
    assert t.metadata["color_range"] == "0-1"


def test_npy_structured_array_of_another_tool(tmp_path, rng):
    rec = np.zeros(6, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"),
                             ("green", "u1"), ("blue", "u1"), ("label", "<i2"),
                             ("intensity", "<u2")])
    for f in ("x", "y", "z"):
        rec[f] = rng.random(6)
    rec["red"] = np.arange(6) * 51
    rec["label"] = [0, 1, 2, 0, 1, 2]
    rec["intensity"] = np.arange(6) * 1000
    np.save(tmp_path / "s.npy", rec)
    t = read_scene(tmp_path / "s.npy")
    np.testing.assert_array_equal(t.points[:, 0], rec["x"].astype(float))
    np.testing.assert_array_equal(t.colors[:, 0], np.arange(6) * 51 / 255)
    assert t.labels.tolist() == [-1, 1, 2, -1, 1, 2]  # "label": 0 is unlabelled
    assert t.metadata["extra_fields"]["intensity"].tolist() == list(range(0, 6000, 1000))


class _Boom:
    """Unpickling it would create the file ``_Boom.marker``."""

    marker = None

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_npy_object_array_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    _Boom.marker = marker
    arr = np.array([_Boom(), _Boom(), _Boom()], dtype=object)
    np.save(tmp_path / "o.npy", arr, allow_pickle=True)
    with pytest.raises(ValueError, match=r"o\.npy: the array holds Python objects .*refused"):
        read_scene(tmp_path / "o.npy")
    assert not marker.exists()
    # a structured array with an object field too
    rec = np.zeros(2, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("o", "O")])
    np.save(tmp_path / "r.npy", rec, allow_pickle=True)
    with pytest.raises(ValueError, match=r"r\.npy: the array holds Python objects"):
        read_scene(tmp_path / "r.npy")


def test_npy_header_declaring_more_than_the_file_is_refused_before_allocating(tmp_path):
    with open(tmp_path / "big.npy", "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": (4_000_000_000, 3)})
        fh.write(np.zeros((4, 3)).tobytes())
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"big\.npy: truncated: the header declares an "
                                             r"array of shape \(4000000000, 3\)"):
            read_scene(tmp_path / "big.npy")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2**20  # not the 96 GB declared


@pytest.mark.parametrize("make, message", [
    (lambda p: np.save(p, np.zeros((4, 2))), r"shape \(4, 2\).*need numbers of shape \(n, k\)"),
    (lambda p: np.save(p, np.zeros((2, 3, 3))), r"shape \(2, 3, 3\)"),
    (lambda p: np.save(p, np.array(["a", "b"])), "dtype <U1"),
    (lambda p: np.save(p, np.zeros((0, 3))), "holds 0 points"),
    (lambda p: p.write_bytes(b"not numpy at all"), r"not a \.npy file"),
    (lambda p: p.write_bytes(b""), "the file is empty"),
    (lambda p: p.write_bytes(b"\x93NUMPY\x01\x00\x10\x00{'descr': os.sy"), "bad .npy header"),
    (lambda p: p.write_bytes(b"\x93NUMPY\x01\x00\x40\x00" + b"__import__('os').system('x')"
                             .ljust(64)), "bad .npy header"),
])
def test_malformed_npy(tmp_path, make, message):
    path = tmp_path / "m.npy"
    make(path)
    with pytest.raises(ValueError, match=r"m\.npy: .*" + message):
        read_scene(path)


def test_npy_truncated_data(tmp_path):
    np.save(tmp_path / "t.npy", np.zeros((100, 3)))
    raw = (tmp_path / "t.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(raw[:-8])
    with pytest.raises(ValueError, match=r"t\.npy: truncated: .*\(100, 3\)"):
        read_scene(tmp_path / "t.npy")


def test_npy_columns_on_a_structured_array_is_an_error(tmp_path, rng):
    write_scene(Scene(rng.random((3, 3))), tmp_path / "s.npy")
    with pytest.raises(ValueError, match="columns= is for plain"):
        read_scene(tmp_path / "s.npy", columns=("x", "y", "z"))


# -- LAS / LAZ ------------------------------------------------------------------------
@pytest.fixture
def laspy():
    return pytest.importorskip("laspy", reason="laspy is not installed: pip install -e '.[las]'")


def _las(laspy, rng, n=50, point_format=3, rgb=True, classification=True, bits=16):
    header = laspy.LasHeader(point_format=point_format,
                             version="1.4" if point_format >= 6 else "1.2")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [100.0, -20.0, 0.0]
    las = laspy.LasData(header)
    las.x = 100 + rng.random(n) * 10
    las.y = -20 + rng.random(n) * 10
    las.z = rng.random(n) * 3
    if rgb:
        top = 2**bits
        las.red, las.green, las.blue = (rng.integers(0, top, n).astype(np.uint16)
                                        for _ in range(3))
    if classification:
        las.classification = rng.integers(0, 7, n).astype(np.uint8)
    las.intensity = rng.integers(0, 65536, n).astype(np.uint16)
    return las


@pytest.mark.parametrize("ext", ["las", "laz"])
@pytest.mark.parametrize("point_format", [3, 7])
def test_las_round_trip(laspy, tmp_path, rng, ext, point_format):
    if ext == "laz":
        pytest.importorskip("lazrs", reason="lazrs is not installed: pip install -e '.[las]'")
    las = _las(laspy, rng, point_format=point_format)
    las.write(tmp_path / f"s.{ext}")
    t = read_scene(tmp_path / f"s.{ext}")
    want = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    np.testing.assert_array_equal(t.points, want)  # the scaled coordinates, exactly
    rgb = np.column_stack([las.red, las.green, las.blue])
    np.testing.assert_array_equal(t.colors, rgb / 65535)
    cls = np.asarray(las.classification).astype(int)
    assert t.labels.tolist() == np.where(cls == 0, -1, cls).tolist()
    np.testing.assert_array_equal(t.metadata["extra_fields"]["intensity"], las.intensity)
    assert t.metadata["format"] == f"{ext} {'1.4' if point_format == 7 else '1.2'} point " \
                                   f"format {point_format}"
    assert t.metadata["las_scales"] == [0.001] * 3 and t.metadata["color_range"] == "0-65535"


def test_las_without_rgb_or_classes(laspy, tmp_path, rng):
    las = _las(laspy, rng, point_format=1, rgb=False, classification=False)  # format 1: no colour
    las.write(tmp_path / "n.las")
    t = read_scene(tmp_path / "n.las")
    assert t.colors is None and t.labels is None  # all classification 0: never classified
    assert "color_range" not in t.metadata
    np.testing.assert_array_equal(t.points[:, 2], np.asarray(las.z))


def test_las_8_bit_colours_in_16_bit_fields(laspy, tmp_path, rng):
    las = _las(laspy, rng, bits=8)
    las.red[0] = 255
    las.write(tmp_path / "c.las")
    t = read_scene(tmp_path / "c.las")
    np.testing.assert_array_equal(t.colors[:, 0], np.asarray(las.red) / 255)
    assert t.metadata["color_range"].startswith("0-255")


def test_las_truncated_and_garbage(laspy, tmp_path, rng):
    las = _las(laspy, rng, n=10)
    las.write(tmp_path / "a.las")
    raw = (tmp_path / "a.las").read_bytes()
    record = las.header.point_format.size
    # cut at a record boundary: laspy itself returns 9 points without a word
    (tmp_path / "t.las").write_bytes(raw[:-record])
    with pytest.raises(ValueError, match=r"t\.las: truncated: the header declares 10 points "
                                         r"of 34 bytes \(340 bytes\), the data holds 306"):
        read_scene(tmp_path / "t.las")
    (tmp_path / "g.las").write_bytes(np.random.default_rng(1).bytes(400))
    with pytest.raises(ValueError, match=r"g\.las: bad LAS header"):
        read_scene(tmp_path / "g.las")
    (tmp_path / "e.las").write_bytes(b"")
    with pytest.raises(ValueError, match=r"e\.las: the file is empty"):
        read_scene(tmp_path / "e.las")


def test_laz_with_a_count_beyond_its_data_in_bounded_memory(laspy, tmp_path, rng):
    pytest.importorskip("lazrs")
    las = _las(laspy, rng, n=10)
    las.write(tmp_path / "a.laz")
    raw = bytearray((tmp_path / "a.laz").read_bytes())
    struct.pack_into("<I", raw, 107, 400_000_000)  # the legacy point count of the header
    (tmp_path / "big.laz").write_bytes(bytes(raw))
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"big\.laz: (corrupt point data|truncated)"):
            read_scene(tmp_path / "big.laz")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 200 * 2**20  # a chunk of points, not the 13.6 GB the header declares


def test_las_without_laspy_or_lazrs_names_the_extra(laspy, tmp_path, rng, monkeypatch):
    _las(laspy, rng).write(tmp_path / "s.laz")
    monkeypatch.setattr(laspy.LazBackend, "detect_available", staticmethod(lambda: ()))
    with pytest.raises(ImportError, match=r"s\.laz: reading LAZ needs lazrs.*\[las\]"):
        read_scene(tmp_path / "s.laz")
    monkeypatch.setitem(sys.modules, "laspy", None)
    with pytest.raises(ImportError, match=r"\.laz files needs laspy.*sklearn-scenecrf\[las\]"):
        read_scene(tmp_path / "s.laz")


# -- S3DIS ----------------------------------------------------------------------------
def _s3dis_room(tmp_path, rng, objects=(("chair", 2), ("chair", 10), ("table", 1),
                                        ("wall", 3))):
    room = tmp_path / "Area_1" / "office_1"
    (room / "Annotations").mkdir(parents=True)
    parts = {}
    for cls, k in objects:
        n = int(rng.integers(3, 9))
        xyz = np.round(rng.random((n, 3)) * 5, 3)
        rgb = rng.integers(0, 256, (n, 3))
        parts[f"{cls}_{k}"] = (cls, xyz, rgb)
        np.savetxt(room / "Annotations" / f"{cls}_{k}.txt", np.hstack([xyz, rgb]),
                   fmt=["%.3f"] * 3 + ["%d"] * 3)
    # the room's own file (the same points, unlabelled) is not read
    (room / "office_1.txt").write_text("0 0 0 1 2 3\n")
    return room, parts


def test_s3dis_room_labels_and_instances(tmp_path, rng):
    room, parts = _s3dis_room(tmp_path, rng)
    t = read_scene(room)
    order = ["chair_2", "chair_10", "table_1", "wall_3"]  # by class, then number
    assert t.metadata["instances"] == order and t.name == "office_1"
    np.testing.assert_array_equal(t.points, np.vstack([parts[k][1] for k in order]))
    np.testing.assert_array_equal(t.colors, np.vstack([parts[k][2] for k in order]) / 255)
    want_labels = np.concatenate([[parts[k][0]] * len(parts[k][1]) for k in order])
    assert t.labels.tolist() == want_labels.tolist()
    ids = np.concatenate([[i] * len(parts[k][1]) for i, k in enumerate(order)])
    np.testing.assert_array_equal(t.metadata["extra_fields"]["instance"], ids)
    assert t.segments is None and t.metadata["format"] == "s3dis"
    u = read_scene(room / "Annotations", instances_as_segments=True)
    np.testing.assert_array_equal(u.segments, ids)
    assert u.name == "office_1"
    # kept through a write and a read: the instance ids are an extra field
    v = read_scene(write_scene(t, tmp_path / "room.ply"))
    np.testing.assert_array_equal(v.metadata["extra_fields"]["instance"], ids)
    assert v.labels.tolist() == t.labels.tolist()


def test_s3dis_malformed(tmp_path, rng):
    room, _ = _s3dis_room(tmp_path, rng)
    empty = tmp_path / "empty_room"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"empty_room: a folder is read as an S3DIS room, "
                                         "but it has no Annotations folder"):
        read_scene(empty)
    (empty / "Annotations").mkdir()
    with pytest.raises(ValueError, match=r"Annotations: no <class>_<k>\.txt annotation files"):
        read_scene(empty)
    bad = room / "Annotations" / "table_1.txt"
    bad.write_text("1 2 3 4 5 6\n1 2 3 4 5\n")
    with pytest.raises(ValueError, match=r"table_1\.txt: line 2 holds 5 values"):
        read_scene(room)
    bad.write_text("1 2 3 4 5 6\n1 2 3 4 5 256\n")
    with pytest.raises(ValueError, match=r"table_1\.txt: line 2: colour 'b' is 256, outside "
                                         "0-255"):
        read_scene(room)
    bad.write_text("1 2 3 4 5 6 7\n")
    with pytest.raises(ValueError, match=r"table_1\.txt: line 1 holds 7 values, not the 6"):
        read_scene(room)
    bad.write_text("1 2 3 0 0 0\n")
    (room / "Annotations" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match=r"notes\.txt: not an S3DIS annotation file name"):
        read_scene(room)


def test_s3dis_empty_annotation_keeps_its_instance_id(tmp_path, rng):
    room, parts = _s3dis_room(tmp_path, rng)
    (room / "Annotations" / "chair_10.txt").write_text("")
    t = read_scene(room)
    assert t.metadata["instances"] == ["chair_2", "chair_10", "table_1", "wall_3"]
    assert 1 not in set(t.metadata["extra_fields"]["instance"].tolist())
    assert t.n_points == sum(len(parts[k][1]) for k in ("chair_2", "table_1", "wall_3"))


# -- options and attributes across the formats -----------------------------------------
def test_options_for_another_format_are_errors(tmp_path, rng):
    path = write_scene(Scene(rng.random((3, 3))), tmp_path / "s.pcd")
    with pytest.raises(ValueError, match=r"s\.pcd: columns= applies to \.xyz, \.pts, \.txt"):
        read_scene(path, columns=("x", "y", "z"))
    with pytest.raises(ValueError, match=r"s\.pcd: instances_as_segments=True applies to "
                                         "S3DIS"):
        read_scene(path, instances_as_segments=True)
    with pytest.raises(TypeError, match="instances_as_segments must be True or False"):
        read_scene(path, instances_as_segments="yes")


@pytest.mark.parametrize("ext, binary", [("pcd", True), ("pcd", False), ("ply", True),
                                         ("ply", False), ("xyz", True), ("npy", True)])
def test_attributes_round_trip(tmp_path, rng, ext, binary):
    att = rng.integers(0, 2, (12, 4))
    names = ["heavy", "flat-horizontal-surfaces", "two words", "naïve"]
    s = Scene(rng.random((12, 3)), attributes=att, attribute_names=names)
    path = write_scene(s, tmp_path / f"s.{ext}", binary=binary)
    t = read_scene(path)
    np.testing.assert_array_equal(t.attributes, att)
    assert t.attributes.dtype == np.int8 and t.attribute_names == tuple(names)
    assert "extra_fields" not in t.metadata  # the attr_ fields are not left as extras


def test_attribute_field_not_0_or_1_names_field_and_row(tmp_path):
    path = _write(tmp_path, "a.ply", "ply\nformat ascii 1.0\nelement vertex 3\n"
                  "property float x\nproperty float y\nproperty float z\n"
                  "property uchar attr_heavy\nend_header\n0 0 0 1\n1 1 1 0\n2 2 2 2\n")
    with pytest.raises(ValueError, match=r"a\.ply: attribute field 'attr_heavy': row 2 "
                                         r"\(0-based point index\) holds 2, not 0 or 1"):
        read_scene(path)


def test_laz_decompressor_crash_is_a_value_error(laspy, tmp_path, rng, monkeypatch):
    # lazrs aborts the process on some corrupt chunks: it runs in a child process, whose
    # death is an error naming the file
    pytest.importorskip("lazrs")
    _las(laspy, rng).write(tmp_path / "s.laz")
    monkeypatch.setattr(_formats, "_LAZ_CHILD", "import os; os.abort()")
    with pytest.raises(ValueError, match=r"s\.laz: corrupt LAZ: the decompressor \(lazrs\) "
                                         "failed with exit status"):
        read_scene(tmp_path / "s.laz")


def test_laz_header_counts_that_would_make_lazrs_allocate_are_refused(laspy, tmp_path, rng):
    pytest.importorskip("lazrs")
    las = _las(laspy, rng, n=20)
    las.write(tmp_path / "a.laz")
    raw = (tmp_path / "a.laz").read_bytes()
    offset = struct.unpack_from("<I", raw, 96)[0]
    (table,) = struct.unpack_from("<q", raw, offset)
    bad = bytearray(raw)
    struct.pack_into("<I", bad, table + 4, 2**31)  # the chunk table's number of chunks
    (tmp_path / "c.laz").write_bytes(bytes(bad))
    with pytest.raises(ValueError, match=r"c\.laz: corrupt LAZ: a chunk table of 2147483648 "
                                         "chunks"):
        read_scene(tmp_path / "c.laz")
    bad = bytearray(raw)
    at = raw.index(b"laszip encoded") - 2 + 54 + 12  # the VLR's chunk size
    struct.pack_into("<I", bad, at, 2**30)
    (tmp_path / "k.laz").write_bytes(bytes(bad))
    with pytest.raises(ValueError, match=r"k\.laz: corrupt LAZ: chunks of 1073741824 points"):
        read_scene(tmp_path / "k.laz")
    bad = bytearray(raw)
    struct.pack_into("<I", bad, 100, 10**9)  # number of VLRs: laspy would loop a billion times
    (tmp_path / "v.laz").write_bytes(bytes(bad))
    with pytest.raises(ValueError, match=r"v\.laz: bad LAS header: 1000000000 variable-length "
                                         "records cannot fit"):
        read_scene(tmp_path / "v.laz")
