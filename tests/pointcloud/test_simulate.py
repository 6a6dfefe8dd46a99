import numpy as np
import pytest
from scipy.spatial import cKDTree

from sklearn_scenecrf.pointcloud import (
    HOME_CLASSES,
    HOME_OBJECT_PARTS,
    OFFICE_CLASSES,
    OFFICE_OBJECT_PARTS,
    Scene,
    make_indoor_scenes,
)

SMALL = dict(n_views=4, image_size=(80, 60))


@pytest.fixture(scope="module")
def offices():
    return make_indoor_scenes(3, **SMALL, random_state=0)


@pytest.fixture(scope="module")
def homes():
    return make_indoor_scenes(3, kind="home", **SMALL, random_state=0)


def test_class_constants():
    assert len(OFFICE_CLASSES) == len(HOME_CLASSES) == 17
    for classes, parts in ((OFFICE_CLASSES, OFFICE_OBJECT_PARTS),
                           (HOME_CLASSES, HOME_OBJECT_PARTS)):
        assert len(set(classes)) == len(classes)
        assert all(set(p) <= set(classes) for p in parts)
    assert ["printerFront", "printerSide"] in OFFICE_OBJECT_PARTS
    assert ["bed", "bedSide", "quilt", "pillow"] in HOME_OBJECT_PARTS


@pytest.mark.parametrize("which, classes", [("offices", OFFICE_CLASSES), ("homes", HOME_CLASSES)])
def test_fields_consistent(request, which, classes):
    scenes = request.getfixturevalue(which)
    kind = "office" if which == "offices" else "home"
    assert [s.name for s in scenes] == [f"{kind}_{i:03d}" for i in range(3)]
    for s in scenes:
        assert isinstance(s, Scene) and s.n_points > 1000
        assert np.all(np.isfinite(s.points))
        assert s.colors.min() >= 0 and s.colors.max() <= 1
        assert set(np.unique(s.labels)) <= set(classes)
        assert {"wall", "floor", "tableTop"} <= set(s.labels)
        assert s.cameras.shape == (4, 4, 4) and s.images.shape == (4, 60, 80, 3)
        assert s.camera_index.min() >= 0 and s.camera_index.max() < 4
        u, v = s.pixels.T
        assert u.min() >= 0 and u.max() < 80 and v.min() >= 0 and v.max() < 60
        # a point's colour is its pixel's colour
        np.testing.assert_allclose(s.colors, s.images[s.camera_index, v, u], atol=1e-6)
        # each point projects onto its pixel (depth noise moves it along the ray only)
        R, t = s.cameras[s.camera_index, :3, :3], s.cameras[s.camera_index, :3, 3]
        local = np.einsum("nji,nj->ni", R, s.points - t)
        z = local[:, 2]
        assert z.min() > 0.3 and z.max() < 6.2
        uv = (local[:, :2] / z[:, None]) * np.diag(s.intrinsics)[:2] + s.intrinsics[:2, 2]
        np.testing.assert_allclose(uv, s.pixels, atol=1e-3)
        # rotations are proper, cameras stand at Kinect height
        R = s.cameras[:, :3, :3]
        np.testing.assert_allclose(np.einsum("vji,vjk->vik", R, R),
                                   np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-9)
        assert np.all((s.cameras[:, 2, 3] >= 1.0) & (s.cameras[:, 2, 3] <= 1.6))
        # cameras look down a bit
        assert np.all(s.cameras[:, 2, 2] < 0)


def test_intrinsics_are_scaled_kinect():
    s = make_indoor_scenes(1, n_views=1, image_size=(320, 240), random_state=1)[0]
    np.testing.assert_allclose(s.intrinsics, [[262.5, 0, 159.5], [0, 262.5, 119.5], [0, 0, 1]])


def test_deterministic():
    a = make_indoor_scenes(2, **SMALL, random_state=7)
    b = make_indoor_scenes(2, **SMALL, random_state=7)
    for x, y in zip(a, b):
        for f in ("points", "colors", "labels", "pixels", "camera_index", "cameras", "images"):
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f))
    c = make_indoor_scenes(1, **SMALL, random_state=8)[0]
    assert c.n_points != a[0].n_points or not np.array_equal(c.points, a[0].points)
    # scenes of one call differ from each other
    assert not np.array_equal(a[0].cameras, a[1].cameras)


