"""The up direction from the dominant supporting plane, and the rotation that aligns a scene
with it (sklearn_scenecrf.pointcloud._gravity)."""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sklearn_scenecrf.pointcloud import (
    OrganisedFrame,
    Scene,
    align_to_gravity,
    estimate_up,
    frame_from_rgbd,
    make_indoor_scenes,
    read_organised,
    read_scene,
)


def _angle(a, b):
    return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def _box(rng, lo, hi, density=2000):
    """Points on the five visible faces (no bottom) of an axis-aligned box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    faces = []
    for axis in range(3):
        for side in (lo, hi):
            if axis == 2 and side is lo:
                continue
            other = [a for a in range(3) if a != axis]
            area = np.prod(hi[other] - lo[other])
            p = rng.uniform(lo, hi, (int(density * area) + 1, 3))
            p[:, axis] = side[axis]
            faces.append(p + rng.normal(0, 0.002, p.shape))
    return np.concatenate(faces)


def _plane(rng, lo, hi, density, noise=0.002):
    """Points on an axis-aligned rectangle (``lo[k] == hi[k]`` on its normal axis)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    area = np.prod([h - lo_ for lo_, h in zip(lo, hi) if h > lo_])
    p = rng.uniform(lo, hi, (int(density * area), 3))
    return p + rng.normal(0, noise, p.shape)


def _tabletop(rng):
    """A floor-free tabletop: a 1.2 x 0.8 m table top with three boxes on it."""
    parts = [_plane(rng, (0, 0, 0), (1.2, 0.8, 0), 4000)]
    for lo, hi in (((0.1, 0.1, 0), (0.3, 0.25, 0.2)), ((0.5, 0.4, 0), (0.6, 0.7, 0.3)),
                   ((0.8, 0.1, 0), (1.1, 0.3, 0.1))):
        parts.append(_box(rng, lo, hi))
    return np.concatenate(parts)


@pytest.mark.parametrize("seed", range(4))
def test_up_of_a_randomly_rotated_tabletop_without_prior(seed):
    rng = np.random.default_rng(seed)
    pts = _tabletop(rng)
    rot = Rotation.random(random_state=seed).as_matrix()
    up = estimate_up(pts @ rot.T)
    # the table's normal, and its sign: the boxes stand above it
    assert _angle(up, rot @ [0, 0, 1]) < 1.0


def test_up_of_a_rotated_room_needs_a_rough_prior_when_walls_outweigh_the_floor():
    rng = np.random.default_rng(0)
    w, d, h = 4.0, 3.0, 2.5
    room = np.concatenate([
        _plane(rng, (0, 0, 0), (w, d, 0), 400),  # floor, 12 m2
        _plane(rng, (0, 0, 0), (0, d, h), 400), _plane(rng, (w, 0, 0), (w, d, h), 400),
        _plane(rng, (0, 0, 0), (w, 0, h), 400), _plane(rng, (0, d, 0), (w, d, h), 400),
        _plane(rng, (1, 1, 0.75), (2.2, 1.8, 0.75), 400),  # a table top
        _box(rng, (3, 2, 0), (3.5, 2.6, 0.9), 400),
    ])
    rot = Rotation.random(random_state=1).as_matrix()
    pts, truth = room @ rot.T, rot @ [0, 0, 1]
    # without a prior the two 4 x 2.5 m walls, one axis (20 m2), outweigh the floor (12 m2),
    # and a warning says that the answer is ambiguous
    with pytest.warns(UserWarning, match="ambiguous.*75% of its votes"):
        assert _angle(np.abs(estimate_up(pts) @ rot), [0, 1, 0]) < 1.0
    # a prior 20 degrees off (a roughly level scanner), in a random direction, is enough
    side = np.cross(truth, rng.normal(size=3))
    prior = np.cos(np.deg2rad(20)) * truth + np.sin(np.deg2rad(20)) * side / np.linalg.norm(side)
    assert abs(_angle(prior, truth) - 20) < 1e-6
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # with a prior, nothing is ambiguous
        assert _angle(estimate_up(pts, prior=prior), truth) < 1.0


def _camera_tabletop(rng, noise=0.0015):
    """A Kinect-like frame (a 320 x 240 crop at full resolution): a tilted table with a box."""
    fx, cx, cy = 525.0, 159.5, 119.5
    up = np.array([0.05, -0.8, -0.6])
    up /= np.linalg.norm(up)
    v, u = np.indices((240, 320), dtype=float)
    rays = np.stack([(u - cx) / fx, (v - cy) / fx, np.ones(u.shape)], axis=2)
    z = -0.8 / (rays @ up)
    box = (np.abs(u - 160) < 40) & (np.abs(v - 120) < 40)
    z = np.where(box, z - 0.1, z) + rng.normal(0, noise, z.shape)  # a box top 10 cm up
    z[rng.random(z.shape) < 0.3] = np.nan  # holes
    return frame_from_rgbd(z, intrinsics=(fx, fx, cx, cy), depth_scale=1.0), up


