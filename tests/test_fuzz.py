"""Property-based and fuzz tests (issue 5, part 2), with hypothesis.

Random energies and scene graphs go through every inference backend, random
small scenes through every transformer, and corrupted files through every
reader (PCD ascii / binary / binary_compressed, PLY ascii / binary in both
byte orders, svm_struct scenes, raw node features): bit flips, truncation,
inserted and deleted bytes, edited header numbers.  Only ValueError may come
out of a bad file, and a header declaring far more than the file holds must
be refused in bounded memory (measured in a subprocess, where a crash fails
the test).  The runs are derandomised (the same examples every time, no
example database) and kept small: see ``max_examples`` on each test.
"""

import itertools
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sklearn_scenecrf import (
    EdgeGraphBuilder,
    Energy,
    NodeFeaturizer,
    ParsimoniousMRFClassifier,
    Scene,
    SceneGraph,
    SceneGraphBinner,
    SceneSegmenter,
    get_inference,
    make_scene_graphs,
)
from sklearn_scenecrf.datasets import read_raw_node_features, read_svmstruct_scene
from sklearn_scenecrf.features import EDGE_FEATURE_NAMES
from sklearn_scenecrf.inference import solve_qpbo, sum_to_one_reparametrization
from sklearn_scenecrf.pointcloud import read_scene, write_scene

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
SINGLE_LABEL = ("mip", "lp", "qpbo_complete")


def _tol(e):
    """Slack for comparing scores: HiGHS stops at a relative gap of 1e-6."""
    return 1e-5 * (1.0 + np.abs(e.unary).sum() + np.abs(e.pairwise).sum())


def _brute_force(e):
    """Best single-label score by enumerating all K**n labellings."""
    n, K = e.unary.shape
    Y = np.array(list(itertools.product(range(K), repeat=n)))
    s = e.unary[np.arange(n), Y].sum(axis=1)
    if len(e.edges):
        s = s + e.pairwise[np.arange(len(e.edges)), Y[:, e.edges[:, 0]],
                           Y[:, e.edges[:, 1]]].sum(axis=1)
    return float(s.max())


# -- strategies -------------------------------------------------------------------------
@st.composite
def energies(draw, max_nodes=8, max_classes=5, loops=True):
    """Small energies: 1-8 nodes, 2-5 classes, random edges with repeats, both
    directions and (for ``loops``) self loops; scores at three magnitudes."""
    n = draw(st.integers(1, max_nodes))
    K = draw(st.integers(2, max_classes))
    pair = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))
    if not loops:
        pair = pair.filter(lambda p: p[0] != p[1])
    edges = draw(st.lists(pair, max_size=14)) if (loops or n > 1) else []
    if edges:  # repeated edges and their reverses
        edges += draw(st.lists(st.sampled_from(edges), max_size=3))
        edges += [(j, i) for i, j in draw(st.lists(st.sampled_from(edges), max_size=3))]
    scale = draw(st.sampled_from([1e-2, 1.0, 1e3]))
    values = st.floats(-4, 4, allow_nan=False, width=32)
    unary = draw(hnp.arrays(np.float64, (n, K), elements=values))
    pairwise = draw(hnp.arrays(np.float64, (len(edges), K, K), elements=values))
    return Energy(scale * unary, np.array(edges, dtype=np.intp).reshape(-1, 2), scale * pairwise)


