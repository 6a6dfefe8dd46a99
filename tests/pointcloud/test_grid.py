"""A scene's pixel grid: the Scene fields, Scene.from_rgbd, reading and writing organised
files, and OrganisedFrame.from_scene (sklearn_scenecrf.pointcloud._scene, _io, _organised)."""

import warnings

import numpy as np
import pytest

from sklearn_scenecrf.pointcloud import (
    OrganisedFrame,
    Scene,
    frame_from_rgbd,
    make_indoor_scenes,
    read_organised,
    read_scene,
    write_scene,
)

INTRINSICS = (50.0, 50.0, 3.5, 2.5)  # an 8 x 6 camera


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def _frame_scene(rng, holes=0.3, **kwargs):
    """A scene of an 8 x 6 frame with holes, colours, labels, segments and normals."""
    depth = rng.uniform(500, 3000, (6, 8))
    depth[rng.random((6, 8)) < holes] = 0
    s = Scene.from_rgbd(depth, rng.random((6, 8, 3)), INTRINSICS,
                        labels=rng.choice(["", "table", "cup"], (6, 8)), **kwargs)
    return s.replace(segments=rng.integers(-1, 4, s.n_points),
                     normals=rng.normal(size=(s.n_points, 3)))


# ----------------------------------------------------------------------------
# the fields
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, error, match", [
    ({"grid_shape": (2, 2)}, ValueError, "grid_shape given without grid_index"),
    ({"grid_index": [0, 1, 2]}, ValueError, "grid_index given without grid_shape"),
    ({"grid_shape": 4, "grid_index": [0, 1, 2]}, TypeError, "grid_shape must be"),
    ({"grid_shape": (2.0, 2), "grid_index": [0, 1, 2]}, TypeError, "grid_shape must be"),
    ({"grid_shape": (True, 4), "grid_index": [0, 1, 2]}, TypeError, "grid_shape must be"),
    ({"grid_shape": (0, 4), "grid_index": [0, 1, 2]}, ValueError, "grid_shape must be"),
    ({"grid_shape": (2, 2), "grid_index": [0, 1, 4]}, ValueError, r"grid_index must lie in 0\.\.3"),
    ({"grid_shape": (2, 2), "grid_index": [0, -1, 2]}, ValueError, "grid_index must lie"),
    ({"grid_shape": (2, 2), "grid_index": [0, 3, 3]}, ValueError, "pixel 3 holds 2 points"),
    ({"grid_shape": (2, 2), "grid_index": [0, 1]}, ValueError, "grid_index must have shape"),
    ({"grid_shape": (2, 2), "grid_index": [0, 1.5, 2]}, ValueError, "grid_index must hold"),
    ({"grid_shape": (2, 2), "grid_index": ["0", "1", "2"]}, TypeError, "grid_index must be"),
])
def test_the_grid_fields_are_checked(kwargs, error, match):
    with pytest.raises(error, match=match):
        Scene(np.zeros((3, 3)), **kwargs)


def test_the_grid_is_kept_and_cut_like_every_per_point_field(rng):
    s = _frame_scene(rng)
    assert s.grid_shape == (6, 8) and s.grid_index.dtype == np.int64
    keep = rng.random(s.n_points) < 0.5
    for mask in (keep, np.flatnonzero(keep)):
        t = s.subset(mask)
        assert t.grid_shape == (6, 8)
        np.testing.assert_array_equal(t.grid_index, s.grid_index[keep])
        np.testing.assert_array_equal(t.to_grid()[~np.isnan(t.to_grid()[..., 0])],
                                      s.points[keep])
    r = s.replace(name="x")  # replace keeps it
    assert r.grid_shape == s.grid_shape and np.array_equal(r.grid_index, s.grid_index)
    with pytest.raises(ValueError, match="one point a pixel"):
        s.subset([0, 0, 1])  # a repeated point cannot keep its pixel
    no_grid = s.replace(grid_shape=None, grid_index=None)
    assert no_grid.subset([0, 0, 1]).n_points == 3
    # drop_nonfinite: a NaN point's pixel becomes a hole; the others keep their pixels
    pts = s.points.copy()
    pts[[1, 4]] = np.nan
    d = Scene.drop_nonfinite(pts, grid_shape=s.grid_shape, grid_index=s.grid_index,
                             labels=s.labels)
    kept = np.setdiff1d(np.arange(s.n_points), [1, 4])
    np.testing.assert_array_equal(d.grid_index, s.grid_index[kept])
    np.testing.assert_array_equal(d.labels, s.labels[kept])
    s.grid_index[0] = s.grid_index[1]  # changed in place: validate() catches it
    with pytest.raises(ValueError, match="unique"):
        s.validate()


