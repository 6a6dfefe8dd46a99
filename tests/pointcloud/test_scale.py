"""The bounded-memory paths of the front end give the results of the direct ones."""

import numpy as np
import pytest
from joblib import parallel_config
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sklearn_scenecrf import EdgeGraphBuilder, NodeFeaturizer, Scene, make_indoor_scenes
from sklearn_scenecrf.features._featurizers import _box_pairs
from sklearn_scenecrf.model import SEGMENTER_PARAMS
from sklearn_scenecrf.pointcloud import _segmentation as segmentation
from sklearn_scenecrf.pointcloud._segmentation import SceneSegmenter, _Forest

DEMO = SEGMENTER_PARAMS  # the package's recipe


@pytest.fixture(scope="module")
def scenes():
    return make_indoor_scenes(2, kind="office", n_views=3, image_size=(120, 90),
                              random_state=3)


def _same_partition(a, b):
    """Equal segment arrays (the message counts the points that differ)."""
    assert np.array_equal(a, b), f"{np.sum(a != b)} of {len(a)} points differ"


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("settings", [{}, DEMO, dict(DEMO, color_threshold=0.15)],
                         ids=["defaults", "demo", "demo-colour"])
def test_chunked_radius_graph_gives_identical_segments_and_features(scenes, settings, compiled,
                                                                    monkeypatch):
    monkeypatch.setattr(segmentation, "_USE_COMPILED", compiled)
    scene = scenes[0]
    ref = SceneSegmenter(chunk_size=None, **settings).fit_transform([scene])[0]
    assert ref.segments.max() >= 5  # a scene with some structure
    graphs_ref = EdgeGraphBuilder(context_range=0.3).fit_transform(
        NodeFeaturizer().fit_transform([ref]))
    # tiny buffers too: the link forest is merged and the Dijkstra pairs are
    # pruned many times over (numpy); the kernels stop and resume (compiled)
    monkeypatch.setattr(segmentation, "_buffer_budget", lambda n: 200)
    monkeypatch.setattr(segmentation, "_ROOM", 64)
    # with n_jobs=2 threads find the pairs of the next blocks and the normals
    for chunk_size, n_jobs in ((3000, 1), (500, 2), (97, 2)):
        out = SceneSegmenter(chunk_size=chunk_size, n_jobs=n_jobs,
                             **settings).fit_transform([scene])[0]
        _same_partition(ref.segments, out.segments)
        assert np.array_equal(ref.normals, out.normals)
        g, = EdgeGraphBuilder(context_range=0.3).fit_transform(
            NodeFeaturizer().fit_transform([out]))
        assert np.array_equal(g.node_features, graphs_ref[0].node_features)
        assert np.array_equal(g.edges, graphs_ref[0].edges)
        for t, f in graphs_ref[0].edge_features.items():
            assert np.array_equal(g.edge_features[t], f)


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
def test_chunked_segmentation_of_points_without_neighbours(compiled, monkeypatch):
    monkeypatch.setattr(segmentation, "_USE_COMPILED", compiled)
    # 40 points 1 m apart: no pair within the radius, every point its own segment
    pts = np.c_[np.arange(40.0), np.zeros(40), np.zeros(40)]
    for chunk_size in (None, 7, 1):
        seg = SceneSegmenter(min_size=1, chunk_size=chunk_size).fit_transform(
            [Scene(pts)])[0].segments
        assert sorted(seg) == list(range(40))


def test_forest_merges_batches_into_connected_components(rng):
    n = 2000
    links = rng.integers(0, n, (1500, 2)).astype(np.int32)
    graph = coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(n, n))
    n_ref, ref = connected_components(graph, directed=False)
    forest = _Forest(n, budget=50)
    for batch in np.array_split(links, 37):
        forest.add(batch)
    got = forest.components()
    # the same partition: labels map one to one
    pairs = np.unique(np.c_[ref, got], axis=0)
    assert len(pairs) == n_ref == len(np.unique(got))