@st.composite
def point_clouds(draw):
    """Small scans, including degenerate ones: a plane, a line, a corner,
    repeated points, one spot; optional colours and labels."""
    n = draw(st.integers(20, 250))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    shape = draw(st.sampled_from(["cloud", "plane", "corner", "line", "spot", "repeats"]))
    if shape == "cloud":
        pts = rng.random((n, 3))
    elif shape == "plane":
        pts = np.c_[rng.random((n, 2)), np.zeros(n)]
    elif shape == "corner":
        m = n // 2
        pts = np.vstack([np.c_[rng.random((m, 2)), np.zeros(m)],
                         np.c_[rng.random(n - m), np.zeros(n - m), rng.random(n - m)]])
    elif shape == "line":
        pts = np.c_[np.linspace(0, 1, n), np.zeros(n), np.zeros(n)]
    elif shape == "spot":
        pts = np.tile(rng.random(3), (n, 1))
    else:
        pts = rng.random((n, 3))
        pts[rng.integers(0, n, n // 2)] = pts[0]
    pts = pts * draw(st.sampled_from([0.05, 0.5, 3.0])) + draw(st.sampled_from([0.0, 100.0]))
    colors = rng.random((n, 3)) if draw(st.booleans()) else None
    labels = rng.choice(["wall", "floor", ""], n) if draw(st.booleans()) else None
    return Scene(pts, colors=colors, labels=labels, name=f"{shape}-{seed}")


# -- inference backends -----------------------------------------------------------------
@settings(max_examples=120, **SETTINGS)
@given(energies())
def test_backends_label_every_segment_and_mip_scores_best(e):
    n, K = e.unary.shape
    tol = _tol(e)
    res = {name: get_inference(name)(e) for name in SINGLE_LABEL + ("qpbo",)}
    for name in SINGLE_LABEL:  # one label per segment
        labels = np.asarray(res[name].labels)
        assert labels.shape == (n,) and labels.dtype.kind in "iu", name
        assert labels.min() >= 0 and labels.max() < K, name
    best = e.score(res["mip"].labels)
    assert res["mip"].objective == pytest.approx(best, abs=tol)
    for name in ("lp", "qpbo_complete"):  # the exact optimum beats every labelling
        assert best >= e.score(res[name].labels) - tol, name
    assert res["lp"].objective >= best - tol  # relaxations bound it from above
    # QPBO's documented contract: half-integral Y, -1 where a row is not one class,
    # its objective an upper bound; a complete labelling is optimal
    q = res["qpbo"]
    assert q.labels.shape == (n,) and q.labels.min() >= -1 and q.labels.max() < K
    assert np.all(np.isin(q.Y, (0.0, 0.5, 1.0)))
    one_hot = (q.Y == 1).sum(axis=1) == 1
    assert np.array_equal(q.labels >= 0, one_hot & ((q.Y == 0.5).sum(axis=1) == 0))
    assert np.array_equal(q.labels[q.labels >= 0], np.argmax(q.Y, axis=1)[q.labels >= 0])
    if q.optimal and (q.labels >= 0).all():
        assert e.score(q.labels) == pytest.approx(best, abs=tol)
    # the roof dual of the re-parametrised energy, plus its constant, bounds the optimum
    # (the "qpbo" backend adds it back: test_qpbo_backend_objective_bounds_the_optimum)
    r, c = sum_to_one_reparametrization(e, return_constant=True)
    assert solve_qpbo(r).objective + c >= best - tol


@settings(max_examples=80, **SETTINGS)
@given(energies(max_nodes=6, max_classes=4))
def test_mip_equals_brute_force(e):
    best = _brute_force(e)
    res = get_inference("mip")(e)
    assert e.score(res.labels) == pytest.approx(best, abs=_tol(e))
    assert e.score(get_inference("qpbo_complete")(e).labels) <= best + _tol(e)


def _cbc_available():
    try:
        import pulp
    except ImportError:
        return False
    return pulp.COIN_CMD(msg=False).available() or pulp.PULP_CBC_CMD(msg=False).available()


@pytest.mark.skipif(not _cbc_available(), reason="PuLP with CBC is not installed")
@settings(max_examples=12, **SETTINGS)
@given(energies(max_nodes=6, max_classes=4).filter(lambda e: np.abs(e.unary).max() >= 1))
def test_pulp_with_cbc_agrees_with_mip(e):
    # magnitudes >= 1: CBC's absolute tolerances (~1e-6) mislabel energies of ~1e-6
    # (reported for mip.solve_pulp)
    res = get_inference("pulp")(e)
    assert res.labels.shape == (e.n_nodes,) and res.labels.min() >= 0
    assert e.score(res.labels) == pytest.approx(e.score(get_inference("mip")(e).labels),
                                                abs=_tol(e))


@settings(max_examples=60, **SETTINGS)
@given(energies(), st.data())
def test_edge_direction_order_and_repeats_do_not_change_the_problem(e, data):
    # reversing an edge transposes its table; splitting one into two repeated edges
    # and shuffling the edge order leave every labelling's score as it was
    m = len(e.edges)
    flip = np.array(data.draw(st.lists(st.booleans(), min_size=m, max_size=m)), bool)
    edges = np.where(flip[:, None], e.edges[:, ::-1], e.edges)
    P = np.where(flip[:, None, None], e.pairwise.transpose(0, 2, 1), e.pairwise)
    split = np.array(data.draw(st.lists(st.booleans(), min_size=m, max_size=m)), bool)
    edges = np.concatenate([edges, edges[split]])
    P = np.concatenate([P, P[split]])
    P[:m][split] *= 0.25
    P[m:] *= 0.75
    order = np.array(data.draw(st.permutations(range(len(edges)))), dtype=np.intp)
    e2 = Energy(e.unary, edges[order].reshape(-1, 2), P[order].reshape(-1, e.n_classes,
                                                                          e.n_classes))
    tol = _tol(e)
    for _ in range(3):
        y = np.array(data.draw(st.lists(st.integers(-1, e.n_classes - 1), min_size=e.n_nodes,
                                        max_size=e.n_nodes)))
        assert e2.score(y) == pytest.approx(e.score(y), abs=tol)
    c1, c2 = e.canonical(), e2.canonical()
    np.testing.assert_array_equal(c1.edges, c2.edges)
    np.testing.assert_allclose(c1.pairwise, c2.pairwise, atol=tol)
    np.testing.assert_allclose(c1.unary, c2.unary, atol=tol)
    for name in ("mip", "qpbo_complete"):
        lab = get_inference(name)(e2).labels
        assert lab.min() >= 0
    assert e.score(get_inference("mip")(e2).labels) == pytest.approx(
        e.score(get_inference("mip")(e).labels), abs=tol)


# -- a fitted classifier on synthetic graphs ---------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    graphs, parts = make_scene_graphs(8, noise=1.0, random_state=0, return_object_parts=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clf = ParsimoniousMRFClassifier(C=1.0, object_parts=parts,
                                        train_inference="qpbo_complete", max_iter=60).fit(graphs)
    tests = make_scene_graphs(6, noise=1.0, objects_per_scene=(1, 4), random_state=1)
    return clf, tests


def _permuted(g, perm, edge_order):
    """``g`` with node ``perm[k]`` renumbered ``k`` and the edges reordered."""
    inv = np.argsort(perm)
    return SceneGraph(g.node_features[perm], inv[g.edges][edge_order],
                      {t: f[edge_order] for t, f in g.edge_features.items()},
                      labels=g.labels[perm], scene_id=g.scene_id)


@settings(max_examples=25, **SETTINGS)
@given(st.data())
def test_predictions_do_not_depend_on_node_order(fitted, data):
    clf, tests = fitted
    g = tests[data.draw(st.integers(0, len(tests) - 1), label="graph")]
    perm = np.array(data.draw(st.permutations(range(g.n_nodes)), label="nodes"))
    order = np.array(data.draw(st.permutations(range(g.n_edges)), label="edges"), dtype=np.intp)
    h = _permuted(g, perm, order)
    [e], [f] = clf.energies([g]), clf.energies([h])
    np.testing.assert_allclose(f.unary, e.unary[perm], rtol=1e-12, atol=1e-12)
    [a], [b] = clf.predict([g]), clf.predict([h])
    if not np.array_equal(b, a[perm]):  # only a tie may break differently
        ia = np.searchsorted(clf.classes_, a)
        ib = np.searchsorted(clf.classes_, b)[np.argsort(perm)]
        assert e.score(ib) == pytest.approx(e.score(ia), abs=_tol(e))


@st.composite
def random_graphs(draw, n_features=6, classes=None):
    """Graphs of the synthetic layout with random edges (repeats, both directions);
    labelled from ``classes`` when given."""
    n = draw(st.integers(1, 8))
    pair = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda p: p[0] != p[1])
    edges = draw(st.lists(pair, max_size=16)) if n > 1 else []
    if edges:
        edges += draw(st.lists(st.sampled_from(edges), max_size=4))
    m = len(edges)
    f = st.floats(-5, 5, allow_nan=False, width=32)
    return SceneGraph(draw(hnp.arrays(np.float64, (n, n_features), elements=f)),
                      np.array(edges, dtype=np.intp).reshape(-1, 2),
                      {"associative": draw(hnp.arrays(np.float64, (m, 1), elements=f)),
                       "non_associative": draw(hnp.arrays(np.float64, (m, 2), elements=f))},
                      labels=None if classes is None else draw(
                          st.lists(st.sampled_from(classes), min_size=n, max_size=n)))