def _above(scene, label, support, radius=0.6, tol=0.05):
    """Share of the points of ``label`` with a ``support`` point below them (None: no such points).

    A support point within ``radius`` horizontally and at most ``tol`` higher
    counts; a share, not all, since a sparse capture sees little of a
    surface right under an object.
    """
    p = scene.points[scene.labels == label]
    q = scene.points[np.isin(scene.labels, support)]
    if len(p) == 0:
        return None
    if len(q) == 0:
        return 0.0
    near = cKDTree(q[:, :2]).query_ball_point(p[:, :2], radius)
    return np.mean([bool(n) and q[n, 2].min() < z + tol for n, z in zip(near, p[:, 2])])


def test_office_regularities(offices):
    scenes = offices + make_indoor_scenes(3, **SMALL, random_state=3)
    seen = set()
    for s in scenes:
        for label in ("monitor", "keyboard"):
            share = _above(s, label, ["tableTop"])
            if share is not None:
                assert share > 0.9, (s.name, label, share)
                # on a desk, not a low side table
                assert s.points[s.labels == label, 2].min() > 0.55
                seen.add(label)
        # CPUs stand on the floor or on a desk, never higher
        assert np.all(s.points[s.labels == "cpuTop", 2] < 1.35)
    assert seen == {"monitor", "keyboard"}


def test_home_regularities(homes):
    scenes = homes + make_indoor_scenes(4, kind="home", **SMALL, random_state=5)
    n_beds = 0
    for s in scenes:
        share = _above(s, "pillow", ["bed", "bedSide", "quilt"])
        if share is None:
            continue
        assert share > 0.9, (s.name, share)
        assert s.points[s.labels == "pillow", 2].min() > 0.3
        n_beds += 1
        head = s.points[(s.labels == "bed") & (s.points[:, 2] > 0.65)]
        quilt = s.points[s.labels == "quilt"]
        if len(head) and len(quilt):
            # pillows lie at the head end, the quilt nearer the foot
            tree = cKDTree(head[:, :2])
            pillow = s.points[s.labels == "pillow"]
            assert tree.query(pillow[:, :2])[0].mean() < tree.query(quilt[:, :2])[0].mean()
    assert n_beds >= 1


def test_n_points():
    full = make_indoor_scenes(1, **SMALL, random_state=2)[0]
    thin = make_indoor_scenes(1, **SMALL, n_points=4000, random_state=2)[0]
    assert thin.n_points == 4000 < full.n_points
    assert set(thin.labels) <= set(full.labels)
    # thinning keeps points captured, with their pixels
    u, v = thin.pixels.T
    np.testing.assert_allclose(thin.colors, thin.images[thin.camera_index, v, u], atol=1e-6)
    # roughly uniform in space: no voxel of 0.5 m keeps a large share
    cells = np.unique(np.floor(thin.points / 0.5).astype(int), axis=0, return_counts=True)[1]
    assert cells.max() < 0.1 * thin.n_points
    huge = make_indoor_scenes(1, n_views=1, image_size=(16, 12), n_points=10**6, random_state=2)[0]
    assert huge.n_points <= 16 * 12


