"""The up direction from the dominant supporting plane (sklearn_scenecrf.pointcloud._gravity)."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sklearn_scenecrf.pointcloud._gravity import estimate_up
from sklearn_scenecrf.pointcloud._organised import frame_from_rgbd, read_organised

MOSD = Path(__file__).resolve().parents[3] / "shared" / "data" / "mosd"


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
    # without a prior the two 4 x 2.5 m walls, one axis (20 m2), outweigh the floor (12 m2)
    assert _angle(np.abs(estimate_up(pts) @ rot), [0, 1, 0]) < 1.0
    # a prior 20 degrees off (a roughly level scanner), in a random direction, is enough
    side = np.cross(truth, rng.normal(size=3))
    prior = np.cos(np.deg2rad(20)) * truth + np.sin(np.deg2rad(20)) * side / np.linalg.norm(side)
    assert abs(_angle(prior, truth) - 20) < 1e-6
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


def test_up_of_a_real_frame_is_the_table_normal():
    path = MOSD / "test55.pcd"
    if not path.is_file():
        pytest.skip(f"mOSD frames not found in {MOSD} (the shared data is not shipped)")
    f = read_organised(path)
    table = f.points[(f.labels >= 1) & (f.labels <= 9)]
    c = table.mean(axis=0)
    normal = np.linalg.svd(table - c, full_matrices=False)[2][2]
    normal = normal if normal @ -c > 0 else -normal  # the camera is above the table
    assert _angle(estimate_up(f), normal) < 2.0