@settings(max_examples=25, **SETTINGS)
@given(random_graphs(), st.data())
def test_random_graphs_through_every_backend(fitted, g, data):
    clf, _ = fitted
    [e] = clf.energies([g])
    assert np.all(np.isfinite(e.unary)) and np.all(np.isfinite(e.pairwise))
    for name in SINGLE_LABEL:
        [pred] = clf.predict([g], inference=name)
        assert pred.shape == (g.n_nodes,) and np.isin(pred, clf.classes_).all(), name
    [pred] = clf.predict([g], inference="qpbo")  # may leave segments unlabelled
    assert np.isin(pred, np.append(clf.classes_, "unlabelled")).all()
    # a repeated edge adds its pairwise score once more (SceneGraph's documented rule)
    if g.n_edges:
        rep = np.array(data.draw(st.lists(st.integers(0, g.n_edges - 1), min_size=1,
                                          max_size=4)))
        g2 = SceneGraph(g.node_features, np.concatenate([g.edges, g.edges[rep]]),
                        {t: np.concatenate([f, f[rep]]) for t, f in g.edge_features.items()})
        [e2] = clf.energies([g2])
        y = np.array(data.draw(st.lists(st.integers(0, len(clf.classes_) - 1),
                                        min_size=g.n_nodes, max_size=g.n_nodes)))
        extra = e.pairwise[rep, y[g.edges[rep, 0]], y[g.edges[rep, 1]]].sum()
        assert e2.score(y) == pytest.approx(e.score(y) + extra, abs=_tol(e2))
        [pred2] = clf.predict([g2])
        assert pred2.shape == (g.n_nodes,)