def test_up_of_a_camera_frame_with_holes():
    rng = np.random.default_rng(0)
    frame, truth = _camera_tabletop(rng)
    for kwargs in ({}, {"viewpoint": (0, 0, 0)}, {"prior": (0, -1, 0)}):
        assert _angle(estimate_up(frame, **kwargs), truth) < 1.0, kwargs
    # the grid's own normals or the cloud of its valid points: the same direction
    cloud = frame.points[frame.valid]
    assert _angle(estimate_up(cloud), truth) < 1.0
    # the sign follows the viewpoint: seen from below, the plane's up points down
    assert _angle(estimate_up(frame, viewpoint=-10 * truth), -truth) < 1.0


def test_up_is_deterministic_and_uses_given_normals():
    rng = np.random.default_rng(3)
    pts = _tabletop(rng)
    a = estimate_up(pts)
    np.testing.assert_array_equal(a, estimate_up(pts.copy()))
    normals = np.tile([0.0, 0.0, -1.0], (len(pts), 1))  # any sign
    np.testing.assert_allclose(np.abs(estimate_up(pts, normals)), [0, 0, 1], atol=0.02)


@pytest.mark.parametrize("kwargs, match", [
    ({"prior": (0, 0, 0)}, "prior"), ({"max_angle": 0}, "max_angle"),
    ({"tolerance": 100}, "tolerance"), ({"plane_distance": -1}, "plane_distance"),
    ({"viewpoint": (0, 0)}, "viewpoint"), ({"normals": np.ones((3, 3))}, "normals"),
    ({"prior": (1, 0, 0), "max_angle": 5}, "no normal"),
])
def test_estimate_up_refuses_bad_input(kwargs, match):
    pts = _plane(np.random.default_rng(0), (0, 0, 0), (1, 1, 0), 2000)
    with pytest.raises(ValueError, match=match):
        estimate_up(pts, **kwargs)


def test_estimate_up_refuses_too_few_points():
    with pytest.raises(ValueError, match="at least 3"):
        estimate_up(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match="shape"):
        estimate_up(np.ones((4, 2)))


def test_up_of_a_real_frame_is_the_table_normal(mosd_path):
    path = mosd_path("test55")
    f = read_organised(path)
    table = f.points[(f.labels >= 1) & (f.labels <= 9)]
    c = table.mean(axis=0)
    normal = np.linalg.svd(table - c, full_matrices=False)[2][2]
    normal = normal if normal @ -c > 0 else -normal  # the camera is above the table
    assert _angle(estimate_up(f), normal) < 2.0


# ----------------------------------------------------------------------------
# Scenes and align_to_gravity
# ----------------------------------------------------------------------------
def _rotated(scene, rot):
    """The scene turned by ``rot``: points, normals and camera poses."""
    r4 = np.eye(4)
    r4[:3, :3] = rot
    return scene.replace(points=scene.points @ rot.T,
                         cameras=np.einsum("ij,vjk->vik", r4, scene.cameras))


@pytest.mark.parametrize("seed", range(3))
def test_align_to_gravity_undoes_a_random_rotation_of_a_simulated_scene(seed):
    # issue 34: up back within 1 degree, heights above the floor within 1 cm
    scene = make_indoor_scenes(1, n_views=4, image_size=(80, 60), random_state=seed)[0]
    rot = Rotation.random(random_state=seed).as_matrix()
    tilted = _rotated(scene, rot)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the cameras give a prior: nothing is ambiguous
        aligned = align_to_gravity(tilted)  # up="auto"
    assert _angle(aligned.metadata["gravity_up"], rot @ [0, 0, 1]) < 1.0
    assert _angle(estimate_up(tilted), rot @ [0, 0, 1]) < 1.0  # a Scene: the same priors
    floor = scene.labels == "floor"

    def heights(s):  # above the floor, as the height features measure them
        return s.points[:, 2] - np.median(s.points[floor, 2])

    assert np.abs(heights(aligned) - heights(scene)).max() < 0.01
    # the cameras turned with the points: each still sees its points in front of it
    for k, pose in enumerate(aligned.cameras):
        local = (aligned.points[aligned.camera_index == k] - pose[:3, 3]) @ pose[:3, :3]
        assert np.all(local[:, 2] > 0)
    np.testing.assert_allclose(aligned.cameras[:, 2, 3] - np.median(aligned.points[floor, 2]),
                               scene.cameras[:, 2, 3], atol=0.01)  # their heights, too
    # and the way back
    np.testing.assert_allclose(aligned.points @ aligned.metadata["gravity_rotation"],
                               tilted.points, atol=1e-9)