def test_bigger_captures_give_more_points():
    a = make_indoor_scenes(1, n_views=2, image_size=(40, 30), random_state=4)[0]
    b = make_indoor_scenes(1, n_views=2, image_size=(80, 60), random_state=4)[0]
    assert 3 * a.n_points < b.n_points <= 2 * 80 * 60


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "garage"}, "kind must be 'office' or 'home'"),
    ({"n_scenes": 0}, "n_scenes must be an integer >= 1"),
    ({"n_scenes": 1.5}, "n_scenes"),
    ({"n_views": 0}, "n_views"),
    ({"image_size": 80}, "image_size must be"),
    ({"image_size": (80, 0)}, "image_size height"),
    ({"n_points": 0}, "n_points"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_indoor_scenes(**{"n_scenes": 1, **kwargs})


# -- capture="surface": rooms sampled without a sensor ------------------------------
@pytest.fixture(scope="module")
def surface_office():
    return make_indoor_scenes(1, capture="surface", point_density=400, random_state=5)[0]


def test_surface_capture_has_no_sensor_fields(surface_office):
    s = surface_office
    assert s.camera_index is None and s.cameras is None and s.images is None
    assert s.metadata["capture"] == "surface"
    assert set(s.labels) <= set(OFFICE_CLASSES) and {"wall", "floor"} <= set(s.labels)


def test_surface_points_lie_inside_the_room_on_its_surfaces(surface_office):
    s = surface_office
    Lx, Ly, Hz = s.metadata["room_size"]
    assert np.all(s.points >= -1e-6) and np.all(s.points <= np.array([Lx, Ly, Hz]) + 1e-6)
    floor = s.points[s.labels == "floor"]
    np.testing.assert_allclose(floor[:, 2], 0.0, atol=1e-9)  # no depth noise
    wall = s.points[s.labels == "wall"]
    # every wall point is on one of the four inner wall planes
    d = np.min(np.abs(np.column_stack([wall[:, 0], wall[:, 1], Lx - wall[:, 0], Ly - wall[:, 1]])),
               axis=1)
    assert d.max() < 1e-6


def test_surface_sampling_is_uniform_in_area():
    # an empty room: floor and walls get points in proportion to their areas
    from sklearn_scenecrf.pointcloud._simulate import _Room, _sample_surfaces

    rng = np.random.default_rng(0)
    room = _Room(rng)
    p, _, lab, _ = _sample_surfaces(rng, room, room.shell(rng), OFFICE_CLASSES, None, 500.0)
    labels = np.asarray(OFFICE_CLASSES)[lab]
    floor, walls = room.Lx * room.Ly, 2 * (room.Lx + room.Ly) * room.Hz
    assert abs(len(p) - 500 * (floor + walls)) < 0.05 * 500 * (floor + walls)
    assert abs(np.mean(labels == "floor") - floor / (floor + walls)) < 0.01
    on_floor = p[labels == "floor"]
    assert abs(np.mean(on_floor[:, 0] < room.Lx / 2) - 0.5) < 0.02
    assert abs(np.mean(on_floor[:, 1] < room.Ly / 2) - 0.5) < 0.02


def test_surface_capture_exact_count_and_determinism():
    a = make_indoor_scenes(2, capture="surface", n_points=3000, random_state=1)
    b = make_indoor_scenes(2, capture="surface", n_points=3000, random_state=1)
    assert [s.n_points for s in a] == [3000, 3000]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.points, y.points)
        np.testing.assert_array_equal(x.labels, y.labels)
    assert not np.array_equal(a[0].points, a[1].points)


def test_surface_capture_drops_hidden_contact_faces():
    from sklearn_scenecrf.pointcloud._simulate import _Box, _inside_other_box

    table = _Box((0, 0, 0.5), (1.0, 1.0, 1.0), "table", (0.5, 0.5, 0.5))
    cup = _Box((0, 0, 1.05), (0.1, 0.1, 0.1), "cup", (0.5, 0.5, 0.5))
    pts = np.array([[0.0, 0.0, 0.5],    # inside the table: hidden if it is the cup's
                    [0.0, 0.0, 1.0],    # the contact face itself: on both surfaces
                    [0.3, 0.3, 1.0]])   # the table's free top
    hidden = _inside_other_box(pts, np.array([1, 1, 0]), [table, cup])
    assert hidden.tolist() == [True, False, False]


@pytest.mark.parametrize("kwargs, match", [
    ({"capture": "lidar"}, "capture"),
    ({"capture": "surface", "point_density": 0}, "point_density"),
    ({"capture": "surface", "point_density": float("nan")}, "point_density"),
])
def test_surface_capture_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_indoor_scenes(1, random_state=0, **kwargs)