def test_to_grid_puts_values_on_their_pixels(rng):
    s = _frame_scene(rng)
    rows, cols = np.divmod(s.grid_index, 8)
    hole = np.ones((6, 8), bool)
    hole[rows, cols] = False
    for field, fill in (("points", np.nan), ("colors", np.nan), ("segments", -1),
                        ("labels", "")):
        g = s.to_grid(field)
        np.testing.assert_array_equal(g[rows, cols], getattr(s, field))
        if field in ("points", "colors"):
            assert np.isnan(g[hole]).all()
        else:
            assert np.all(g[hole] == fill)
    assert s.to_grid("segments", fill=np.nan).dtype.kind == "f"
    g = s.to_grid(np.arange(s.n_points) > 3)
    assert g.dtype == bool and not g[hole].any()
    np.testing.assert_array_equal(s.to_grid("colors", fill=0.0)[hole], 0.0)
    with pytest.raises(ValueError, match="per-point field"):
        s.to_grid("cameras")
    with pytest.raises(ValueError, match="one row a point"):
        s.to_grid(np.ones(3))
    with pytest.raises(ValueError, match="no attributes"):
        s.to_grid("attributes")
    with pytest.raises(ValueError, match="no grid"):
        Scene(np.zeros((2, 3))).to_grid()


# ----------------------------------------------------------------------------
# Scene.from_rgbd
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_from_rgbd_round_trips_a_simulated_frame(seed):
    """Issue 34: the points of Scene.from_rgbd on a simulated view's depth image, moved
    by the camera's pose, are the simulator's (n_points=None: no thinning)."""
    sim = make_indoor_scenes(1, n_views=2, image_size=(160, 120), random_state=seed)[0]
    height, width = sim.images.shape[1:3]
    for k, pose in enumerate(sim.cameras):
        seen = sim.camera_index == k
        u, v = sim.pixels[seen].T
        z = ((sim.points[seen] - pose[:3, 3]) @ pose[:3, :3])[:, 2]  # depth: camera z
        depth = np.zeros((height, width))
        depth[v, u] = z
        labels = np.full((height, width), "", dtype=sim.labels.dtype)
        labels[v, u] = sim.labels[seen]
        s = Scene.from_rgbd(depth, sim.images[k], sim.intrinsics, depth_scale=1.0,
                            camera_pose=pose, labels=labels, name="view")
        order = np.argsort(v * width + u)  # from_rgbd: row-major pixel order
        truth = sim.points[seen][order]
        assert s.n_points == seen.sum() and s.grid_shape == (height, width)
        np.testing.assert_array_equal(s.grid_index, (v * width + u)[order])
        assert np.abs(s.points - truth).max() < 1e-9  # float depth: exact
        np.testing.assert_allclose(s.colors, sim.colors[seen][order], atol=1e-6)
        np.testing.assert_array_equal(s.labels, sim.labels[seen][order])
        np.testing.assert_array_equal(s.pixels, sim.pixels[seen][order])
        np.testing.assert_array_equal(s.cameras, pose[None])
        np.testing.assert_array_equal(s.intrinsics, sim.intrinsics)
        assert np.all(s.camera_index == 0) and s.images.shape == (1, height, width, 3)
        # a sensor's uint16 millimetres: within 1 mm (half a millimetre along the ray)
        mm = np.round(depth * 1000).astype(np.uint16)
        t = Scene.from_rgbd(mm, intrinsics=sim.intrinsics, camera_pose=pose)
        error = np.linalg.norm(t.points - truth, axis=1).max()
        assert error < 1e-3, error
        assert t.colors is None and t.images is None and t.pixels is None


def test_from_rgbd_and_frame_from_rgbd_are_one_back_projection(rng):
    depth = rng.uniform(0.5, 3.0, (6, 8))
    depth[rng.random((6, 8)) < 0.3] = np.nan
    f = frame_from_rgbd(depth, intrinsics=INTRINSICS, depth_scale=1.0, depth_trunc=2.5)
    s = Scene.from_rgbd(depth, intrinsics=INTRINSICS, depth_scale=1.0, depth_trunc=2.5)
    np.testing.assert_array_equal(s.to_grid(), f.points)  # equal, holes and all
    np.testing.assert_array_equal(s.grid_index, np.flatnonzero(f.valid))
    g = OrganisedFrame.from_scene(s)
    np.testing.assert_array_equal(g.points, f.points)
    assert g.metadata["regridded"] is False