def test_box_pairs_match_all_pairs(rng):
    for trial in range(30):
        S = int(rng.integers(1, 120))
        lo = rng.random((S, 3)) * 5
        if trial % 2:
            lo[:, 0] = np.round(lo[:, 0])  # equal low ends along the sweep axis
        hi = lo + rng.random((S, 3)) * (0 if trial % 5 == 0 else 1.5)
        reach = float(rng.choice([0.05, 0.6, 3.0]))
        i, j = np.triu_indices(S, k=1)
        gap = np.maximum(0.0, np.maximum(lo[i] - hi[j], lo[j] - hi[i]))
        near = np.linalg.norm(gap, axis=1) < reach
        want = np.c_[i[near], j[near]]
        for max_pairs in (1, 13, 1 << 22):
            assert np.array_equal(_box_pairs(lo, hi, reach, max_pairs=max_pairs), want)


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
def test_scenes_in_parallel_give_the_serial_result(scenes, compiled, monkeypatch):
    monkeypatch.setattr(segmentation, "_USE_COMPILED", compiled)
    small = [s.subset(np.arange(s.n_points) % 2 == 0) for s in scenes]
    serial = SceneSegmenter(**DEMO).fit_transform(small)
    with parallel_config(backend="threading"):
        par = SceneSegmenter(n_jobs=2, **DEMO).fit_transform(small)
        graphs = NodeFeaturizer(n_jobs=2).fit_transform(par)
    for a, b in zip(serial, par):
        _same_partition(a.segments, b.segments)
    ref = NodeFeaturizer().fit_transform(serial)
    for a, b in zip(ref, graphs):
        assert np.array_equal(a.node_features, b.node_features)


# -- the compiled path gives the numpy path's segments ---------------------------
def _both_paths(scene, monkeypatch, **params):
    """The segmented scene by the numpy path and by the compiled one."""
    with monkeypatch.context() as m:
        m.setattr(segmentation, "_USE_COMPILED", False)
        ref = SceneSegmenter(**params).fit_transform([scene])[0]
    assert segmentation._compiled()  # numba is a dependency: the compiled path runs
    return ref, SceneSegmenter(**params).fit_transform([scene])[0]


@pytest.mark.parametrize("settings", [{}, DEMO, dict(DEMO, color_threshold=0.15),
                                      dict(DEMO, voxel_size=None, radius=0.04)],
                         ids=["defaults", "demo", "demo-colour", "demo-no-voxels"])
def test_compiled_path_gives_the_numpy_segments_and_normals(scenes, settings, monkeypatch):
    for scene in scenes:
        for n_jobs in (1, 2):
            ref, out = _both_paths(scene, monkeypatch, n_jobs=n_jobs, **settings)
            assert ref.segments.max() >= 2  # some structure
            _same_partition(ref.segments, out.segments)
            assert np.array_equal(ref.normals, out.normals)


def test_compiled_path_with_given_normals_and_without_cameras(scenes, monkeypatch):
    scene = scenes[1]
    est = SceneSegmenter(**DEMO).fit_transform([scene])[0]
    given = scene.replace(normals=est.normals)  # as if the scanner gave them
    ref, out = _both_paths(given, monkeypatch, **DEMO)
    _same_partition(ref.segments, out.segments)
    assert out.normals is given.normals
    bare = Scene(scene.points)  # no cameras: the normals face up instead
    ref, out = _both_paths(bare, monkeypatch)
    _same_partition(ref.segments, out.segments)
    assert np.array_equal(ref.normals, out.normals)


def test_a_grid_too_big_for_int64_keys_falls_back_to_the_numpy_path(monkeypatch):
    rng = np.random.default_rng(5)
    pts = np.r_[rng.random((3000, 3)) * [1, 1, 0.002], [[1e17, 1e17, 1e17]]]
    assert segmentation._grid(pts, 0.05) is None
    ref, out = _both_paths(Scene(pts), monkeypatch, radius=0.05, min_size=1)
    _same_partition(ref.segments, out.segments)
    assert np.array_equal(ref.normals, out.normals)


@pytest.mark.slow
def test_compiled_path_gives_the_numpy_segments_at_a_million_points(monkeypatch):
    # benchmarks/frontend.py's scene and settings: one office at Kinect resolution,
    # thinned to 1M points, the recipe with 1 cm voxels (60M pairs within the radius)
    big = make_indoor_scenes(1, kind="office", n_views=5, image_size=(640, 480),
                             random_state=0)[0]
    rng = np.random.default_rng(0)
    scene = big.subset(np.sort(rng.choice(big.n_points, 1_000_000, replace=False)))
    ref, out = _both_paths(scene, monkeypatch, **dict(DEMO, voxel_size=0.01), n_jobs=2)
    assert ref.segments.max() >= 40
    _same_partition(ref.segments, out.segments)
    assert np.array_equal(ref.normals, out.normals)