@settings(max_examples=15, **SETTINGS)
@given(st.lists(random_graphs(n_features=3, classes=["a", "b", "c"]), min_size=1, max_size=3),
       st.sampled_from(["parsimonious", "associative", "non_associative", "node_only"]),
       st.sampled_from(["lp", "qpbo_complete"]), st.sampled_from(["micro", "macro"]))
def test_fit_on_random_small_graphs(graphs, potentials, train_inference, loss):
    n_classes = len({c for g in graphs for c in g.labels})
    clf = ParsimoniousMRFClassifier(potentials=potentials, train_inference=train_inference,
                                    loss=loss, max_iter=15)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # max_iter reached
        if n_classes < 2:
            with pytest.raises(ValueError, match="at least two classes"):
                clf.fit(graphs)
            return
        clf.fit(graphs)
    assert np.all(np.isfinite(clf.coef_))
    for g, pred in zip(graphs, clf.predict(graphs)):
        assert pred.shape == (g.n_nodes,) and np.isin(pred, clf.classes_).all()


# -- the front end on random small scans --------------------------------------------------
@settings(max_examples=40, **SETTINGS)
@given(point_clouds(), st.sampled_from([0.05, 0.2]), st.sampled_from([1, 5]),
       st.sampled_from([None, 0.01]), st.sampled_from([0.1, 0.6]))
def test_transformers_on_random_scans(scene, radius, min_size, voxel, context):
    n = scene.n_points
    [seg] = SceneSegmenter(radius=radius, min_size=min_size, voxel_size=voxel).fit_transform(
        [scene])
    assert seg.n_points == n and seg.segments.shape == (n,)
    ids = np.unique(seg.segments[seg.segments >= 0])
    assert seg.segments.min() >= -1 and np.array_equal(ids, np.arange(len(ids)))
    np.testing.assert_array_equal(seg.points, scene.points)
    event(f"segments: {min(len(ids), 3)}{'+' if len(ids) >= 3 else ''}")
    if len(ids) == 0:  # every segment below min_size: the documented error
        with pytest.raises(ValueError, match="no point belongs to a segment"):
            NodeFeaturizer().fit_transform([seg])
        return
    [g] = NodeFeaturizer().fit_transform([seg])
    assert g.n_nodes == len(ids) and g.node_features.shape[1] == len(
        NodeFeaturizer().fit([seg]).get_feature_names_out())
    assert np.all(np.isfinite(g.node_features))
    [h] = EdgeGraphBuilder(context_range=context).fit_transform([g])
    event("with edges" if h.n_edges else "no edges")
    assert h.n_nodes == g.n_nodes and np.array_equal(h.node_features, g.node_features)
    if h.n_edges:
        assert h.edges.min() >= 0 and h.edges.max() < h.n_nodes
        assert np.all(h.edges[:, 0] != h.edges[:, 1])
        fwd = {tuple(p) for p in h.edges.tolist()}
        assert fwd == {(j, i) for i, j in fwd}  # both directions
    for t, F in h.edge_features.items():
        assert F.shape[0] == h.n_edges and np.all(np.isfinite(F)), t
    [b] = SceneGraphBinner(n_bins=3).fit_transform([h])
    assert b.node_features.shape == (h.n_nodes, 3 * h.node_features.shape[1])
    assert set(np.unique(b.node_features)) <= {0, 1}
    for t, F in b.edge_features.items():
        assert F.shape == (h.n_edges, 3 * h.edge_features[t].shape[1])
    np.testing.assert_array_equal(b.edges, h.edges)


# -- files: round trips, and corrupted bytes ------------------------------------------------
FORMATS = [("pcd", True), ("pcd", False), ("ply", True), ("ply", False)]


@settings(max_examples=25, **SETTINGS)
@given(point_clouds(), st.sampled_from(FORMATS), st.booleans())
def test_write_read_round_trip(tmp_path, scene, fmt, more):
    ext, binary = fmt
    if more:  # normals, segments and views too
        rng = np.random.default_rng(scene.n_points)
        n = scene.n_points
        scene = scene.replace(normals=rng.normal(size=(n, 3)),
                              segments=rng.integers(-1, 5, n),
                              camera_index=rng.integers(-1, 3, n))
    back = read_scene(write_scene(scene, tmp_path / f"r.{ext}", binary=binary))
    for key in ("points", "colors", "normals", "segments", "camera_index", "labels"):
        a, b = getattr(scene, key), getattr(back, key)
        assert (a is None) == (b is None), key
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=key)


