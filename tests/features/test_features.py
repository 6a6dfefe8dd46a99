"""Node features N1-N9, edges E1-E8, HOG and graph binning on hand-made geometry."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from sklearn.base import clone

from sklearn_scenecrf import EdgeGraphBuilder, NodeFeaturizer, Scene, SceneGraph
from sklearn_scenecrf.features import (
    EDGE_FEATURE_NAMES,
    NODE_FEATURE_NAMES,
    SceneGraphBinner,
    felzenszwalb_hog,
)

NAMES = list(NODE_FEATURE_NAMES)


def col(name):
    return NAMES.index(name)


def plane(rng, n, origin, u, v, noise=0.0):
    a, b = rng.random((2, n, 1))
    p = np.asarray(origin) + a * np.asarray(u) + b * np.asarray(v)
    return p + noise * rng.standard_normal(p.shape)


@pytest.fixture
def table_scene(rng):
    """A 2 m x 2 m floor, a 1 m x 1 m table top 0.7 m above it, a back wall."""
    floor = plane(rng, 2000, [0, 0, 0], [2, 0, 0], [0, 2, 0])
    top = plane(rng, 800, [0.5, 0.5, 0.7], [1, 0, 0], [0, 1, 0])
    wall = plane(rng, 1500, [0, 2, 0], [2, 0, 0], [0, 0, 2])
    pts = np.vstack([floor, top, wall])
    seg = np.repeat([0, 1, 2], [2000, 800, 1500])
    labels = np.repeat(["floor", "tableTop", "wall"], [2000, 800, 1500])
    colors = np.repeat([[0.5, 0.4, 0.3], [0.8, 0.1, 0.1], [0.9, 0.9, 0.9]], [2000, 800, 1500],
                       axis=0)
    return Scene(pts, colors=colors, segments=seg, labels=labels, name="table")


def test_node_features_on_known_geometry(table_scene):
    g = NodeFeaturizer().fit_transform([table_scene])[0]
    X = g.node_features
    assert X.shape == (3, len(NAMES)) == (3, 56)
    assert list(g.labels) == ["floor", "tableTop", "wall"]
    # horizontal planes: normal up, planarness near its maximum of 1
    np.testing.assert_allclose(X[:2, col("normal_z")], 1.0, atol=1e-6)
    assert X[0, col("planarness")] > 0.9 and X[1, col("planarness")] > 0.9
    assert abs(X[2, col("normal_z")]) < 1e-6  # the wall is vertical
    assert X[0, col("scatter")] < 1e-6
    np.testing.assert_allclose(X[1, col("centroid_z")], 0.7, atol=0.01)
    np.testing.assert_allclose(X[2, col("vertical_extent")], 2.0, atol=0.02)
    np.testing.assert_allclose(X[1, col("vertical_extent")], 0.0, atol=1e-9)
    assert X[2, col("horizontal_extent")] == pytest.approx(2.0, abs=0.02)
    # the table top's centroid (1, 1) lies 1 m from the outline of the 2 m square
    assert X[1, col("boundary_distance")] == pytest.approx(1.0, abs=0.02)
    # HSV: a histogram sums to one per channel; red table top has hue near 0
    for ch, n in (("h", 6), ("s", 4), ("v", 4)):
        cols = [col(f"{ch}_hist{i}") for i in range(n)]
        np.testing.assert_allclose(X[:, cols].sum(axis=1), 1.0)
    assert X[1, col("h_mean")] < 0.05 and X[1, col("s_mean")] > 0.8
    assert g.metadata["label_purity"].tolist() == [1.0, 1.0, 1.0]


def test_normals_point_to_the_camera(table_scene):
    cams = np.repeat(np.eye(4)[None], 1, axis=0)
    cams[0, :3, 3] = [1.0, 0.5, 1.5]  # in front of the wall, above the floor
    s = table_scene.replace(camera_index=np.zeros(table_scene.n_points, int), cameras=cams)
    g = NodeFeaturizer().fit_transform([s])[0]
    n = g.metadata["normals"]
    assert n[0, 2] > 0.99 and n[1, 2] > 0.99
    assert n[2, 1] < -0.99  # the wall at y = 2 faces the camera at y = 0.5


def test_colourless_scan_has_constant_colour_features(table_scene):
    g = NodeFeaturizer().fit_transform([table_scene.replace(colors=None)])[0]
    colour_cols = [i for i, n in enumerate(NAMES) if n[:2] in ("h_", "s_", "v_")]
    assert len(colour_cols) == 17
    assert np.ptp(g.node_features[:, colour_cols], axis=0).max() == 0
    assert np.all(g.node_features[:, [col(f"hog{i}") for i in range(31)]] == 0)


def test_edges_match_brute_force_closest_points(rng):
    blobs = [rng.normal(c, 0.05, size=(60, 3)) for c in rng.uniform(0, 2, size=(12, 3))]
    pts = np.vstack(blobs)
    seg = np.repeat(np.arange(12), 60)
    g = NodeFeaturizer().fit_transform([Scene(pts, segments=seg)])[0]
    for r in (0.1, 0.3, 0.8):
        e = EdgeGraphBuilder(context_range=r, resolution=None).fit_transform([g])[0]
        want = set()
        dists = {}
        for i in range(12):
            for j in range(12):
                if i != j:
                    d = cdist(blobs[i], blobs[j]).min()
                    if d < r:
                        want.add((i, j))
                        dists[(i, j)] = d
        got = {tuple(map(int, ij)) for ij in e.edges}
        assert got == want
        if want:
            k = EDGE_FEATURE_NAMES["non_associative"].index("closest_distance")
            for (i, j), f in zip(map(tuple, e.edges), e.edge_features["non_associative"]):
                assert f[k] == pytest.approx(dists[(i, j)])


def test_thinned_closest_points_stay_within_the_voxel_diagonal(rng):
    # dense flat patches: their closest points lie in shared voxels with others
    blobs = [np.c_[rng.random((3000, 2)) * 0.3 + c[:2], np.full(3000, c[2])]
             for c in rng.uniform(0, 1, size=(8, 3))]
    g = NodeFeaturizer().fit_transform([Scene(np.vstack(blobs),
                                              segments=np.repeat(np.arange(8), 3000))])[0]
    k = EDGE_FEATURE_NAMES["non_associative"].index("closest_distance")
    exact = EdgeGraphBuilder(context_range=5, resolution=None).fit_transform([g])[0]
    thin = EdgeGraphBuilder(context_range=5, resolution=0.03).fit_transform([g])[0]
    assert exact.edges.tolist() == thin.edges.tolist()
    gap = thin.edge_features["non_associative"][:, k] - exact.edge_features["non_associative"][:, k]
    assert np.all(gap >= -1e-12) and np.all(gap < np.sqrt(3) * 0.03)
    assert gap.max() > 0  # thinning did drop points


def test_edge_features_on_known_geometry(table_scene):
    g = NodeFeaturizer().fit_transform([table_scene])[0]
    e = EdgeGraphBuilder(context_range=0.8).fit_transform([g])[0]
    na = dict(zip(map(tuple, e.edges.tolist()), e.edge_features["non_associative"]))
    assoc = dict(zip(map(tuple, e.edges.tolist()), e.edge_features["associative"]))
    k = list(EDGE_FEATURE_NAMES["non_associative"])
    # table top (1) above the floor (0): positive vertical displacement from 1 to 0
    assert na[(1, 0)][k.index("vertical_displacement")] == pytest.approx(0.7, abs=0.01)
    assert na[(0, 1)][k.index("vertical_displacement")] == pytest.approx(-0.7, abs=0.01)
    assert na[(1, 0)][k.index("normal_dot")] == pytest.approx(1.0)
    assert na[(1, 0)][k.index("closest_distance")] == pytest.approx(0.7, abs=0.01)
    assert na[(1, 2)][k.index("closest_distance")] == pytest.approx(0.5, abs=0.02)
    a = list(EDGE_FEATURE_NAMES["associative"])
    # floor and table top are parallel but 0.7 m apart: hardly coplanar
    assert assoc[(1, 0)][a.index("coplanarity")] < 1e-5
    # floor meets the wall in a concave corner
    assert assoc[(0, 2)][a.index("convexity")] < 0


def test_edge_builder_needs_node_featurizer_geometry():
    g = SceneGraph(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NodeFeaturizer"):
        EdgeGraphBuilder().fit_transform([g])


def test_bad_inputs(table_scene):
    with pytest.raises(TypeError, match="list of Scene"):
        NodeFeaturizer().fit(table_scene)
    with pytest.raises(ValueError, match="no segments"):
        NodeFeaturizer().fit_transform([table_scene.replace(segments=None)])
    with pytest.raises(ValueError, match="no point belongs"):
        NodeFeaturizer().fit_transform([table_scene.replace(
            segments=np.full(table_scene.n_points, -1))])
    with pytest.raises(ValueError):
        EdgeGraphBuilder(context_range=-1).fit([SceneGraph(np.zeros((1, 1)))])
    assert clone(EdgeGraphBuilder(context_range=0.3)).context_range == 0.3


def test_hog_responds_to_edges():
    img = np.zeros((32, 32, 3))
    assert np.all(felzenszwalb_hog(img, 8) == 0)
    img[:, 16:] = 1.0  # vertical edge: horizontal gradient (orientation 0)
    h = felzenszwalb_hog(img, 8)
    assert h.shape == (4, 4, 31)
    edge_cells = h[:, 1:3]
    assert np.argmax(edge_cells[..., :18].mean(axis=(0, 1))) == 0
    assert edge_cells[..., 27:].sum() > 0
    with pytest.raises(ValueError, match="smaller than one"):
        felzenszwalb_hog(np.zeros((4, 4, 3)), 8)


def test_graph_binner_fits_on_training_graphs_only(table_scene):
    g = NodeFeaturizer().fit_transform([table_scene])[0]
    e = EdgeGraphBuilder(context_range=0.8).fit_transform([g])
    b = SceneGraphBinner(n_bins=4).fit(e)
    out = b.transform(e)[0]
    assert out.node_features.shape == (3, 56 * 4)
    assert set(np.unique(out.node_features)) <= {0, 1}
    assert out.edge_features["associative"].shape == (len(out.edges), 5 * 4)
    assert out.labels.tolist() == g.labels.tolist()


@pytest.mark.parametrize("radius", [0.05, 0.3, 1.0])
def test_close_segment_pairs_are_the_brute_force_closest_distances(radius):
    # flat segments (where the k-d trees differ most), touching and duplicated points
    from sklearn_scenecrf.features import close_segment_pairs

    rng = np.random.default_rng(3)
    segs = []
    for s in range(12):
        n = int(rng.integers(5, 400))
        p = rng.uniform(0, 0.5, (n, 3)) + rng.uniform(0, 1.5, 3)
        if s % 3 == 0:
            p[:, s % 3] = p[0, s % 3]  # a plane
        segs.append(p)
    segs[5][:3] = segs[4][:3]  # shared points: distance 0
    points = np.concatenate(segs)
    offsets = np.r_[0, np.cumsum([len(p) for p in segs])]
    pairs, dist = close_segment_pairs(points, offsets, radius)
    want = {}
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            d = cdist(segs[i], segs[j]).min()
            if d < radius:
                want[i, j] = d
    assert {tuple(p) for p in pairs.tolist()} == set(want)
    np.testing.assert_allclose(dist, [want[tuple(p)] for p in pairs.tolist()], rtol=1e-12)