@pytest.mark.parametrize("kwargs, match", [
    ({"depth": np.zeros((3, 3))}, "no valid pixel"),
    ({"depth": np.ones(5)}, "depth must be"),
    ({"intrinsics": None}, "intrinsics are required"),
    ({"color": np.zeros((3, 4, 3))}, "color must have shape"),
    ({"labels": np.zeros((3, 4))}, "labels must have shape"),
    ({"camera_pose": np.eye(3)}, "camera_pose must be a finite 4x4"),
    ({"camera_pose": np.diag([1.0, 1, -1, 1])}, "rigid"),
    ({"camera_pose": 2 * np.eye(4)}, "rigid"),
    ({"depth_trunc": -1}, "depth_trunc"),
    ({"depth_scale": True}, "depth_scale"),
])
def test_from_rgbd_refuses_bad_input(kwargs, match):
    args = dict(depth=np.ones((3, 3)), intrinsics=(1, 1, 1, 1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Scene.from_rgbd(**args)


# ----------------------------------------------------------------------------
# reading and writing
# ----------------------------------------------------------------------------
def _assert_same(t, s):
    assert t.grid_shape == s.grid_shape
    for field in ("points", "colors", "normals", "segments", "labels", "grid_index",
                  "camera_index"):
        np.testing.assert_array_equal(getattr(t, field), getattr(s, field), err_msg=field)


@pytest.mark.parametrize("ext", [".pcd", ".ply", ".xyz", ".txt", ".pts"])
@pytest.mark.parametrize("binary", [True, False])
def test_the_grid_round_trips_through_the_writers(tmp_path, rng, ext, binary):
    s = _frame_scene(rng)
    path = write_scene(s, tmp_path / f"s{ext}", binary=binary)
    t = read_scene(path)
    _assert_same(t, s)
    assert "n_removed_nonfinite" not in t.metadata
    head = path.read_bytes()[:2000]
    if ext == ".pcd":  # organised, a row a pixel, as PCL writes a frame
        assert b"WIDTH 8\nHEIGHT 6\n" in head and b"POINTS 48\n" in head
        assert b"grid_index" not in head
    else:
        assert b"scenecrf_grid 6 8" in head and b"grid_index" in head
    # and the frame of the file is the frame of the scene
    f, g = read_organised(path), OrganisedFrame.from_scene(s)
    np.testing.assert_array_equal(f.points, g.points)
    np.testing.assert_array_equal(f.labels, g.labels)
    assert f.metadata["classes"] == g.metadata["classes"] == s.classes


def test_npy_files_leave_the_grid_out_with_a_warning(tmp_path, rng):
    s = _frame_scene(rng)
    with pytest.warns(UserWarning, match="grid.*not written"):
        path = write_scene(s, tmp_path / "s.npy")
    t = read_scene(path)
    assert t.grid_shape is None and t.grid_index is None
    np.testing.assert_array_equal(t.points, s.points)


def _pcl_frame(tmp_path, rows, fields="x y z rgb label", types="F F F U U"):
    """An organised ASCII PCD (2 x 3) as PCL writes one: NaN points at the holes."""
    n = len(fields.split())
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * n)}\n"
            f"TYPE {types}\nCOUNT {' '.join(['1'] * n)}\nWIDTH 3\nHEIGHT 2\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA ascii\n")
    path = tmp_path / "frame.pcd"
    path.write_text(head + "\n".join(rows) + "\n")
    return path


def test_an_organised_pcd_keeps_its_grid_and_its_holes_are_left_out(tmp_path):
    rows = ["0 0 1 255 1", "nan nan nan 0 0", "1 0 1 65280 2",
            "0 1 1 16711680 3", "1 1 nan 0 0", "1 1 1 255 20"]
    s = read_scene(_pcl_frame(tmp_path, rows))  # no remove_nonfinite: holes are holes
    assert s.grid_shape == (2, 3) and s.grid_index.tolist() == [0, 2, 3, 5]
    np.testing.assert_array_equal(s.points, [[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]])
    assert s.labels.tolist() == [1, 2, 3, 20] and "n_removed_nonfinite" not in s.metadata
    np.testing.assert_array_equal(s.to_grid("labels"), [[1, -1, 2], [3, -1, 20]])
    # a valid pixel with a NaN normal is a bad point, as in any file: remove_nonfinite
    # drops it, and its pixel becomes a hole; the other points keep their pixels
    rows = ["0 0 1 0 0 1", "nan nan nan nan nan nan", "1 0 1 0 0 1",
            "0 1 1 nan 0 1", "1 1 nan nan nan nan", "1 1 1 0 0 1"]
    path = _pcl_frame(tmp_path, rows, "x y z normal_x normal_y normal_z", "F F F F F F")
    with pytest.raises(ValueError, match=r"1 of 4 points hold NaN.*remove_nonfinite=True"):
        read_scene(path)
    s = read_scene(path, remove_nonfinite=True)
    assert s.grid_index.tolist() == [0, 2, 5] and s.metadata["n_removed_nonfinite"] == 1
    path = _pcl_frame(tmp_path, ["nan nan nan 0 0"] * 6)
    with pytest.raises(ValueError, match="every pixel.*is a hole"):
        read_scene(path)