# Every reader's documented exceptions for a bad file: ValueError (naming the file), and
# OSError for a path it cannot read; nothing else may come out, and no crash.
FILE_KINDS = ["pcd-binary", "pcd-ascii", "pcd-binary_compressed", "ply-binary",
              "ply-ascii", "ply-binary_big_endian", "svm_struct", "nodefeats"]


def _lzf_literals(data):
    """A valid LZF stream of literal runs only (no compressor needed)."""
    return b"".join(bytes([len(data[i:i + 32]) - 1]) + data[i:i + 32]
                    for i in range(0, len(data), 32))


def _compressed_pcd(s):
    """A ``DATA binary_compressed`` PCD of ``s``: Open3D's (LZF back references), else
    a literal-only stream made here."""
    n = s.n_points
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    if o3d is not None:
        pc = o3d.t.geometry.PointCloud()
        pc.point.positions = o3d.core.Tensor(s.points.astype(np.float32))
        pc.point.colors = o3d.core.Tensor(np.round(s.colors * 255).astype(np.uint8))
        pc.point["segment"] = o3d.core.Tensor(s.segments.astype(np.int32).reshape(-1, 1))
        pc.point["label"] = o3d.core.Tensor((np.arange(n) % 3).astype(np.int32).reshape(-1, 1))
        tmp = tempfile.mkdtemp()
        path = os.path.join(tmp, "c.pcd")
        o3d.t.io.write_point_cloud(path, pc, compressed=True)
        with open(path, "rb") as fh:
            raw = fh.read()
        shutil.rmtree(tmp)
        return raw
    cols = [s.points[:, i].astype("<f4") for i in range(3)] + [s.segments.astype("<i4")]
    body = b"".join(c.tobytes() for c in cols)
    comp = _lzf_literals(body)
    return (f"VERSION 0.7\nFIELDS x y z segment\nSIZE 4 4 4 4\nTYPE F F F I\n"
            f"COUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA binary_compressed\n"
            ).encode() + struct.pack("<II", len(comp), len(body)) + comp


def _big_endian_ply(s):
    """A ``binary_big_endian`` PLY (our writer writes little-endian), with a face
    element after the vertices."""
    n = s.n_points
    rec = np.dtype([("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("red", "u1"), ("green", "u1"),
                    ("blue", "u1"), ("segments", ">i4")])
    v = np.zeros(n, rec)
    for i, a in enumerate("xyz"):
        v[a] = s.points[:, i]
    for i, a in enumerate(("red", "green", "blue")):
        v[a] = np.round(s.colors[:, i] * 255)
    v["segments"] = s.segments
    head = (f"ply\nformat binary_big_endian 1.0\nelement vertex {n}\nproperty float x\n"
            "property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
            "property uchar blue\nproperty int segments\nelement face 1\n"
            "property list uchar int vertex_indices\nend_header\n").encode()
    return head + v.tobytes() + bytes([3]) + np.array([0, 1, 2], ">i4").tobytes()


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory):
    """The bytes of one valid file per format, to corrupt: (file name, bytes)."""
    tmp_path = tmp_path_factory.mktemp("valid")
    rng = np.random.default_rng(0)
    n = 12
    s = Scene(rng.normal(size=(n, 3)), colors=rng.random((n, 3)),
              normals=rng.normal(size=(n, 3)), camera_index=rng.integers(-1, 2, n),
              segments=rng.integers(-1, 4, n), labels=rng.choice(["wall", "floor", ""], n),
              metadata={"distance": rng.random(n)})
    files = {f"{ext}-{'binary' if binary else 'ascii'}":
             (f"c.{ext}", write_scene(s, tmp_path / f"v.{ext}", binary=binary).read_bytes())
             for ext, binary in FORMATS}
    files["pcd-binary_compressed"] = ("c.pcd", _compressed_pcd(s))
    files["ply-binary_big_endian"] = ("c.ply", _big_endian_ply(s))
    files["svm_struct"] = ("datas_1.txt", (
        "3 2 17 1\n1 7 1:1 2:0 3:1\n3 8 1:0 2:1 3:1\n16 9 1:1 2:1 3:0\n"
        "3 16 8 9 1:1 2:0 3:1\n16 3 9 8 1:0 2:1 3:1\n").encode())
    files["nodefeats"] = ("home_data_nodefeats.txt", (
        "#scene\n#segment\n#label\n#height\n#hue\n@DATA\n1 7 3 0.5 0.25\n1 8 1 1.5 -2\n"
        "2 7 3 0.125 1e-3\n").encode())
    for kind, (name, raw) in files.items():  # each valid as it is
        path = tmp_path / name
        path.write_bytes(raw)
        _read(kind, path)
    return files


