"""Organised frames: reading them with their grid, back-projection, grid normals and
segmentation (sklearn_scenecrf.pointcloud._organised), and the real-tabletop benchmark's
metrics."""

import json
import struct

import numpy as np
import pytest

from sklearn_scenecrf.pointcloud import Scene, write_scene
from sklearn_scenecrf.pointcloud import _organised as org
from sklearn_scenecrf.pointcloud._organised import (
    OrganisedFrame,
    frame_from_rgbd,
    organised_normals,
    read_organised,
    segment_organised,
)

KINECT = (525.0, 525.0, 319.5, 239.5)
# a 160 x 120 camera with the Kinect's field of view: small frames, fast tests
SMALL = (131.25, 131.25, 79.5, 59.5)
SHAPE = (120, 160)
# the central 160 x 120 pixels of a Kinect frame (its resolution, a narrow view)
CROP = (525.0, 525.0, 79.5, 59.5)


def _pcd_header(width, height, fmt):
    return (f"# .PCD v0.7\nVERSION 0.7\nFIELDS label x y z rgb\nSIZE 4 4 4 4 4\n"
            f"TYPE U F F F U\nCOUNT 1 1 1 1 1\nWIDTH {width}\nHEIGHT {height}\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}\nDATA {fmt}\n").encode()


def _write_organised_pcd(path, points, rgb, labels, compressed):
    """An organised PCD as PCL writes one (binary, or binary_compressed with an LZF
    stream of literal runs only, which is valid LZF)."""
    h, w = labels.shape
    cols = [labels.reshape(-1).astype("<u4"), *(points[..., k].reshape(-1).astype("<f4")
                                               for k in range(3)),
            rgb.reshape(-1).astype("<u4")]
    if compressed:
        raw = b"".join(c.tobytes() for c in cols)  # field after field
        lzf = b"".join(bytes([len(raw[i:i + 32]) - 1]) + raw[i:i + 32]
                       for i in range(0, len(raw), 32))
        data = struct.pack("<II", len(lzf), len(raw)) + lzf
    else:
        rec = np.rec.fromarrays(cols, names="label,x,y,z,rgb")
        data = rec.tobytes()
    path.write_bytes(_pcd_header(w, h, "binary_compressed" if compressed else "binary") + data)
    return path


def _plane_depth(normal, d, intrinsics, shape):
    """Depth (metres) at every pixel of the plane ``normal . X = d`` and the rays."""
    fx, fy, cx, cy = intrinsics
    v, u = np.indices(shape, dtype=float)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(shape)], axis=2)
    return d / (rays @ np.asarray(normal, float)), rays


def _tabletop(rng, noise=0.0):
    """A Kinect-resolution crop: a tilted table, a box standing on it (front and top).

    The table's normal is mOSD's (the camera looks down on it at about 37 degrees);
    the centre pixel sees it 1.33 m away.  The box is 12 cm wide, 8 cm high and
    8 cm deep; its front face meets the table at a right-angled crease.
    """
    up = np.array([0.0, -0.8, -0.6])  # the table's normal, towards the camera
    front = np.array([0.0, 0.6, -0.8])  # the box's front face: vertical, facing the camera
    z_table, rays = _plane_depth(up, -0.8, CROP, SHAPE)  # the table: up . X = -0.8
    z_front, _ = _plane_depth(front, -1.05, CROP, SHAPE)
    z_top, _ = _plane_depth(up, -0.8 + 0.08, CROP, SHAPE)

    def on_box(z):
        p = rays * z[..., None]
        height, depth = p @ up + 0.8, -1.05 - p @ front
        return ((z > 0) & (np.abs(p[..., 0]) < 0.06) & (height > -1e-9) & (height < 0.08 + 1e-9)
                & (depth > -1e-9) & (depth < 0.08 + 1e-9))

    depth, labels = z_table.copy(), np.ones(SHAPE, np.int64)
    for z in (z_top, z_front):
        hit = on_box(z) & (z < depth)
        depth[hit], labels[hit] = z[hit], 20 + (z is z_top)
    if noise:
        depth = depth + rng.normal(0, noise, SHAPE)
    return frame_from_rgbd(depth, intrinsics=CROP, depth_scale=1.0, labels=labels), up