@pytest.mark.parametrize("change, match", [
    ((b"scenecrf_grid 6 8", b"scenecrf_grid 6"), "bad scenecrf_grid comment"),
    ((b"scenecrf_grid 6 8", b"scenecrf_grid 6 0"), "bad scenecrf_grid comment"),
    ((b"scenecrf_grid 6 8", b"scenecrf_grid 2 2"), "grid_index must lie in"),
    ((b"property int grid_index", b"property int gridindex"), "needs a grid_index field"),
])
def test_a_bad_grid_in_a_file_is_an_error_naming_it(tmp_path, rng, change, match):
    path = write_scene(_frame_scene(rng), tmp_path / "s.ply")
    path.write_bytes(path.read_bytes().replace(*change))
    with pytest.raises(ValueError, match=match) as info:
        read_scene(path)
    assert str(path) in str(info.value)


def test_a_repeated_pixel_in_a_file_is_an_error(tmp_path):
    s = Scene(np.eye(3), grid_shape=(2, 2), grid_index=[0, 1, 2])
    path = write_scene(s, tmp_path / "s.ply", binary=False)
    text = path.read_text().splitlines()
    text[-1] = text[-1].rsplit(" ", 1)[0] + " 1"  # the last point on pixel 1 too
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match="unique"):
        read_scene(path)


# ----------------------------------------------------------------------------
# OrganisedFrame.from_scene
# ----------------------------------------------------------------------------
def test_from_scene_returns_to_the_camera_coordinates(rng):
    depth = rng.uniform(0.5, 3.0, (6, 8))
    depth[0, :3] = 0
    angle = 0.7
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, np.cos(angle), -np.sin(angle)],
                    [0, np.sin(angle), np.cos(angle)]]
    pose[:3, 3] = [1.0, -2.0, 0.5]
    s = Scene.from_rgbd(depth, intrinsics=INTRINSICS, depth_scale=1.0, camera_pose=pose,
                        labels=np.where(depth > 2, "far", "near"))
    f = OrganisedFrame.from_scene(s)
    camera = frame_from_rgbd(depth, intrinsics=INTRINSICS, depth_scale=1.0)
    np.testing.assert_allclose(f.points, camera.points, atol=1e-12)
    assert f.metadata["classes"] == ["far", "near"]
    np.testing.assert_array_equal(f.labels, np.where(depth == 0, -1, (depth <= 2) * 1))
    # to_scene and back: the frame's grid, in its own (camera) coordinates
    t = f.to_scene()
    assert t.grid_shape == (6, 8) and t.cameras is None
    np.testing.assert_array_equal(t.grid_index, s.grid_index)
    np.testing.assert_array_equal(OrganisedFrame.from_scene(t).points, f.points)
    # a scene seen by two cameras is not one frame
    two = s.replace(cameras=np.stack([pose, np.eye(4)]),
                    camera_index=np.arange(s.n_points) % 2)
    with pytest.raises(ValueError, match="one camera's"):
        OrganisedFrame.from_scene(two)
    with pytest.raises(TypeError, match="must be a Scene"):
        OrganisedFrame.from_scene(f)


def test_from_scene_regrids_a_scene_without_a_grid(rng):
    s = Scene.from_rgbd(rng.uniform(0.5, 3.0, (6, 8)), intrinsics=INTRINSICS,
                        depth_scale=1.0)
    keep = rng.random(s.n_points) < 0.7
    cloud = s.subset(keep).replace(grid_shape=None, grid_index=None)
    f = OrganisedFrame.from_scene(cloud, shape=(6, 8))  # the scene's own intrinsics
    assert f.metadata["regridded"] is True
    np.testing.assert_array_equal(f.points, s.subset(keep).to_grid())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = OrganisedFrame.from_scene(cloud.replace(intrinsics=None), intrinsics=INTRINSICS)
    assert g.shape == (6, 8)  # (2 cy + 1, 2 cx + 1)
    with pytest.raises(ValueError, match="no grid: pass the camera's intrinsics"):
        OrganisedFrame.from_scene(cloud.replace(intrinsics=None))
    with pytest.raises(ValueError, match="outside"):
        OrganisedFrame.from_scene(cloud, shape=(3, 8))
    with pytest.raises(ValueError, match="shape must be"):
        OrganisedFrame.from_scene(cloud, shape=(6, 8.0))


def test_a_real_frame_keeps_its_grid_through_read_scene(mosd_path):
    path = mosd_path("test55")
    s = read_scene(path, remove_nonfinite=True)
    assert s.grid_shape == (480, 640) and s.n_points == 175178
    f = read_organised(path)
    np.testing.assert_array_equal(s.to_grid(), f.points)  # the NaN pixels are the holes
    np.testing.assert_array_equal(s.to_grid("labels"), f.labels)