def _read(kind, path):
    if kind == "svm_struct":
        return read_svmstruct_scene(path)
    if kind == "nodefeats":
        return read_raw_node_features(path)
    return read_scene(path)


# numbers to put in headers: off by one, zero, negative, and far too large for the file
HEADER_NUMBERS = [b"0", b"1", b"-1", b"2", b"11", b"13", b"24", b"100", b"400", b"1000000",
                  b"2147483648", b"4294967297", b"9223372036854775808", b"1" + b"0" * 30]


@st.composite
def mutations(draw, raw):
    """Up to four edits of a file: truncate, flip a bit, overwrite bytes, insert bytes,
    delete a span, change a digit, or replace a whole number (a count or size in a
    header; in text files anywhere) with one of ``HEADER_NUMBERS``."""
    b = bytearray(raw)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "overwrite", "insert", "delete",
                                   "digit", "number", "number"]))
        if not b:
            break
        i = draw(st.integers(0, len(b) - 1))
        if op == "truncate":
            del b[i:]
        elif op == "flip":
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "overwrite":
            new = draw(st.binary(min_size=1, max_size=4))
            b[i:i + len(new)] = new
        elif op == "insert":
            b[i:i] = draw(st.one_of(st.binary(min_size=1, max_size=6), st.sampled_from(
                [b"nan ", b"inf ", b"-1 ", b"\n", b"# x\n", b"1:2 ", b"99999999 ", b" ",
                 b"300 ", b"1e30 ", b"2.5 "])))
        elif op == "delete":
            del b[i:i + draw(st.integers(1, 16))]
        elif op == "digit":
            digits = [k for k, c in enumerate(b) if 48 <= c <= 57]
            if digits:
                b[digits[draw(st.integers(0, len(digits) - 1))]] = draw(st.integers(48, 57))
        else:
            end = bytes(b).find(b"end_header\n")
            end = bytes(b).find(b"DATA ") if end < 0 else end
            head = bytes(b[:end if end > 0 else len(b)])  # the header, or the whole text
            spans = [m.span() for m in re.finditer(rb"[0-9]+", head)]
            if spans:
                lo, hi = spans[draw(st.integers(0, len(spans) - 1))]
                b[lo:hi] = draw(st.sampled_from(HEADER_NUMBERS))
    return bytes(b)