# ----------------------------------------------------------------------------
# reading
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("compressed", [False, True])
def test_read_organised_keeps_the_grid_and_its_holes(tmp_path, rng, compressed):
    h, w = 4, 5
    pts = rng.normal(size=(h, w, 3)).astype(np.float32).astype(float)
    pts[1, 2] = np.nan
    pts[3, 0, 2] = np.nan  # one NaN coordinate is a hole
    rgb = rng.integers(0, 2 ** 24, (h, w), dtype=np.uint32)
    labels = rng.integers(1, 40, (h, w)).astype(np.uint32)
    labels[1, 2] = labels[3, 0] = 0
    f = read_organised(_write_organised_pcd(tmp_path / "f.pcd", pts, rgb, labels, compressed))
    assert f.shape == (h, w) and f.n_valid == h * w - 2 and f.name == "f"
    hole = ~f.valid
    assert hole[1, 2] and hole[3, 0] and np.isnan(f.points[hole]).all()
    np.testing.assert_array_equal(f.points[~hole], pts[~hole])
    np.testing.assert_array_equal(np.round(f.colors[..., 0] * 255)[~hole],
                                  ((rgb >> 16) & 255)[~hole])
    assert np.all(f.colors[hole] == 0)  # the holes' colours are not read
    np.testing.assert_array_equal(f.labels, np.where(labels == 0, -1, labels.astype(int)))
    assert f.metadata["regridded"] is False
    assert f.metadata["format"] == ("pcd binary_compressed" if compressed else "pcd binary")


def test_read_organised_regrids_an_unorganised_cloud(tmp_path, rng):
    z, rays = _plane_depth((0, 0, 1), 1.0, SMALL, SHAPE)
    pts = rays * z[..., None]
    keep = rng.random(SHAPE) < 0.6
    labels = rng.integers(1, 9, SHAPE)
    path = write_scene(Scene(pts[keep], labels=labels[keep]), tmp_path / "c.pcd")
    f = read_organised(path, intrinsics=SMALL)  # shape from the principal point
    assert f.shape == SHAPE and f.metadata["regridded"] is True
    np.testing.assert_array_equal(f.valid, keep)
    np.testing.assert_allclose(f.points[keep], pts[keep], atol=1e-12)
    np.testing.assert_array_equal(f.labels[keep], labels[keep])
    assert np.all(f.labels[~keep] == -1)
    with pytest.raises(ValueError, match="not organised.*intrinsics"):
        read_organised(path)
    with pytest.raises(ValueError, match="off a pixel centre"):
        read_organised(path, intrinsics=(130.0, 131.25, 79.5, 59.5))
    with pytest.raises(ValueError, match="outside"):
        read_organised(path, intrinsics=SMALL, shape=(100, 160))
    with pytest.raises(ValueError, match="intrinsics must be"):
        read_organised(path, intrinsics=(1, 2, 3))


def test_frame_from_rgbd_back_projects_a_plane_exactly():
    normal, d = np.array([0.1, -0.7, -0.5]), -0.9
    z, _ = _plane_depth(normal, d, SMALL, SHAPE)
    depth = z.copy()
    depth[5, 7] = 0
    depth[6, 8] = np.nan
    color = np.zeros(SHAPE + (3,), np.uint8)
    color[..., 1] = 255
    f = frame_from_rgbd(depth, color, SMALL, depth_scale=1.0)
    assert f.n_valid == SHAPE[0] * SHAPE[1] - 2 and not f.valid[5, 7] and not f.valid[6, 8]
    p = f.points[f.valid]
    np.testing.assert_allclose(p @ normal, d, atol=1e-12)  # on the plane
    fx, fy, cx, cy = SMALL
    v, u = np.nonzero(f.valid)
    np.testing.assert_allclose(p[:, 0] / p[:, 2] * fx + cx, u, atol=1e-9)  # on its pixel
    np.testing.assert_allclose(p[:, 1] / p[:, 2] * fy + cy, v, atol=1e-9)
    np.testing.assert_array_equal(f.colors[0, 0], [0, 1, 0])
    # millimetres in uint16, a camera matrix, truncation
    mm = np.round(z * 1000).astype(np.uint16)
    k = np.array([[SMALL[0], 0, SMALL[2]], [0, SMALL[1], SMALL[3]], [0, 0, 1]])
    g = frame_from_rgbd(mm, intrinsics=k, depth_trunc=float(np.median(z)))
    np.testing.assert_allclose(g.points[..., 2][g.valid], mm[g.valid] / 1000)
    assert 0.4 < g.n_valid / mm.size < 0.6


