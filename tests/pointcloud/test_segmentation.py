import pickle
import re

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils._param_validation import InvalidParameterError

from sklearn_scenecrf.pointcloud import Scene
from sklearn_scenecrf.pointcloud._segmentation import (
    SceneSegmenter,
    _smallest_eigenvector,
    segment_labels,
    segment_purity,
)

DENSITY = 8000  # points per square metre
NOISE = 0.002  # metres


def rect(rng, origin, u, v, density=DENSITY):
    """Uniform samples of the parallelogram origin + a u + b v, a, b in [0, 1]."""
    origin, u, v = (np.asarray(x, float) for x in (origin, u, v))
    n = int(round(np.linalg.norm(np.cross(u, v)) * density))
    a, b = rng.random((2, n))
    return origin + a[:, None] * u + b[:, None] * v


def box_faces(rng, lo, hi, density=DENSITY):
    """The top and the four sides of an axis-aligned box (no bottom)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    X, Y, Z = np.diag(hi - lo)
    return [rect(rng, lo + Z, X, Y, density),
            rect(rng, lo, X, Z, density), rect(rng, lo + Y, X, Z, density),
            rect(rng, lo, Y, Z, density), rect(rng, lo + X, Y, Z, density)]


def make_scene(parts, labels, rng, noise=NOISE, **kw):
    points = np.concatenate(parts)
    lab = np.concatenate([np.full(len(p), l) for p, l in zip(parts, labels)])
    return Scene(points + rng.normal(0, noise, points.shape), labels=lab, **kw)


def majority_share(segments, truth):
    """For each true part: the share of its points in its most common segment."""
    out = {}
    for t in np.unique(truth):
        s = segments[truth == t]
        out[t] = np.bincount(s[s >= 0]).max() / len(s) if np.any(s >= 0) else 0.0
    return out


@pytest.fixture
def corner(rng):
    """A 1 m floor meeting a 1 m wall at y=0."""
    floor = rect(rng, [0, 0, 0], [1, 0, 0], [0, 1, 0])
    wall = rect(rng, [0, 0, 0], [1, 0, 0], [0, 0, 1])
    return make_scene([floor, wall], ["floor", "wall"], rng)


# -- geometry ---------------------------------------------------------------------
def test_perpendicular_planes_split_at_the_corner(corner):
    out = SceneSegmenter().fit_transform([corner])[0]
    seg = out.segments
    assert seg.shape == (corner.n_points,) and seg.max() + 1 == 2
    labels, purity = segment_labels(out, return_purity=True)
    assert sorted(labels) == ["floor", "wall"]
    assert np.all(purity > 0.98)
    # the split follows the corner: away from it every point is on its side
    p = corner.points
    floor_id, wall_id = np.flatnonzero(labels == "floor")[0], np.flatnonzero(labels == "wall")[0]
    # (a few points on the outer rim, with poor normals, may be left out: -1)
    on_floor = (p[:, 1] > 0.04) & (p[:, 2] < 0.02)
    on_wall = (p[:, 2] > 0.04) & (p[:, 1] < 0.02)
    assert not np.any(seg[on_floor] == wall_id) and not np.any(seg[on_wall] == floor_id)
    assert np.mean(seg[on_floor] == floor_id) > 0.99 and np.mean(seg[on_wall] == wall_id) > 0.99
    assert np.mean(seg >= 0) > 0.99


def test_box_faces_separate_from_the_table_top(rng):
    lo, hi = np.array([0.35, 0.35, 0.0]), np.array([0.65, 0.65, 0.2])
    table = rect(rng, [0, 0, 0], [1, 0, 0], [0, 1, 0])
    inside = np.all((table[:, :2] > lo[:2]) & (table[:, :2] < hi[:2]), axis=1)
    faces = [table[~inside]] + box_faces(rng, lo, hi)  # the box hides the table below it
    scene = make_scene(faces, ["table", "top", "side0", "side1", "side2", "side3"], rng)
    out = SceneSegmenter().transform([scene])[0]
    labels, purity = segment_labels(out, return_purity=True)
    big = np.bincount(out.segments[out.segments >= 0]) >= 100
    # every face is the majority of its own segment, and the segments are pure
    assert sorted(labels[big]) == sorted(["table", "top", "side0", "side1", "side2", "side3"])
    assert np.all(purity[big] > 0.9)
    share = majority_share(out.segments, scene.labels)
    assert all(v > 0.8 for v in share.values()), share
    assert segment_purity(out) > 0.95


def test_coplanar_patches_apart_are_two_segments(rng):
    a = rect(rng, [0, 0, 0], [0.5, 0, 0], [0, 0.5, 0])
    b = rect(rng, [1.0, 0, 0], [0.5, 0, 0], [0, 0.5, 0])  # 0.5 m gap
    scene = make_scene([a, b], ["a", "b"], rng)
    out = SceneSegmenter().transform([scene])[0]
    assert out.segments.max() + 1 == 2
    assert segment_purity(out) == 1.0
    assert np.mean(out.segments >= 0) > 0.99


def test_a_step_below_the_radius_is_cut_by_the_distance_test(rng):
    # parallel patches, 2 cm apart in height, touching in plan: neighbours
    # across the step lie off each other's plane
    a = rect(rng, [0, 0, 0], [0.4, 0, 0], [0, 0.4, 0])
    b = rect(rng, [0.4, 0, 0.02], [0.4, 0, 0], [0, 0.4, 0])
    scene = make_scene([a, b], ["low", "high"], rng, noise=0.001)
    out = SceneSegmenter().transform([scene])[0]
    assert out.segments.max() + 1 == 2 and segment_purity(out) > 0.97
    # with exact normals only the distance test can cut the step
    flat = scene.replace(normals=np.tile([0, 0, 1.0], (scene.n_points, 1)))
    out = SceneSegmenter().transform([flat])[0]
    assert out.segments.max() + 1 == 2 and segment_purity(out) == 1.0
    merged = SceneSegmenter(distance_threshold=0.05).transform([flat])[0]
    assert merged.segments.max() + 1 == 1


@pytest.mark.parametrize("turn", [60, 90, 135])
def test_sharp_creases_are_cut(rng, turn):
    t = np.radians(turn)  # the angle between the two faces' normals
    a = rect(rng, [0, 0, 0], [0.6, 0, 0], [0, 0.5, 0])
    b = rect(rng, [0, 0, 0], [0.6, 0, 0], [0, -0.5 * np.cos(t), 0.5 * np.sin(t)])
    out = SceneSegmenter().transform([make_scene([a, b], ["a", "b"], rng)])[0]
    assert out.segments.max() + 1 == 2 and segment_purity(out) > 0.97


def test_a_smooth_cylinder_stays_whole(rng):
    n = 6000
    theta, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 0.4, n)
    p = np.c_[0.3 * np.cos(theta), 0.3 * np.sin(theta), z]
    out = SceneSegmenter().transform([Scene(p + rng.normal(0, NOISE, p.shape))])[0]
    assert out.segments.max() + 1 == 1 and np.mean(out.segments == 0) > 0.99


def test_purity_on_a_labelled_scene_of_boxes(rng):
    parts, labels = [rect(rng, [0, 0, 0], [2, 0, 0], [0, 1.5, 0])], ["floor"]
    for lo, hi, name in [([0.2, 0.2, 0], [0.6, 0.5, 0.4], "cabinet"),
                         ([1.0, 0.3, 0], [1.5, 0.9, 0.3], "bed"),
                         ([1.2, 1.1, 0], [1.45, 1.35, 0.25], "box")]:
        for f in box_faces(rng, lo, hi):
            parts.append(f)
            labels.append(name)
    scene = make_scene(parts, labels, rng)
    out = SceneSegmenter().transform([scene])[0]
    assert segment_purity(out) >= 0.9
    seg_labels = segment_labels(out)
    assert set(seg_labels) >= {"floor", "cabinet", "bed", "box"}
    assert np.mean(out.segments >= 0) > 0.95


def test_small_segments_become_unsegmented(rng):
    plane = rect(rng, [0, 0, 0], [0.5, 0, 0], [0, 0.5, 0])
    speck = rect(rng, [2, 2, 1], [0.08, 0, 0], [0, 0.08, 0])  # ~50 points far away
    scene = make_scene([plane, speck], ["plane", "speck"], rng)
    out = SceneSegmenter(min_size=len(speck) + 1).transform([scene])[0]
    assert out.segments.max() == 0 and np.all(out.segments[len(plane):] == -1)
    assert np.mean(out.segments[:len(plane)] == 0) > 0.99
    kept = SceneSegmenter(min_size=10).transform([scene])[0].segments
    assert kept.max() + 1 == 2 and np.mean(kept[len(plane):] == 1) > 0.9
    assert not np.any(kept[:len(plane)] == 1)


# -- normals, voxels, determinism ------------------------------------------------
def test_estimated_normals_face_the_camera(corner):
    cam = np.eye(4)
    cam[:3, 3] = [0.5, 2.0, 1.5]  # in front of the wall, above the floor
    scene = corner.replace(cameras=cam[None], camera_index=np.zeros(corner.n_points, int))
    out = SceneSegmenter().transform([scene])[0]
    n = out.normals
    assert n.shape == (scene.n_points, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-6)
    view = cam[:3, 3] - scene.points
    assert np.all(np.einsum("ij,ij->i", n, view) > 0)
    floor = (scene.labels == "floor") & (scene.points[:, 1] > 0.1)
    assert np.median(n[floor, 2]) > 0.99
    # without a camera the normals still face up, towards a point above the scene
    plain = SceneSegmenter().transform([corner])[0]
    assert np.median(plain.normals[floor, 2]) > 0.99


def test_given_normals_are_used_and_kept(corner):
    normals = np.where((corner.labels == "floor")[:, None], [0, 0, 1.0], [0, 1.0, 0])
    scene = corner.replace(normals=normals)
    out = SceneSegmenter().transform([scene])[0]
    assert out.normals is scene.normals
    assert out.segments.max() + 1 == 2 and segment_purity(out) > 0.99


def test_voxel_path_gives_every_point_its_voxel_segment(corner):
    vs = 0.015
    out = SceneSegmenter(voxel_size=vs).transform([corner])[0]
    seg = out.segments
    assert seg.shape == (corner.n_points,) and seg.max() + 1 == 2
    assert segment_purity(out) > 0.98 and np.mean(seg >= 0) > 0.99
    keys = np.floor((corner.points - corner.points.min(axis=0)) / vs).astype(int)
    _, voxel = np.unique(keys, axis=0, return_inverse=True)
    voxel = voxel.reshape(-1)
    order = np.argsort(voxel, kind="stable")
    v, s = voxel[order], seg[order]
    same_voxel = v[1:] == v[:-1]
    assert np.all(s[1:][same_voxel] == s[:-1][same_voxel])
    assert out.normals.shape == (corner.n_points, 3)
    # min_size counts points of the scene, not voxels
    assert np.all(np.bincount(seg[seg >= 0]) >= 50)


def test_segmentation_is_deterministic(corner):
    a = SceneSegmenter().transform([corner])[0]
    b = SceneSegmenter(n_jobs=2).transform([corner])[0]
    np.testing.assert_array_equal(a.segments, b.segments)
    np.testing.assert_array_equal(a.normals, b.normals)
    c = SceneSegmenter(voxel_size=0.01).transform([corner, corner])
    np.testing.assert_array_equal(c[0].segments, c[1].segments)


def test_segments_are_numbered_by_size(rng):
    big = rect(rng, [0, 0, 0], [0.6, 0, 0], [0, 0.6, 0])
    small = rect(rng, [2, 0, 0], [0.3, 0, 0], [0, 0.3, 0])
    scene = make_scene([small, big], ["small", "big"], rng)
    out = SceneSegmenter().transform([scene])[0]
    assert list(segment_labels(out)) == ["big", "small"]


def test_transform_does_not_modify_its_input(corner):
    out = SceneSegmenter().transform([corner])[0]
    assert corner.segments is None and corner.normals is None
    assert out is not corner and out.points is corner.points


def test_smallest_eigenvector_matches_eigh(rng):
    a = rng.normal(size=(500, 3, 5))
    a[:100, 2] *= 0.01  # near-planar
    cov = a @ a.transpose(0, 2, 1)
    v = _smallest_eigenvector(*(cov[:, i, j] for i, j in
                                [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]))
    ref = np.linalg.eigh(cov)[1][:, :, 0]
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", v, ref)), 1, atol=1e-6)
    iso = _smallest_eigenvector(*(np.ones(1) if k in (0, 3, 5) else np.zeros(1)
                                  for k in range(6)))
    np.testing.assert_allclose(np.linalg.norm(iso, axis=1), 1)


# -- scikit-learn API -------------------------------------------------------------
def test_sklearn_api(corner, sklearn_api_checks):
    seg = SceneSegmenter(radius=0.05, voxel_size=0.01)
    assert clone(seg).get_params() == seg.get_params()
    assert seg.set_params(min_size=10).min_size == 10
    assert "radius=0.05" in repr(seg)
    sklearn_api_checks(SceneSegmenter())
    assert seg.fit([corner]) is seg and seg.is_fitted_
    assert not seg.__sklearn_tags__().requires_fit
    a = SceneSegmenter().fit_transform([corner])[0]
    b = pickle.loads(pickle.dumps(SceneSegmenter())).transform([corner])[0]
    np.testing.assert_array_equal(a.segments, b.segments)


@pytest.mark.parametrize("params", [dict(radius=0), dict(angle_threshold=120),
                                    dict(distance_threshold=-1), dict(min_size=0),
                                    dict(min_size=2.5), dict(voxel_size=0),
                                    dict(normal_neighbors=2), dict(radius="big"),
                                    dict(chunk_size=0), dict(chunk_size=1.5)])
def test_invalid_parameters(corner, params):
    with pytest.raises(InvalidParameterError):
        SceneSegmenter(**params).fit([corner])


def test_voxel_size_must_be_below_radius(corner):
    with pytest.raises(ValueError, match="smaller than radius"):
        SceneSegmenter(voxel_size=0.05).transform([corner])


def test_bad_input(corner):
    seg = SceneSegmenter()
    with pytest.raises(TypeError, match="single Scene"):
        seg.fit_transform(corner)
    with pytest.raises(TypeError, match="list of Scene"):
        seg.transform(corner.points)
    with pytest.raises(TypeError, match=r"X\[1\]"):
        seg.transform([corner, corner.points])
    with pytest.raises(ValueError, match="at least 3"):
        seg.transform([Scene(np.zeros((2, 3)))])
    with pytest.raises(ValueError, match="empty"):
        seg.transform([])


# -- agreement with labels ---------------------------------------------------------
def test_segment_labels_by_hand():
    s = Scene(np.zeros((8, 3)), segments=[0, 0, 0, 1, 1, 2, -1, 0],
              labels=["wall", "wall", "floor", "", "", "b", "floor", ""])
    labels, purity = segment_labels(s, return_purity=True)
    assert labels.tolist() == ["wall", "", "b"]
    np.testing.assert_allclose(purity, [2 / 3, np.nan, 1.0])
    assert segment_purity(s) == pytest.approx(3 / 4)
    # integer labels, -1 unlabelled; a tie goes to the smaller label
    t = Scene(np.zeros((6, 3)), segments=[1, 1, 1, 1, 0, 0], labels=[3, 2, 2, 3, -1, -1])
    labels, purity = segment_labels(t, return_purity=True)
    assert labels.tolist() == [-1, 2] and labels.dtype.kind == "i"
    np.testing.assert_allclose(purity, [np.nan, 0.5])
    assert segment_purity(t) == 0.5


def test_segment_labels_edge_cases():
    none = Scene(np.zeros((3, 3)), segments=[-1, -1, -1], labels=["a", "b", "a"])
    labels, purity = segment_labels(none, return_purity=True)
    assert labels.shape == (0,) and purity.shape == (0,)
    assert np.isnan(segment_purity(none))
    with pytest.raises(ValueError, match="no segments"):
        segment_labels(Scene(np.zeros((3, 3)), labels=["a", "b", "a"]))
    with pytest.raises(ValueError, match="no labels"):
        segment_purity(Scene(np.zeros((3, 3)), segments=[0, 0, 1]))
    with pytest.raises(TypeError):
        segment_labels([none])


def test_color_threshold_splits_a_coplanar_two_colour_plane():
    # a dark mat on a light desk, flush with it: the plane test sees one surface
    rng = np.random.default_rng(0)
    xy = rng.random((6000, 2))
    pts = np.column_stack([xy, 0.001 * rng.standard_normal(6000)])
    dark = xy[:, 0] < 0.4
    colors = np.where(dark[:, None], 0.1, 0.8) + 0.01 * rng.standard_normal((6000, 3))
    scene = Scene(pts, np.clip(colors, 0, 1))
    kw = dict(radius=0.05, distance_threshold=0.01, min_size=100)
    [plain] = SceneSegmenter(**kw).fit_transform([scene])
    [split] = SceneSegmenter(color_threshold=0.15, **kw).fit_transform([scene])
    assert plain.segments.max() == 0
    assert split.segments.max() == 1
    for part in (dark, ~dark):  # each colour is one segment
        assert len(np.unique(split.segments[part])) == 1
    # a colourless scan ignores the threshold
    [grey] = SceneSegmenter(color_threshold=0.15, **kw).fit_transform([Scene(pts)])
    assert np.array_equal(grey.segments, plain.segments)


def test_voxel_keys_group_points_as_their_voxels_do():
    from sklearn_scenecrf.utils._voxels import voxel_keys

    rng = np.random.default_rng(0)
    P = rng.random((500, 3))
    groups = rng.integers(0, 4, 500)
    key = voxel_keys(P, 0.25, groups)
    cells = np.column_stack([groups, np.floor((P - P.min(axis=0)) / 0.25)])
    same_key = key[:, None] == key[None, :]
    assert np.array_equal(same_key, np.all(cells[:, None] == cells[None, :], axis=2))
    assert np.array_equal(np.argsort(key, kind="stable"), np.lexsort(cells.T[::-1]))
    # a grid too big for one int64 packing: ranks of the rows, in the same order
    far = np.vstack([P, [[1e9, 1e9, 1e9]]])
    key = voxel_keys(far, 1e-3)
    cells = np.floor((far - far.min(axis=0)) / 1e-3)
    assert key.shape == (501,)
    assert np.array_equal(key[:, None] == key[None, :],
                          np.all(cells[:, None] == cells[None, :], axis=2))
    assert np.array_equal(np.argsort(key, kind="stable"), np.lexsort(cells.T[::-1]))


# -- progress -----------------------------------------------------------------------
@pytest.mark.parametrize("n_jobs", [1, 2])
def test_progress_counts_every_scene_and_changes_nothing(corner, capfd, n_jobs):
    scenes = [corner, corner.replace(points=corner.points[::-1].copy(), labels=None)]
    ref = SceneSegmenter(radius=0.05).fit_transform(scenes)
    assert capfd.readouterr() == ("", "")  # verbose=0: nothing
    got = SceneSegmenter(radius=0.05, n_jobs=n_jobs, verbose=1).fit_transform(scenes)
    states = [line for line in re.split(r"[\r\n]", capfd.readouterr().err)
              if line.startswith("segmenting scenes:")]
    assert states[0].startswith("segmenting scenes:   0%") and " 2/2 " in states[-1]
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a.segments, b.segments)


# -- the compiled kernels against their numpy references ----------------------------
def _partition(ids):
    """Canonical ids: the same for two arrays that split the points alike."""
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    return np.argsort(np.argsort(first))[inverse.reshape(-1)]


def test_sort_below_is_a_stable_sort_of_the_smallest(rng):
    from sklearn_scenecrf.pointcloud._segmentation import _compiled, _sort_below

    assert _compiled()
    for trial in range(300):
        m, k = int(rng.integers(0, 120)), int(rng.integers(1, 40))
        top = float(rng.choice([1.0, 0.3]))
        d = (rng.integers(0, 12, m) / 12.0 * top if trial % 2 else rng.random(m) * top)
        ix = rng.permutation(m).astype(np.int64)
        od, oi = np.empty(m + 1), np.empty(m + 1, np.int64)
        got = _sort_below(d, ix, m, k, top, od, oi, np.empty(2 * m + 2, np.int64))
        want = np.argsort(d, kind="stable")[:k]
        assert got >= min(k, m)
        assert np.array_equal(oi[:len(want)], ix[want]) and np.array_equal(od[:len(want)], d[want])


@pytest.mark.parametrize("k, radius", [(30, 0.06), (10, 0.02), (50, 0.2)])
def test_grid_normals_are_the_k_d_tree_normals(rng, monkeypatch, k, radius):
    # a dense plane, a sparse slab and a few lone points: some points have
    # fewer than k neighbours, some need the outer cells of the grid
    from scipy.spatial import cKDTree

    from sklearn_scenecrf.pointcloud import _segmentation

    pts = np.r_[np.c_[rng.random((6000, 2)), 0.002 * rng.standard_normal(6000)],
                np.c_[rng.random((300, 2)) + [2, 0], rng.random(300) * 0.3],
                rng.random((20, 3)) * 5]
    by_grid = _segmentation._pca_normals(pts, None, k, radius, 2)  # the compiled kNN
    monkeypatch.setattr(_segmentation, "_USE_COMPILED", False)
    by_tree = _segmentation._pca_normals(pts, cKDTree(pts), k, radius, 1)
    for a, b in zip(by_grid, by_tree):
        assert np.array_equal(a, b)


def test_pair_sweep_counts_the_pairs_of_the_k_d_tree(rng):
    from scipy.spatial import cKDTree

    from sklearn_scenecrf.pointcloud._segmentation import (
        _INNER,
        _compiled,
        _grid,
        _link_test,
        _pairs_kernel,
    )

    assert _compiled() and len(_INNER) == 9
    pts = np.r_[rng.random((4000, 3)) * [1.0, 0.6, 0.05], rng.random((500, 3)) * 3]
    for radius in (0.03, 0.1):
        grid = _grid(pts, radius)
        n = len(pts)
        nrm = rng.standard_normal((n, 3))
        feat = np.hstack([nrm / np.linalg.norm(nrm, axis=1, keepdims=True),
                          grid.points - grid.points[0]]).astype(np.float32)
        n_all, n_ok, nnb = (np.zeros(n, np.int32) for _ in range(3))
        out = np.empty(n * n, np.int32)
        k, reached = _pairs_kernel(0, len(grid.keys), grid.keys, grid.start, grid.offs,
                                   grid.points, feat, np.zeros((1, 3), np.float32), False,
                                   radius ** 2, np.float32(0), np.float32(0.9),
                                   np.float32(0.01), grid.most, n_all, n_ok, nnb, out)
        assert reached == len(grid.keys)
        pairs = cKDTree(grid.points).query_pairs(radius, output_type="ndarray")
        assert k == len(pairs) and nnb.sum() == k
        want = np.bincount(pairs.ravel(), minlength=n)
        assert np.array_equal(n_all, want)
        ok = _link_test(feat, pairs, 0.9, 0.01)
        assert np.array_equal(n_ok, np.bincount(pairs[ok].ravel(), minlength=n))
        # the pairs kept: each once, from its first position, linked ones marked
        first = np.repeat(np.arange(n), nnb)
        kept = out[:k]
        second = np.where(kept < 0, -kept - 1, kept)
        assert np.all(first < second)
        got = np.sort(first * n + second)
        assert np.array_equal(got, np.sort(pairs[:, 0] * n + pairs[:, 1]))
        linked = np.sort((first * n + second)[kept < 0])
        assert np.array_equal(linked, np.sort(pairs[ok, 0] * n + pairs[ok, 1]))


def test_view_sums_are_the_view_vectors_summed_per_voxel(corner, rng):
    from sklearn_scenecrf.pointcloud._segmentation import (
        _per_voxel_sum,
        _view_sums,
        _view_vectors,
        _voxelize,
    )

    cams = np.tile(np.eye(4), (3, 1, 1))
    cams[:, :3, 3] = [[0.5, 2.0, 1.5], [-1, 0.5, 2], [2, 2, 0.2]]
    idx = rng.integers(-1, 3, corner.n_points)  # -1: no camera, the point above
    for scene in (corner, corner.replace(cameras=cams, camera_index=idx)):
        inverse, vox, _, _ = _voxelize(scene.points, 0.02)
        view = _view_vectors(scene)
        assert np.array_equal(_view_sums(scene, None, scene.n_points), view)
        assert np.array_equal(_view_sums(scene, inverse, len(vox)),
                              _per_voxel_sum(inverse, view, len(vox)))


def test_spread_kernel_is_the_scipy_dijkstra(rng):
    # random links; some points already in segments: each other point joins
    # the nearest one along links, the rest make components of their own
    from scipy.spatial import cKDTree

    from sklearn_scenecrf.pointcloud._segmentation import _attach_rest, _spread

    for trial in range(20):
        n = int(rng.integers(50, 600))
        pts = rng.random((n, 3)) * [1, 1, 0.1]
        pairs = cKDTree(pts).query_pairs(0.08, output_type="ndarray")
        pairs = pairs[rng.random(len(pairs)) < 0.7]  # some not linked
        seg = np.where(rng.random(n) < 0.05, rng.integers(0, 4, n), -1)
        ref = _attach_rest(pts, seg.copy(), pairs)
        done = seg >= 0
        both = pairs[~done[pairs[:, 0]] & ~done[pairs[:, 1]]]
        both = both[np.lexsort((both[:, 1], both[:, 0]))]
        init_d, init_u = np.full(n, np.inf), np.full(n, -1, np.int64)
        for a, b in pairs[done[pairs[:, 0]] != done[pairs[:, 1]]]:
            u, v = (a, b) if done[a] else (b, a)
            w = max(np.sqrt(np.sum((pts[v] - pts[u]) ** 2)), 1e-12)
            if (w, u) < (init_d[v], init_u[v] if init_u[v] >= 0 else n):
                init_d[v], init_u[v] = w, u
        got = _spread(seg, np.ascontiguousarray(both[:, 1]),
                      np.bincount(both[:, 0], minlength=n), pts, init_d, init_u,
                      1 + trial % 3)  # the components in 1 to 3 threads
        assert np.array_equal(_partition(got), _partition(ref))
        assert np.array_equal(got[ref < n], ref[ref < n])  # the segments reached


def test_label_codes_are_those_of_numpy_unique(rng, monkeypatch):
    from sklearn_scenecrf.pointcloud import _segmentation

    words = np.array(["", "a", "wall", "floor", "tableTop", "x" * 20, "é", "ab", "ba"]
                     + [f"c{i}" for i in range(40)])
    cases = [words[rng.integers(0, len(words), int(rng.integers(1, 3000)))]
             for _ in range(30)]
    cases += [np.sort(cases[0]), np.array([f"l{i}" for i in range(5000)] * 2)]  # > 4096
    for labels in cases:
        classes, code = _segmentation._label_codes(labels)
        want = np.unique(labels, return_inverse=True)
        assert np.array_equal(classes, want[0]) and np.array_equal(code, want[1].ravel())


# ----------------------------------------------------------------------------
# frames with a pixel grid, and the up direction (issue 34)
# ----------------------------------------------------------------------------
def _view_scene(seed=0, camera=True):
    """One simulated view as Scene.from_rgbd gives it (a grid; its camera, or none)."""
    from sklearn_scenecrf import make_indoor_scenes

    sim = make_indoor_scenes(1, n_views=1, image_size=(160, 120), random_state=seed)[0]
    pose = sim.cameras[0]
    u, v = sim.pixels.T
    depth = np.zeros(sim.images.shape[1:3])
    depth[v, u] = ((sim.points - pose[:3, 3]) @ pose[:3, :3])[:, 2]
    return Scene.from_rgbd(depth, sim.images[0], sim.intrinsics, depth_scale=1.0,
                           camera_pose=pose if camera else None, name="view")


def test_a_scene_with_a_grid_is_segmented_on_its_grid():
    from sklearn_scenecrf.pointcloud import segment_organised
    from sklearn_scenecrf.pointcloud._organised import OrganisedFrame

    scene = _view_scene()
    params = dict(radius=0.05, angle_threshold=20, distance_threshold=0.01, min_size=30)
    (out,) = SceneSegmenter(**params).fit_transform([scene])
    want = segment_organised(OrganisedFrame.from_scene(scene), **params)
    np.testing.assert_array_equal(out.segments, want.reshape(-1)[scene.grid_index])
    assert out.normals is not None and np.allclose(np.linalg.norm(out.normals, axis=1), 1)
    # the normals face the camera
    towards = scene.cameras[0, :3, 3] - out.points
    assert np.mean(np.einsum("ij,ij->i", out.normals, towards) > 0) > 0.99
    (cloud,) = SceneSegmenter(grid=False, **params).fit_transform([scene])
    assert not np.array_equal(cloud.segments, out.segments)  # the other path ran
    # the same surfaces either way
    assert segment_purity(cloud.replace(labels=out.segments.astype(str))) > 0.9


def test_up_rotates_the_segmented_scene():
    scene = _view_scene(camera=False)  # camera coordinates: y down, z forward
    with pytest.warns(UserWarning, match="probably tilted"):
        (plain,) = SceneSegmenter().fit_transform([scene])
    np.testing.assert_array_equal(plain.points, scene.points)
    (auto,) = SceneSegmenter(up="auto").fit_transform([scene])
    (axis,) = SceneSegmenter(up="-y").fit_transform([scene])
    (vector,) = SceneSegmenter(up=[0, -2, 0]).fit_transform([scene])
    for out in (auto, axis, vector):
        np.testing.assert_array_equal(out.segments, plain.segments)
        R = out.metadata["gravity_rotation"]
        np.testing.assert_allclose(out.points, scene.points @ R.T)
        np.testing.assert_allclose(out.normals, plain.normals @ R.T, atol=1e-12)
    np.testing.assert_allclose(axis.metadata["gravity_up"], [0, -1, 0], atol=1e-12)
    np.testing.assert_array_equal(axis.points, vector.points)
    # the estimate is the image's up (-y), tilted by the camera's pitch
    assert np.degrees(np.arccos(auto.metadata["gravity_up"] @ [0, -1, 0])) < 45
    with pytest.raises(ValueError, match="up"):
        SceneSegmenter(up="w").fit_transform([scene])
    with pytest.raises(ValueError, match="up"):
        SceneSegmenter(up=[0, 0, 0]).fit_transform([scene])