@pytest.mark.parametrize("kind", FILE_KINDS)
@settings(max_examples=300, **SETTINGS)
@given(data=st.data())
def test_corrupted_files_give_clean_errors(tmp_path, valid_files, kind, data):
    name, raw = valid_files[kind]
    path = tmp_path / name
    path.write_bytes(data.draw(mutations(raw), label="bytes"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a reader warning instead of an error is a failure too
        try:
            out = _read(kind, path)
        except ValueError as exc:  # the one documented exception for a bad file
            assert str(path) in str(exc)  # names the file
            if "remove_nonfinite=True" not in str(exc):
                event("clean error")
                return
            try:  # NaN or inf points: dropping them must work, or fail cleanly too
                out = read_scene(path, remove_nonfinite=True)
            except ValueError as exc:
                event("clean error")
                assert str(path) in str(exc)
                return
            event("parsed without the non-finite points")
    event("parsed")
    # what parses must be a valid, finite result
    if kind == "svm_struct":
        assert out.n_nodes >= 1 and np.all(np.isfinite(out.node_features))
    elif kind == "nodefeats":
        assert len(out.segment) >= 1 and np.all(np.isfinite(out.data))
    else:
        assert out.n_points >= 1 and np.all(np.isfinite(out.points))
        out.validate()


def _declared_count_cases(valid_files, tmp_path):
    """(kind, path, count) of valid files whose header declares far more than the file
    holds; ``count``, when not None, is the number the error message must name."""
    cases = []

    def add(kind, raw, tag, count=None):
        name = valid_files[kind][0]
        path = tmp_path / f"{len(cases)}-{tag}-{name}"
        path.write_bytes(raw)
        cases.append((kind, str(path), None if count is None else str(count)))

    for kind in ("pcd-binary", "pcd-ascii", "pcd-binary_compressed"):
        raw = valid_files[kind][1]
        for count in (100, 400, 1_000_000, 10**9, 2**32 + 12, 10**30):
            c = str(count).encode()
            add(kind, raw.replace(b"POINTS 12\n", b"POINTS " + c + b"\n").replace(
                b"WIDTH 12\n", b"WIDTH " + c + b"\n"), "points", count)
            add(kind, raw.replace(b"POINTS 12\n", b"POINTS " + c + b"\n"), "only", count)
        add(kind, re.sub(rb"COUNT 1", b"COUNT 1000000000", raw, count=1), "count")
        if kind != "pcd-ascii":  # the first field's size, 8 <-> 4 (its TYPE F allows both)
            add(kind, re.sub(rb"SIZE (\d)", lambda m: b"SIZE %d" % (12 - int(m[1])), raw,
                             count=1), "size")
    raw = valid_files["pcd-binary_compressed"][1]
    at = raw.index(b"binary_compressed\n") + len(b"binary_compressed\n")
    csize, usize = struct.unpack_from("<II", raw, at)
    for sizes, tag in (((2**32 - 1, usize), "csize"), ((csize, 2**32 - 1), "usize"),
                       ((csize, usize * 100), "usize100")):
        add("pcd-binary_compressed", raw[:at] + struct.pack("<II", *sizes) + raw[at + 8:], tag)
    for kind in ("ply-binary", "ply-ascii", "ply-binary_big_endian"):
        raw = valid_files[kind][1]
        for count in (1_000_000, 10**9, 10**30):
            add(kind, raw.replace(b"element vertex 12", b"element vertex %d" % count),
                "vertex", count)
        add(kind, raw.replace(b"element vertex 12", b"element junk 1000000000\n"
                              b"property uchar a\nelement vertex 12"), "before")
    raw = valid_files["svm_struct"][1]
    for new in (b"1000000000 2 17 1\n", b"3 1000000000 17 1\n", b"3 2 17 1000000000\n"):
        add("svm_struct", raw.replace(b"3 2 17 1\n", new, 1), "header", 1000000000)
    for idx in (99999999, 100001, 10**30):
        add("svm_struct", raw.replace(b"3 8 1:0", b"3 8 %d:0" % idx), "index", idx)
    return cases


_MEASURE = """
import json, sys, tracemalloc
from sklearn_scenecrf.datasets import read_raw_node_features, read_svmstruct_scene
from sklearn_scenecrf.pointcloud import read_scene
readers = {"svm_struct": read_svmstruct_scene, "nodefeats": read_raw_node_features}
for kind, path in json.loads(sys.stdin.read()):
    tracemalloc.start()
    try:
        readers.get(kind, read_scene)(path)
        result = ["parsed", ""]
    except Exception as exc:
        result = [type(exc).__name__, str(exc)]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(json.dumps([kind, path] + result + [peak]), flush=True)
"""


def test_declared_counts_beyond_the_file_in_bounded_memory(valid_files, tmp_path):
    # In a subprocess, so that a crash (Open3D's binary_compressed reader segfaulted on
    # POINTS 1000000 with the data of 12 points) fails this test instead of killing
    # pytest; tracemalloc there measures each read's peak (numpy reports to it).
    cases = _declared_count_cases(valid_files, tmp_path)
    proc = subprocess.run([sys.executable, "-c", _MEASURE],
                          input=json.dumps([c[:2] for c in cases]),
                          capture_output=True, text=True, timeout=300)
    lines = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("[")]
    done = {path for _, path, *_ in lines}
    assert proc.returncode == 0, (
        f"the reader crashed (return code {proc.returncode}) on "
        f"{[p for _, p, _ in cases if p not in done][:1]}: {proc.stderr[-2000:]}")
    assert len(lines) == len(cases)
    for (_, path, exc_type, message, peak), (_, _, count) in zip(lines, cases):
        size = os.path.getsize(path)
        assert exc_type == "ValueError", (path, exc_type, message)
        assert path in message, message
        assert count is None or count in message, (count, message)  # names the count
        assert peak <= 64 * 2**20 + 20 * size, (path, f"peak {peak / 2**20:.1f} MiB")


# -- regressions found by these tests ----------------------------------------------------------
def test_regression_signalling_nan_in_binary_float32(tmp_path):
    # a flipped bit can make a float32 a signalling NaN, whose widening to float64 warned
    # "invalid value encountered in cast" (an error under -W error) before the clean error
    snan = np.array([0x7FA00000], "<u4").view("<f4")
    data = np.array([[0, 0, 0], [1, 1, 1]], "<f4")
    data[1, 1] = snan[0]
    path = tmp_path / "s.pcd"
    path.write_bytes(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                     b"WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n" + data.tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="1 of 2 points hold NaN"):
            read_scene(path)
        assert read_scene(path, remove_nonfinite=True).n_points == 1


def test_regression_binner_on_a_graph_without_edges():
    # a one-segment scene has edge-feature types but no edges: fit_transform raised
    # "edge-feature type 'associative' was not seen in fit"
    g = SceneGraph(np.ones((1, 3)), edge_features={"associative": np.zeros((0, 2)),
                                                   "non_associative": np.zeros((0, 4))})
    [b] = SceneGraphBinner(n_bins=3).fit_transform([g])
    assert b.edge_features["associative"].shape == (0, 6)
    assert b.edge_features["non_associative"].shape == (0, 12)
    full = SceneGraph(np.ones((2, 3)), [[0, 1]], {"associative": np.ones((1, 2)),
                                                  "non_associative": np.ones((1, 4))})
    with pytest.raises(ValueError, match="had no edges in the training graphs"):
        SceneGraphBinner(n_bins=3).fit([g]).transform([full])


def test_regression_fit_with_a_scene_without_edges():
    # psi reshaped the empty pairwise indicators with reshape(0, -1), which numpy refuses
    a = SceneGraph(np.eye(2), [[0, 1], [1, 0]], {"associative": np.ones((2, 1))},
                   labels=["x", "y"])
    b = SceneGraph(np.ones((1, 2)), edge_features={"associative": np.zeros((0, 1))},
                   labels=["x"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clf = ParsimoniousMRFClassifier(max_iter=5).fit([a, b])
    assert [p.shape for p in clf.predict([a, b])] == [(2,), (1,)]


def test_regression_unknown_potentials_without_edge_types():
    from sklearn_scenecrf.crf import JointFeatureMap

    with pytest.raises(ValueError, match="unknown potentials 'parsimonius'"):
        JointFeatureMap(3, 2, {}, "parsimonius")


def test_regression_qpbo_refuses_loops_that_couple_classes():
    # without sum-to-one Y[0, 0] * Y[0, 1] can be 1: QPBO solved the canonical energy,
    # which drops that term, and returned [[0, 0]] (score 0) where [[1, 1]] scores 1
    e = Energy([[-1.0, -1.0]], [[0, 0]], [[[0.0, 3.0], [0.0, 0.0]]])
    with pytest.raises(ValueError, match="self loops with off-diagonal scores"):
        get_inference("qpbo")(e, multilabel=True)
    assert get_inference("qpbo_complete")(e).labels.tolist() in ([0], [1])  # single-label: fine


def test_multilabel_mip_with_coupling_loops_is_refused_or_exact():
    e = Energy([[-1.0, -1.0]], [[0, 0]], [[[0.0, 3.0], [0.0, 0.0]]])
    try:
        res = get_inference("mip")(e, multilabel=True)
    except ValueError as exc:  # refused: for the coupling loop, not for anything else
        assert "self loops" in str(exc)
        return
    assert e.score(res.Y) == pytest.approx(1.0)  # Y = [[1, 1]]; it used to return [[0, 0]]


def test_edge_builder_on_a_scan_in_millimetres():
    # the thinning packed the voxels of a millimetre scan (~2**19 cells of the default
    # 0.02 per axis) into one int64, which overflowed: the keys no longer sorted by segment
    rng = np.random.default_rng(0)
    scene = Scene(rng.random((2000, 3)) * 1e4)  # a 10 m room in millimetres
    [seg] = SceneSegmenter(radius=50, distance_threshold=5, min_size=1).fit_transform([scene])
    graphs = NodeFeaturizer().fit_transform([seg])
    [thin] = EdgeGraphBuilder(context_range=600).fit_transform(graphs)
    [exact] = EdgeGraphBuilder(context_range=600, resolution=None).fit_transform(graphs)
    assert thin.n_edges > 1000  # points ~0.8 m apart: many pairs within 0.6 m
    # voxels of 0.02 mm hold one point each: the thinned search is the exact one
    np.testing.assert_array_equal(thin.edges, exact.edges)
    for t, f in exact.edge_features.items():
        np.testing.assert_array_equal(thin.edge_features[t], f, err_msg=t)
    # and the same scan in metres has the same edges, its distances 1000 times smaller
    [metres] = EdgeGraphBuilder(context_range=0.6, resolution=None).fit_transform(
        NodeFeaturizer().fit_transform([seg.replace(points=seg.points / 1000)]))
    np.testing.assert_array_equal(metres.edges, exact.edges)
    k = EDGE_FEATURE_NAMES["non_associative"].index("closest_distance")
    np.testing.assert_allclose(1000 * metres.edge_features["non_associative"][:, k],
                               exact.edge_features["non_associative"][:, k], rtol=1e-9)


def test_qpbo_backend_objective_bounds_the_optimum():
    e = Energy([[5.0, 3.0]], np.empty((0, 2), dtype=np.intp), np.zeros((0, 2, 2)))
    res = get_inference("qpbo")(e)
    assert res.labels.tolist() == [0]
    assert res.objective >= 5.0  # it reports 1.0, the score of the shifted energy