@pytest.mark.parametrize("kwargs, match", [
    ({"depth": np.ones(5)}, "depth must be"),
    ({"depth": -np.ones((3, 3))}, "negative"),
    ({"intrinsics": (0, 1, 1, 1)}, "focal lengths"),
    ({"intrinsics": None}, "intrinsics are required"),
    ({"color": np.zeros((3, 4, 3))}, "color must have shape"),
    ({"depth_scale": 0}, "depth_scale"),
])
def test_frame_from_rgbd_refuses_bad_input(kwargs, match):
    args = dict(depth=np.ones((3, 3)), intrinsics=(1, 1, 1, 1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        frame_from_rgbd(**args)


def test_frame_checks_its_fields():
    with pytest.raises(ValueError, match="shape \\(height, width, 3\\)"):
        OrganisedFrame(np.ones((4, 3)))
    with pytest.raises(ValueError, match="colors must lie in"):
        OrganisedFrame(np.ones((2, 2, 3)), colors=2 * np.ones((2, 2, 3)))
    with pytest.raises(ValueError, match="labels must be integers"):
        OrganisedFrame(np.ones((2, 2, 3)), labels=np.full((2, 2), 0.5))
    s = OrganisedFrame(np.ones((2, 2, 3)), labels=np.arange(4).reshape(2, 2)).to_scene(
        segments=np.zeros((2, 2), int))
    assert s.n_points == 4 and s.labels.tolist() == [0, 1, 2, 3]


# ----------------------------------------------------------------------------
# normals
# ----------------------------------------------------------------------------
def test_normals_of_a_tilted_plane_are_exact():
    normal = np.array([0.3, -0.6, -0.74])
    normal /= np.linalg.norm(normal)
    z, rays = _plane_depth(normal, -1.0, CROP, SHAPE)
    assert z.min() > 0.5 and z.max() < 2
    pts = rays * z[..., None]
    pts[50:53, 60:64] = np.nan  # holes do not disturb their neighbours
    n = organised_normals(pts)
    valid = ~np.isnan(pts[..., 0])
    assert np.isnan(n[~valid]).all()
    np.testing.assert_allclose(n[valid], np.broadcast_to(normal, n[valid].shape), atol=1e-9)


def test_normals_do_not_blur_across_a_depth_step():
    z = np.where(np.indices(SHAPE)[1] < 80, 1.0, 1.3)  # two fronto-parallel planes
    n = organised_normals(frame_from_rgbd(z, intrinsics=CROP, depth_scale=1.0))
    np.testing.assert_allclose(n.reshape(-1, 3), np.tile([0, 0, -1.0], (z.size, 1)),
                               atol=1e-9)  # the 2 cm radius keeps each side to itself
    with pytest.raises(ValueError, match="window"):
        organised_normals(np.ones((3, 3, 3)), window=0)


# ----------------------------------------------------------------------------
# segmentation
# ----------------------------------------------------------------------------
def test_two_planes_at_a_depth_step_are_two_segments(rng):
    z = np.where(np.indices(SHAPE)[1] < 80, 1.0, 1.05) + rng.normal(0, 0.001, SHAPE)
    z[40:45, 20:30] = np.nan  # a hole
    f = frame_from_rgbd(z, intrinsics=CROP, depth_scale=1.0)
    seg = segment_organised(f)
    assert np.all(seg[~f.valid] == -1)
    left, right = f.valid & (np.indices(SHAPE)[1] < 80), np.indices(SHAPE)[1] >= 80
    assert set(np.unique(seg[f.valid])) == {0, 1}
    assert len(np.unique(seg[left])) == 1 and len(np.unique(seg[right])) == 1
    assert seg[left][0] != seg[right][0]
    assert seg[right][0] == 0  # numbered by size: the right half has no hole


def test_a_box_on_a_table_is_cut_at_its_creases(rng):
    f, _ = _tabletop(rng, noise=0.001)
    seg = segment_organised(f)
    assert np.all(seg >= 0)  # every pixel in a segment
    surfaces = (f.labels == 1, f.labels == 20, f.labels == 21)  # table, front, top
    # three segments, one a surface: each holds >= 95 % of one surface, the rest at
    # the right-angled creases, where a pixel lies on both planes
    assert set(np.unique(seg)) == {0, 1, 2}
    majority = [np.bincount(seg[m]).argmax() for m in surfaces]
    assert sorted(majority) == [0, 1, 2]
    for m, s in zip(surfaces, majority):
        assert (seg[m] == s).mean() > 0.95 and m[seg == s].mean() > 0.95


def test_segmentation_is_deterministic_and_the_reference_agrees(rng):
    f, _ = _tabletop(rng, noise=0.002)
    a = segment_organised(f)
    np.testing.assert_array_equal(a, segment_organised(f))
    np.testing.assert_array_equal(a, segment_organised(np.asfortranarray(f.points)))
    b, normals = segment_organised(f, return_normals=True)  # the normals it used
    np.testing.assert_array_equal(b, a)
    np.testing.assert_array_equal(normals, organised_normals(f))
    with pytest.raises(TypeError, match="return_normals"):
        segment_organised(f, return_normals=1)
    # the Python functions (what runs without numba) give the same segments
    sub = OrganisedFrame(f.points[50:80, 60:100])
    compiled = segment_organised(sub, window=3, min_size=20)
    if hasattr(org._attach_kernel, "py_func"):
        names = org._KERNEL_NAMES
        saved = {k: getattr(org, k) for k in names}
        try:
            for k in names:
                setattr(org, k, saved[k].py_func)
            reference = segment_organised(sub, window=3, min_size=20)
        finally:
            for k in names:
                setattr(org, k, saved[k])
        np.testing.assert_array_equal(compiled, reference)


def test_small_segments_are_dissolved(rng):
    z = np.full(SHAPE, 1.0) + rng.normal(0, 0.0005, SHAPE)
    z[10:22, 10:22] = 0.9  # a 144-pixel patch 10 cm in front: its core is smaller
    f = frame_from_rgbd(z, intrinsics=CROP, depth_scale=1.0)
    patch = np.zeros(SHAPE, bool)
    patch[10:22, 10:22] = True
    seg = segment_organised(f, min_size=100)
    # its core is dissolved, and its pixels join nothing across the step
    assert np.all(seg[patch] == -1) and np.all(seg[~patch] == 0)
    seg = segment_organised(f, min_size=20)
    assert np.all(seg[patch] == 1) and np.all(seg[~patch] == 0)


@pytest.mark.parametrize("kwargs, match", [
    ({"angle_threshold": 0}, "angle_threshold"), ({"angle_threshold": 120}, "angle_threshold"),
    ({"distance_threshold": -1}, "distance_threshold"), ({"min_size": 0}, "min_size"),
    ({"connectivity": 6}, "connectivity"), ({"core_fraction": 1.5}, "core_fraction"),
    ({"core_steps": ()}, "core_steps"), ({"depth_threshold": 0}, "depth_threshold"),
    ({"color_threshold": 0.2}, "no colours"), ({"window": 2.5}, "window"),
])
def test_segment_organised_refuses_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        segment_organised(np.ones((6, 6, 3)), **kwargs)


def test_segment_organised_refuses_bad_points():
    with pytest.raises(ValueError, match="height, width, 3"):
        segment_organised(np.ones((6, 3)))


# ----------------------------------------------------------------------------
# the benchmark's metrics, and the real frames
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bench(benchmark_module):
    return benchmark_module("real_tabletop")


def test_benchmark_metrics_on_a_hand_made_frame(bench):
    # 12 valid points: the table (1) and two objects (2, 3); one point unlabelled
    truth = np.array([1, 1, 1, 1, 1, 1, 2, 2, 2, 3, 3, -1])
    seg = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 3, -1, 3])
    m = bench.frame_metrics(seg, truth)
    # segment 0: 4 table (pure); 1: 2 table + 1 object 2 (2/3); 2: 2 object 2 (pure);
    # 3: 1 object 3 (its unlabelled point left out); one object-3 point in no segment
    assert m["segments"] == 4
    assert m["purity"] == pytest.approx(9 / 10)
    assert m["covered"] == pytest.approx(10 / 11)
    assert m["pure_share"] == pytest.approx(7 / 11)  # segments 0, 2, 3
    # majorities: table <- 0, 1; object 2 <- 2; object 3 <- 3
    assert m["per_object"] == pytest.approx(1.0) and m["per_instance"] == pytest.approx(4 / 3)
    np.testing.assert_array_equal(bench.instances([0, 1, 7, 20, 21, 35, 151]),
                                  [-1, 1, 1, 2, 2, 3, 15])
    with pytest.raises(ValueError, match="one entry per point"):
        bench.frame_metrics(seg[:3], truth)


