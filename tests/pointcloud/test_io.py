"""Reading and writing scenes as PCD / PLY point clouds (sklearn_scenecrf.io)."""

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
    (tmp_path / "s.xyz").write_text("0 0 0\n")
    for call in (lambda: read_scene(tmp_path / "s.xyz"),
                 lambda: write_scene(Scene(np.zeros((1, 3))), tmp_path / "s.obj")):
        with pytest.raises(ValueError, match=r"\.pcd, \.ply"):
            call()
    assert SUPPORTED_EXTENSIONS == (".pcd", ".ply")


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
