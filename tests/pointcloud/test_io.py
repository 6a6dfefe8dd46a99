"""Reading and writing scenes as PCD / PLY point clouds (sklearn_scenecrf.io)."""

import json
import re
import struct
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from sklearn_scenecrf.pointcloud import (
    SUPPORTED_EXTENSIONS,
    UNLABELLED_COLOR,
    Scene,
    class_colors,
    read_scene,
    write_labelled_scene,
    write_scene,
)

FORMATS = [("pcd", True), ("pcd", False), ("ply", True), ("ply", False)]
FIELDS = ("points", "colors", "normals", "camera_index", "segments", "labels")


def _full_scene(rng, n=40):
    return Scene(rng.normal(size=(n, 3)), colors=rng.random((n, 3)),
                 normals=rng.normal(size=(n, 3)), camera_index=rng.integers(-1, 3, n),
                 segments=rng.integers(-1, 6, n),
                 labels=rng.choice(["wall", "floor", "", "table top", "sofá"], n),
                 metadata={"distance": rng.random(n)})


def _assert_same(a, b):
    for key in FIELDS:
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            assert x.shape == y.shape and np.array_equal(x, y), key


@pytest.mark.parametrize("ext, binary", FORMATS)
def test_round_trip_keeps_every_field(tmp_path, rng, ext, binary):
    s = _full_scene(rng)
    path = write_scene(s, tmp_path / f"s.{ext}", binary=binary)
    t = read_scene(path)
    _assert_same(s, t)  # float64 exact, also in ASCII
    assert t.labels.dtype.kind == "U"
    assert t.metadata["classes"] == ["floor", "sofá", "table top", "wall"]
    np.testing.assert_array_equal(t.metadata["distance"], s.metadata["distance"])
    assert t.name == "s" and t.metadata["format"].startswith(ext)
    header = path.read_bytes()[:2000].decode("latin-1")
    assert "scenecrf_classes floor sof%C3%A1 table%20top wall" in header


@pytest.mark.parametrize("ext, binary", FORMATS)
def test_round_trip_int_labels_without_colours(tmp_path, rng, ext, binary):
    s = Scene(rng.random((7, 3)), labels=[-1, 0, 1, 2, 0, -1, 5])
    t = read_scene(write_scene(s, tmp_path / f"s.{ext}", binary=binary))
    _assert_same(s, t)
    assert t.colors is None and t.normals is None and t.segments is None
    assert t.labels.dtype == np.int64 and "classes" not in t.metadata


def test_class_order_from_metadata_and_extra_fields_round_trip(tmp_path, rng):
    s = Scene(rng.random((5, 3)), labels=["b", "b", "a", "", "b"],
              metadata={"classes": ["c", "b", "a"],
                        "extra_fields": {"intensity": np.arange(5, dtype=np.float32),
                                         "hist": np.arange(10.0).reshape(5, 2)}})
    t = read_scene(write_scene(s, tmp_path / "s.pcd", binary=False))
    assert t.metadata["classes"] == ["c", "b", "a"]  # codes stay stable
    assert t.labels.tolist() == ["b", "b", "a", "", "b"]
    np.testing.assert_array_equal(t.metadata["extra_fields"]["intensity"], np.arange(5))
    np.testing.assert_array_equal(t.metadata["extra_fields"]["hist"],
                                  s.metadata["extra_fields"]["hist"])


def test_colors_override(tmp_path, rng):
    s = _full_scene(rng, 6)
    over = np.tile([0.0, 0.25, 1.0], (6, 1))
    for ext in ("pcd", "ply"):
        t = read_scene(write_scene(s, tmp_path / f"o.{ext}", colors=over))
        np.testing.assert_array_equal(t.colors, over)
    with pytest.raises(ValueError, match="shape"):
        write_scene(s, tmp_path / "bad.ply", colors=over[:3])