@pytest.fixture(scope="module")
def mosd_frame(mosd_path):
    return read_organised(mosd_path("test55"))


def test_a_real_frame_reads_and_segments(mosd_frame, bench):
    f = mosd_frame
    assert f.shape == (480, 640) and 0.5 < f.n_valid / f.labels.size < 0.65
    assert np.all(f.labels[~f.valid] == -1) and np.all(f.labels[f.valid] > 0)
    seg = segment_organised(f)
    m = bench.frame_metrics(seg[f.valid], bench.instances(f.labels)[f.valid])
    assert m["purity"] > 0.98 and m["covered"] > 0.98 and m["per_object"] <= 3


def test_an_unorganised_real_frame_regrids_exactly(mosd_path):
    path = mosd_path("test56")
    f = read_organised(path, intrinsics=KINECT)
    assert f.shape == (480, 640) and f.metadata["regridded"] and f.n_valid == 165114


def test_benchmark_skips_without_data_and_runs_on_a_frame(tmp_path, capsys, mosd_path, bench):
    assert bench.main(["--data", str(tmp_path / "absent")]) == 0
    assert "skipped: no mOSD data" in capsys.readouterr().err
    data = mosd_path("test55").parent
    out = tmp_path / "r.json"
    assert bench.main(["--data", str(data), "--frames", "test55", "--no-baseline",
                       "--param", "min_size=100", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    (row,) = res["frames"]
    assert row["frame"] == "test55" and not row["regridded"] and "baseline_s" not in row
    assert res["grid_settings"] == {"min_size": 100}
    assert res["targets"]["mean purity >= 0.985"]["met"]
    assert "grid / baseline median time <= 1/5" not in res["targets"]  # no baseline run
    assert "met" in capsys.readouterr().out


def test_grid_segments_of_a_scene_are_those_of_its_frame(rng):
    # what SceneSegmenter does with a scene that has a grid: the frame's segments and
    # normals, back on the scene's points and in its (world) coordinates
    f, up = _tabletop(rng, noise=0.001)
    depth = f.points[..., 2]
    angle = 0.6
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0],
                    [-np.sin(angle), 0, np.cos(angle)]]
    pose[:3, 3] = [0.5, 1.0, 1.5]
    scene = Scene.from_rgbd(depth, intrinsics=CROP, depth_scale=1.0, camera_pose=pose)
    keep = rng.random(scene.n_points) < 0.9  # holes of its own: the grid keeps the pixels
    scene = scene.subset(np.flatnonzero(keep)[::-1])  # and any order of the points
    seg, normals = org._grid_segments(scene)
    frame = OrganisedFrame.from_scene(scene)
    expected, grid_normals = segment_organised(frame, return_normals=True)
    np.testing.assert_array_equal(seg, expected.reshape(-1)[scene.grid_index])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    table = f.labels.reshape(-1)[scene.grid_index] == 1
    world_up = pose[:3, :3] @ up  # the table's normal, towards the camera, in the world
    assert np.median(normals[table] @ world_up) > 0.999
    with pytest.raises(ValueError, match="no grid"):
        org._grid_segments(scene.replace(grid_shape=None, grid_index=None))