def test_align_to_gravity_with_an_axis_or_a_vector():
    rng = np.random.default_rng(0)
    s = Scene(rng.normal(size=(50, 3)), normals=rng.normal(size=(50, 3)))
    same = align_to_gravity(s, "z", warn_angle=None)
    assert same.points is s.points and same.normals is s.normals
    np.testing.assert_array_equal(same.metadata["gravity_rotation"], np.eye(3))
    for up, vector in (("-y", (0, -1, 0)), ("x", (1, 0, 0)), ("-z", (0, 0, -1)),
                       ((1.0, 2.0, 2.0), (1 / 3, 2 / 3, 2 / 3))):
        t = align_to_gravity(s, up, warn_angle=None)
        R = t.metadata["gravity_rotation"]
        np.testing.assert_allclose(R @ vector, [0, 0, 1], atol=1e-12)  # up becomes +z
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(t.points, s.points @ R.T)
        np.testing.assert_allclose(t.normals, s.normals @ R.T)
        np.testing.assert_allclose(t.metadata["gravity_up"], vector, atol=1e-12)
    # twice: the rotation recorded is from the first coordinates
    twice = align_to_gravity(align_to_gravity(s, "x", warn_angle=None), "y", warn_angle=None)
    np.testing.assert_allclose(twice.points @ twice.metadata["gravity_rotation"], s.points,
                               atol=1e-12)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"up": "up"}, ValueError, "up must be one of"),
    ({"up": (0, 0, 0)}, ValueError, "non-zero 3-vector"),
    ({"up": (0, 0, np.nan)}, ValueError, "non-zero 3-vector"),
    ({"up": "z", "warn_angle": -1}, ValueError, "warn_angle"),
    ({"up": "auto", "bogus": 1}, ValueError, "unknown estimate_up parameters"),
    ({"up": "auto", "prior": "up"}, ValueError, "prior must be one of"),
])
def test_align_to_gravity_refuses_bad_input(kwargs, error, match):
    s = Scene(_tabletop(np.random.default_rng(0)))
    with pytest.raises(error, match=match):
        align_to_gravity(s, **kwargs)


def test_align_to_gravity_refuses_a_non_scene():
    with pytest.raises(TypeError, match="must be a Scene"):
        align_to_gravity(np.zeros((3, 3)))


def test_a_frame_in_camera_coordinates_warns_when_taken_as_z_up():
    # issue 34: "a scan ... in camera coordinates gets wrong height features with no warning"
    frame, truth = _camera_tabletop(np.random.default_rng(0))
    scene = frame.to_scene()  # a grid and no cameras: camera coordinates
    assert _angle(estimate_up(scene), truth) < 1.0  # prior (0, -1, 0), viewpoint 0
    with pytest.warns(UserWarning, match=r"degrees from up='z'.*up='auto'"):
        same = align_to_gravity(scene, "z")
    assert same.points is scene.points and same.cameras is None  # "z": nothing turns
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        align_to_gravity(scene, "z", warn_angle=None)  # no check
        aligned = align_to_gravity(scene)  # "auto": nothing to say
        align_to_gravity(aligned, "z")  # and once aligned, +z is up
    assert _angle(aligned.metadata["gravity_up"], truth) < 1.0
    # the frame's camera is kept: its pose is the rotation, and the frame comes back
    assert aligned.cameras.shape == (1, 4, 4) and np.all(aligned.camera_index == 0)
    np.testing.assert_allclose(aligned.cameras[0, :3, :3], aligned.metadata["gravity_rotation"])
    table = estimate_up(aligned)  # the camera's -y axis and centre as prior and viewpoint
    assert _angle(table, [0, 0, 1]) < 1.0
    np.testing.assert_allclose(OrganisedFrame.from_scene(aligned).points, frame.points,
                               atol=1e-12, equal_nan=True)


def test_estimate_up_of_a_scene_uses_its_normals():
    rng = np.random.default_rng(3)
    pts = _tabletop(rng)
    s = Scene(pts, normals=np.tile([0.0, 0.0, -1.0], (len(pts), 1)))
    np.testing.assert_allclose(np.abs(estimate_up(s)), [0, 0, 1], atol=0.02)
    tilted = s.replace(normals=np.tile([1.0, 0.0, 0.0], (len(pts), 1)))
    assert _angle(np.abs(estimate_up(tilted)), [1, 0, 0]) < 1.0  # its normals, not the PCA's




@pytest.mark.slow
def test_up_of_every_real_frame_read_with_read_scene_is_its_table_normal(mosd_path,
                                                                        benchmark_module):
    # issue 34: on every shared frame, up within 2 degrees of the table's plane
    paths = sorted(mosd_path().glob("test*.pcd"))
    bench = benchmark_module("real_tabletop")  # its table-plane fit is the truth here
    assert len(paths) == 10
    for path in paths:
        scene = read_scene(path)  # eight organised (a grid), two unorganised (none)
        normal = bench.table_normal(scene.points, bench.instances(scene.labels))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # not ambiguous, with or without a prior
            up = estimate_up(scene)
            aligned = align_to_gravity(scene)
        assert bench.angle_deg(up, normal) < 2.0, path.stem
        assert bench.angle_deg(aligned.metadata["gravity_up"], normal) < 2.0, path.stem
        with pytest.warns(UserWarning, match="degrees from up='z'"):
            align_to_gravity(scene, "z")  # camera coordinates: y down