CORNELL = """# .PCD v.7 - Point Cloud Data file format
VERSION .7
FIELDS x y z rgb cameraIndex distance segment label
SIZE 4 4 4 4 4 4 4 4
TYPE F F F F I F I I
COUNT 1 1 1 1 1 1 1 1
WIDTH 5
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS 5
DATA ascii
0.1 0.2 1.5 2.3418052e-38 0 1.52 3 0
-0.25 0.75 2 9.1476764e-41 0 2.01 3 7
nan nan nan 3.5733111e-43 1 nan 0 0
1.0 -1.0 0.5 1.1777947e-38 1 0.83 4 2
2.5 0.5 0.25 8405024 2 1.1 0 7
"""


def test_cornell_ascii_pcd(tmp_path):
    path = tmp_path / "scene1.pcd"
    path.write_text(CORNELL)
    with pytest.raises(ValueError, match=r"1 of 5 points.*remove_nonfinite=True"):
        read_scene(path)
    s = read_scene(path, remove_nonfinite=True)
    assert s.n_points == 4 and s.metadata["n_removed_nonfinite"] == 1
    np.testing.assert_array_equal(s.points[0], [0.1, 0.2, 1.5])  # ASCII read as float64
    # packed float rgb (old PCL) and the integer bits (new PCL) 0x804020
    np.testing.assert_array_equal(s.colors * 255, [[255, 0, 0], [0, 255, 0],
                                                   [128, 64, 32], [128, 64, 32]])
    assert s.labels.tolist() == [-1, 7, 2, 7]  # Cornell 0 = unlabelled
    assert s.segments.tolist() == [3, 3, 4, 0]
    assert s.camera_index.tolist() == [0, 0, 1, 2]
    np.testing.assert_allclose(s.metadata["distance"], [1.52, 2.01, 0.83, 1.1])
    assert s.normals is None and s.name == "scene1"


def test_nonfinite_ply_rows_dropped_consistently(tmp_path):
    path = tmp_path / "n.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                    "property float y\nproperty float z\nproperty uchar red\n"
                    "property uchar green\nproperty uchar blue\nproperty int labels\n"
                    "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0 255 0 0 1\n1 inf 0 0 255 0 2\n2 2 2 0 0 255 3\n3 0 1 2\n")
    with pytest.raises(ValueError, match="remove_nonfinite"):
        read_scene(path)
    s = read_scene(path, remove_nonfinite=True)
    assert s.labels.tolist() == [1, 3]
    np.testing.assert_array_equal(s.colors, [[1, 0, 0], [0, 0, 1]])  # uchar / 255
    path.write_text(path.read_text().replace("0 0 0 255", "nan 0 0 255")
                    .replace("2 2 2 0", "2 nan 2 0"))
    with pytest.raises(ValueError, match="no finite points"):
        read_scene(path, remove_nonfinite=True)


def test_write_labelled_scene(tmp_path, rng):
    s = _full_scene(rng, 30)
    pred = rng.choice(["wall", "floor", ""], 30)
    t = read_scene(write_labelled_scene(s, tmp_path / "p.ply", pred))
    assert t.labels.tolist() == pred.tolist()
    palette = class_colors(t.metadata["classes"])
    want = np.array([palette[t.metadata["classes"].index(p)] if p else UNLABELLED_COLOR
                     for p in pred])
    np.testing.assert_array_equal(t.colors, want)
    np.testing.assert_array_equal(t.segments, s.segments)  # other fields kept
    # int labels: colour k for class k, across files; explicit classes
    u = read_scene(write_labelled_scene(Scene(np.zeros((3, 3)), labels=[2, -1, 0]),
                                        tmp_path / "i.pcd"))
    np.testing.assert_array_equal(u.colors, [class_colors(3)[2], UNLABELLED_COLOR,
                                             class_colors(3)[0]])
    v = read_scene(write_labelled_scene(s, tmp_path / "c.pcd", pred,
                                        classes=["floor", "wall", "x"]))
    assert v.metadata["classes"] == ["floor", "wall", "x"]
    with pytest.raises(ValueError, match="no labels"):
        write_labelled_scene(Scene(np.zeros((2, 3))), tmp_path / "n.ply")


def test_class_colors():
    c = class_colors(45)
    assert c.shape == (45, 3) and c.min() >= 0 and c.max() <= 1
    assert len(np.unique(c.round(3), axis=0)) == 45
    np.testing.assert_allclose(class_colors(["a"])[0], [0x1f / 255, 0x77 / 255, 0xb4 / 255])
    np.testing.assert_array_equal(class_colors(3), c[:3])
    assert class_colors(0).shape == (0, 3)


def test_binary_compressed_pcd_decoded_by_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(np.arange(12, dtype=np.float32).reshape(4, 3))
    pc.point.colors = o3d.core.Tensor(np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255],
                                                [1, 2, 3]], dtype=np.uint8))
    for key, dt, vals in (("cameraIndex", np.int32, [0, 0, 1, 1]),
                          ("distance", np.float32, [1, 2, 3, 4]),
                          ("segment", np.int32, [5, 5, 6, 6]), ("label", np.int32, [0, 1, 2, 0])):
        pc.point[key] = o3d.core.Tensor(np.array(vals, dt).reshape(-1, 1))
    path = tmp_path / "c.pcd"
    o3d.t.io.write_point_cloud(str(path), pc, compressed=True)
    assert b"DATA binary_compressed" in path.read_bytes()
    s = read_scene(path)
    np.testing.assert_array_equal(s.points, np.arange(12).reshape(4, 3))
    np.testing.assert_array_equal(s.colors * 255,
                                  [[255, 0, 0], [0, 255, 0], [0, 0, 255], [1, 2, 3]])
    assert s.labels.tolist() == [-1, 1, 2, -1] and s.segments.tolist() == [5, 5, 6, 6]
    np.testing.assert_array_equal(s.metadata["distance"], [1, 2, 3, 4])
    path.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(ValueError, match="binary_compressed"):
        read_scene(path)


# -- errors -----------------------------------------------------------------------
def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_scene(tmp_path / "nope.pcd")
    (tmp_path / "s.obj").write_text("v 0 0 0\n")
    for call in (lambda: read_scene(tmp_path / "s.obj"),
                 lambda: write_scene(Scene(np.zeros((1, 3))), tmp_path / "s.obj")):
        with pytest.raises(ValueError, match=r"s\.obj: unsupported point-cloud extension "
                                             r"'\.obj'.*\.pcd, \.ply, \.xyz, \.pts, \.txt, \.npy"):
            call()
    assert SUPPORTED_EXTENSIONS == (".pcd", ".ply", ".xyz", ".pts", ".txt", ".npy", ".las",
                                    ".laz")
    # LAS/LAZ are read, not written: the message says so
    with pytest.raises(ValueError, match=r"'\.las' for writing \(read only\)"):
        write_scene(Scene(np.zeros((1, 3))), tmp_path / "s.las")
    assert not (tmp_path / "s.las").exists()


def _ascii_pcd(tmp_path, rows, points=3, extra_header=""):
    path = tmp_path / "t.pcd"
    path.write_text(f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                    f"{extra_header}WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA ascii\n"
                    + rows)
    return path


@pytest.mark.parametrize("rows, points, header, match", [
    ("0 0 0\n1 1 1\n", 3, "", "truncated.*declares 3 points.*2 rows"),
    ("0 0 0\n1 1 1\n2 2 2\n3 3 3\n", 3, "", "more data rows"),
    ("0 0 0\n1 x 1\n2 2 2\n", 3, "", "bad ASCII data.*'x'"),
    ("0 0 0\n1 1\n2 2 2\n", 3, "", "bad ASCII data"),
    ("", 3, "", "no data rows"),
    ("", 0, "", "0 points"),
    ("0 0 0\n", 1, "BOGUS 1\n", "bad PCD header: unexpected line"),
    ("0 0 0\n", 1, "SIZE 4 4\n", "3 FIELDS but 2 SIZE"),
])
def test_corrupt_ascii_pcd(tmp_path, rows, points, header, match):
    path = _ascii_pcd(tmp_path, rows, points, header)
    with pytest.raises(ValueError, match=match) as info:
        read_scene(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("ext", ["pcd", "ply"])
def test_truncated_binary_garbage_and_empty(tmp_path, rng, ext):
    path = write_scene(_full_scene(rng, 20), tmp_path / f"s.{ext}")
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ValueError, match="truncated.*20 points.*19 points"):
        read_scene(path)
    path.write_bytes(rng.integers(0, 256, 500).astype(np.uint8).tobytes())
    with pytest.raises(ValueError, match=f"{path}.*bad {ext.upper()} header"):
        read_scene(path)
    path.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        read_scene(path)


def test_bad_ply_headers(tmp_path):
    path = tmp_path / "b.ply"
    head = "ply\nformat ascii 1.0\n"
    for text, match in [(head + "element face 1\nproperty float x\nend_header\n1\n",
                         "no vertex element"),
                        ("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n",
                         "0 points"),
                        (head + "element vertex 1\nproperty float x\n", "never ends"),
                        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                         "property float y\nend_header\n1 2\n", "no z field")]:
        path.write_text(text)
        with pytest.raises(ValueError, match=match):
            read_scene(path)


# -- no garbage from a bad file: every count checked, integer ranges, atomic writes ---------
def _read_in_subprocess(paths):
    """``read_scene`` on each path in a fresh interpreter: a crash (Open3D used to
    segfault on some of these files) fails the test instead of killing pytest.
    Returns ``(exception type name or "parsed", message)`` per path."""
    code = ("import json, sys\n"
            "from sklearn_scenecrf.pointcloud import read_scene\n"
            "out = []\n"
            "for p in sys.argv[1:]:\n"
            "    try:\n"
            "        s = read_scene(p)\n"
            "        out.append(['parsed', str(s.n_points)])\n"
            "    except Exception as exc:\n"
            "        out.append([type(exc).__name__, str(exc)])\n"
            "print(json.dumps(out))\n")
    proc = subprocess.run([sys.executable, "-c", code, *map(str, paths)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, f"the reader crashed (return code {proc.returncode}): " \
                                 f"{proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _open3d_compressed(path, n):
    o3d = pytest.importorskip("open3d")
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(np.arange(3.0 * n, dtype=np.float32).reshape(n, 3))
    pc.point["label"] = o3d.core.Tensor(np.arange(n, dtype=np.int32).reshape(-1, 1))
    o3d.t.io.write_point_cloud(str(path), pc, compressed=True)
    raw = path.read_bytes()
    assert b"DATA binary_compressed" in raw and f"POINTS {n}\n".encode() in raw
    return raw


def test_binary_compressed_declared_counts_must_match_the_data(tmp_path):
    # POINTS 100, 400 or 1,000,000 on the data of 10 points gave garbage points (100,
    # 400) or a segfault (1,000,000) through Open3D
    raw = _open3d_compressed(tmp_path / "valid.pcd", 10)
    paths = []
    for count in (100, 400, 1_000_000):
        both = raw.replace(b"POINTS 10\n", f"POINTS {count}\n".encode()).replace(
            b"WIDTH 10\n", f"WIDTH {count}\n".encode())
        only = raw.replace(b"POINTS 10\n", f"POINTS {count}\n".encode())
        for kind, data in (("both", both), ("points", only)):
            paths.append(tmp_path / f"c{count}-{kind}.pcd")
            paths[-1].write_bytes(data)
    results = _read_in_subprocess(paths)
    for path, (kind, message) in zip(paths, results):
        count = path.stem[1:].split("-")[0]
        assert kind == "ValueError", (path.name, kind, message)
        assert str(path) in message, message
        assert f"declares {count} points" in message or f"POINTS {count} " in message, message
        if path.stem.endswith("both"):  # the compressed block's own size: 10 points of 16 B
            assert "decompresses to 160 bytes (10 points)" in message, message
        else:
            assert "WIDTH x HEIGHT = 10 x 1 = 10" in message, message


def _lzf_literals(data):
    """A valid LZF stream of literal runs only (32 bytes at most each)."""
    out = bytearray()
    for i in range(0, len(data), 32):
        chunk = data[i:i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def _compressed_pcd(path, columns, *, points=None, sizes=None, block=None, extra=b""):
    """A binary_compressed PCD of float32 ``columns`` (name -> array), fields one after
    the other; ``points`` and ``sizes`` (compressed, decompressed) override the counts."""
    n = len(next(iter(columns.values())))
    body = b"".join(np.asarray(v, "<f4").tobytes() for v in columns.values())
    comp = _lzf_literals(body) if block is None else block
    csize, usize = sizes or (len(comp), len(body))
    k = len(columns)
    head = (f"VERSION 0.7\nFIELDS {' '.join(columns)}\nSIZE {' '.join(['4'] * k)}\n"
            f"TYPE {' '.join(['F'] * k)}\nCOUNT {' '.join(['1'] * k)}\nWIDTH {points or n}\n"
            f"HEIGHT 1\nPOINTS {points or n}\nDATA binary_compressed\n").encode()
    path.write_bytes(head + struct.pack("<II", csize, usize) + comp + extra)
    return path


def test_binary_compressed_decoded_exactly(tmp_path):
    # our LZF decoder against Open3D's encoder (back references, overlapping copies)
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(0)
    n = 3000
    pts = np.round(rng.random((n, 3)), 2).astype(np.float32)  # repeats: back references
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(pts)
    pc.point["segment"] = o3d.core.Tensor(np.repeat(np.arange(30, dtype=np.int32), 100)
                                          .reshape(-1, 1))
    path = tmp_path / "big.pcd"
    o3d.t.io.write_point_cloud(str(path), pc, compressed=True)
    s = read_scene(path)
    np.testing.assert_array_equal(s.points, pts)
    np.testing.assert_array_equal(s.segments, np.repeat(np.arange(30), 100))
    # hand-made stream: literals only, and a copy that overlaps its own output
    p = _compressed_pcd(tmp_path / "lit.pcd", {"x": [1, 2], "y": [3, 4], "z": [5, 6]})
    np.testing.assert_array_equal(read_scene(p).points, [[1, 3, 5], [2, 4, 6]])
    zeros = np.zeros(3 * 4 * 4, np.uint8).tobytes()  # 12 zero floats: 1 literal + 1 copy
    block = bytes([0, 0]) + bytes([(7 << 5) | 0, 47 - 9, 0])  # 1 byte, then 47 from 1 back
    p = _compressed_pcd(tmp_path / "ovl.pcd", {"x": np.zeros(4), "y": np.zeros(4),
                                              "z": np.zeros(4)}, block=block,
                        sizes=(len(block), len(zeros)))
    np.testing.assert_array_equal(read_scene(p).points, np.zeros((4, 3)))


def test_the_compiled_lzf_decoder_is_the_python_one(tmp_path):
    # Open3D's LZF blocks, then every one-byte change and truncation of one: the same
    # bytes, or both refuse it (the Python decoder then says why)
    o3d = pytest.importorskip("open3d")
    from sklearn_scenecrf.pointcloud import _io

    if _io._lzf_kernel() is None:
        pytest.skip("numba does not import: only the Python decoder exists")
    rng = np.random.default_rng(1)
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(np.round(rng.random((400, 3)), 2).astype(np.float32))
    path = tmp_path / "c.pcd"
    o3d.t.io.write_point_cloud(str(path), pc, compressed=True)
    raw = path.read_bytes()
    start = raw.index(b"binary_compressed\n") + len(b"binary_compressed\n")
    length, size = struct.unpack_from("<II", raw, start)
    block = bytearray(raw[start + 8:start + 8 + length])

    def both(data, n_out):
        out = np.empty(n_out, np.uint8)
        ok = _io._lzf_kernel()(np.frombuffer(bytes(data), np.uint8), out)
        try:
            want = _io._lzf_decompress_python("f", bytes(data), 0, len(data), n_out)
        except ValueError:
            want = None
        return (out.tobytes() if ok else None), want

    got, want = both(block, size)
    assert want is not None and got == want
    changed = 0
    for i in rng.choice(len(block), 300, replace=False):
        bad = block.copy()
        bad[i] = (bad[i] + int(rng.integers(1, 256))) % 256
        got, want = both(bad, size)
        assert got == want
        changed += want is None
    for cut in (1, 2, 7, len(block) // 2):
        assert both(block[:-cut], size) == (None, None)
    assert both(block, size - 1) == (None, None) and both(block, size + 1) == (None, None)
    assert changed > 0  # some changes are refused: the comparison covers both outcomes


@pytest.mark.parametrize("sizes, block, match", [
    ((10_000, 36), None, r"compressed block declares 10000 bytes, the file holds \d+"),
    ((4, 2_000_000), None, "declares 3 points of 12 bytes"),
    (None, bytes([31]) + bytes(5), "literal run of 32 bytes goes past the end"),
    (None, bytes([0, 0, 0x20, 5]), "back reference 6 bytes back, before the start"),
    (None, bytes([0, 0]) + bytes([0xE0, 200, 0]), "output runs past the declared 36 bytes"),
    (None, bytes([0, 0]) + bytes([0x20, 0]), "decompresses to 4 bytes, the header declares 36"),
])
def test_corrupt_compressed_block(tmp_path, sizes, block, match):
    cols = {"x": [0, 1, 2], "y": [0, 1, 2], "z": [0, 1, 2]}
    if block is not None and sizes is None:
        sizes = (len(block), 36)
    path = _compressed_pcd(tmp_path / "c.pcd", cols, sizes=sizes, block=block)
    with pytest.raises(ValueError, match=match) as info:
        read_scene(path)
    assert str(path) in str(info.value) and "binary_compressed" in str(info.value)


def test_compressed_pcd_skips_pcl_padding_fields(tmp_path):
    # PCL leaves its padding fields "_" out of the compressed data
    body = np.array([[1, 2, 3]], "<f4").T.tobytes()  # x, y, z of one point, field-major
    head = (b"VERSION 0.7\nFIELDS x _ y z\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            b"WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary_compressed\n")
    comp = _lzf_literals(body)
    path = tmp_path / "pad.pcd"
    path.write_bytes(head + struct.pack("<II", len(comp), len(body)) + comp)
    np.testing.assert_array_equal(read_scene(path).points, [[1, 2, 3]])


@pytest.mark.parametrize("fmt", ["ascii", "binary"])
def test_points_must_equal_width_times_height(tmp_path, fmt):
    s = Scene(np.arange(12.0).reshape(4, 3))
    raw = write_scene(s, tmp_path / "s.pcd", binary=fmt == "binary").read_bytes()
    path = tmp_path / "bad.pcd"
    for old, new in ((b"POINTS 4\n", b"POINTS 2\n"), (b"WIDTH 4\n", b"WIDTH 2\n"),
                     (b"HEIGHT 1\n", b"HEIGHT 2\n")):
        path.write_bytes(raw.replace(old, new))
        with pytest.raises(ValueError, match=r"POINTS \d+ is not WIDTH x HEIGHT") as info:
            read_scene(path)
        assert str(path) in str(info.value)
    path.write_bytes(raw.replace(b"WIDTH 4\nHEIGHT 1\n", b"WIDTH 2\nHEIGHT 2\n"))
    np.testing.assert_array_equal(read_scene(path).points, s.points)  # 2 x 2 = 4: fine


def _peak_bytes(call):
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        with pytest.raises(ValueError) as info:
            call()
        return tracemalloc.get_traced_memory()[1], info.value
    finally:
        tracemalloc.stop()


def _huge_count(tmp_path, ext, binary, old, new):
    """A valid file of 10 points with ``old`` replaced by ``new`` in its header: the
    reader must refuse it, naming it, with memory <= 64 MiB + 20 x the file's size."""
    s = Scene(np.random.default_rng(0).random((10, 3)), labels=np.arange(10))
    raw = write_scene(s, tmp_path / f"s.{ext}", binary=binary).read_bytes()
    assert old in raw
    raw = raw.replace(old, new)
    if b"WIDTH" in new:
        raw = raw.replace(b"POINTS 10\n", b"POINTS 100000000\n")
    path = tmp_path / f"big.{ext}"
    path.write_bytes(raw)
    peak, exc = _peak_bytes(lambda: read_scene(path))
    assert str(path) in str(exc)
    assert re.search(r"declares \d+ points", str(exc)), str(exc)
    assert peak <= 64 * 2**20 + 20 * len(raw), f"peak {peak / 2**20:.0f} MiB"


@pytest.mark.parametrize("ext, binary, old, new", [
    ("pcd", False, b"WIDTH 10\n", b"WIDTH 100000000\n"),  # POINTS too
    ("pcd", False, b"COUNT 1 1 1", b"COUNT 1 1 100000000"),
    ("pcd", True, b"COUNT 1 1 1", b"COUNT 1 1 1000000000000"),
    ("ply", False, b"element vertex 10", b"element vertex 100000000"),
])
def test_huge_declared_counts_are_refused_before_allocating(tmp_path, ext, binary, old, new):
    # ASCII: loadtxt allocated max_rows rows (2.4 GB for 10**8 points) before finding 10,
    # or reported the row width only; binary: a huge COUNT made numpy's dtype fail with a
    # message that did not name the file
    _huge_count(tmp_path, ext, binary, old, new)


@pytest.mark.parametrize("ext, binary, old, new", [
    ("pcd", True, b"WIDTH 10\n", b"WIDTH 100000000\n"),
    ("ply", True, b"element vertex 10", b"element vertex 100000000"),
    # 10**8 lines to skip before the vertices
    ("ply", False, b"element vertex 10", b"element face 100000000\nproperty uchar i\n"
                                         b"element vertex 10"),
])
def test_huge_declared_counts_binary_and_skipped_rows(tmp_path, ext, binary, old, new):
    # already refused before this issue (the binary size check); kept as a guard
    _huge_count(tmp_path, ext, binary, old, new)


INT_FIELD = "VERSION 0.7\nFIELDS x y z {f}\nSIZE 4 4 4 {s}\nTYPE F F F {t}\nCOUNT 1 1 1 1\n" \
            "WIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n0 0 0 1\n1 1 1 {v}\n2 2 2 0\n"


@pytest.mark.parametrize("field, size, type_, value", [
    ("label", 1, "U", 300),            # a uchar wrapped to 44
    ("segment", 4, "U", -1),           # -1 in an unsigned field wrapped to 4294967295
    ("labels", 4, "I", 2**31),         # beyond int32 wrapped to -2**31
    ("cameraIndex", 2, "I", -40000),
    ("segment", 4, "I", 2.5),          # not an integer
])
def test_ascii_integer_fields_must_fit_their_type(tmp_path, field, size, type_, value):
    path = tmp_path / "i.pcd"
    path.write_text(INT_FIELD.format(f=field, s=size, t=type_, v=value))
    with pytest.raises(ValueError, match=rf"field '{field}': row 1 .* holds {value}") as info:
        read_scene(path)
    assert str(path) in str(info.value)
    path.write_text(INT_FIELD.format(f=field, s=size, t=type_, v=1))
    assert read_scene(path).n_points == 3  # in range: fine


@pytest.mark.parametrize("type_, size, value, field", [
    ("U", 8, 2**63 + 5, "label"),      # uint64 beyond int64: wrapped to a negative label
    ("F", 8, 1e30, "label"),           # a float label beyond int64: became -2**63
    ("F", 8, 1e30, "segments"),
])
def test_integer_fields_must_fit_int64(tmp_path, type_, size, value, field):
    rec = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                    (field, {"U": "<u", "F": "<f"}[type_] + str(size))])
    data = np.zeros(2, rec)
    data[field] = [1, value]
    path = tmp_path / "u.pcd"
    path.write_bytes((f"VERSION 0.7\nFIELDS x y z {field}\nSIZE 4 4 4 {size}\n"
                      f"TYPE F F F {type_}\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
                      "DATA binary\n").encode() + data.tobytes())
    with pytest.raises(ValueError, match=rf"field '{field}': row 1 .*int64") as info:
        read_scene(path)
    assert str(path) in str(info.value)


def test_writer_refuses_values_that_do_not_fit(tmp_path):
    pts = np.zeros((3, 3))
    for ext in ("pcd", "ply"):
        path = tmp_path / f"w.{ext}"
        with pytest.raises(ValueError, match=r"field 'labels': row 2 .* 2147483648") as info:
            write_scene(Scene(pts, labels=[0, 1, 2**31]), path)
        assert str(path) in str(info.value) and not path.exists()
        # a uint64 extra field past int32 became -1 (cast to int64 first, then checked)
        s = Scene(pts, metadata={"extra_fields": {
            "flags": np.array([0, 2**64 - 1, 1], np.uint64)}})
        with pytest.raises(ValueError, match=r"field 'flags': row 1 .* 18446744073709551615"):
            write_scene(s, path)
        # colours past 255 given as ints: named with the row
        with pytest.raises(ValueError, match=r"colors.*row 1 holds \[0\.0, 300\.0, 0\.0\]") \
                as info:
            write_scene(Scene(pts), path, colors=np.array([[0, 0, 0], [0, 300, 0], [0, 0, 0]]))
        assert str(path) in str(info.value) and not path.exists()


@pytest.mark.parametrize("ext, binary", FORMATS)
def test_writes_are_atomic(tmp_path, rng, monkeypatch, ext, binary):
    from sklearn_scenecrf.pointcloud import _io

    path = tmp_path / f"s.{ext}"
    write_scene(_full_scene(rng, 10), path, binary=binary)
    before = path.read_bytes()

    def broken(fh, *args):
        fh.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(_io, "_write_data", broken)
    for call in (lambda: write_scene(_full_scene(rng, 20), path, binary=binary),
                 lambda: write_labelled_scene(_full_scene(rng, 20), path, binary=binary)):
        with pytest.raises(OSError, match="disk full"):
            call()
        assert path.read_bytes() == before  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left
    monkeypatch.undo()
    write_scene(_full_scene(rng, 20), path, binary=binary)
    assert read_scene(path).n_points == 20


def test_binary_pcd_with_room_for_more_points(tmp_path):
    # POINTS and WIDTH edited down (or a SIZE down) read the first records and
    # dropped or misread the rest
    s = Scene(np.arange(60.0).reshape(20, 3))
    raw = write_scene(s, tmp_path / "s.pcd").read_bytes()
    path = tmp_path / "bad.pcd"
    for old, new in ((b"WIDTH 20\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 20",
                      b"WIDTH 10\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 10"),
                     (b"SIZE 8 8 8\nTYPE F F F", b"SIZE 8 8 4\nTYPE F F F")):
        assert old in raw
        path.write_bytes(raw.replace(old, new))
        with pytest.raises(ValueError, match=r"declares \d+ points of \d+ bytes.*room for "
                                             r"\d+ points") as info:
            read_scene(path)
        assert str(path) in str(info.value)
    path.write_bytes(raw + b"\n")  # a trailing newline is no record: fine
    np.testing.assert_array_equal(read_scene(path).points, s.points)
