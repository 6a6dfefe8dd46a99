"""Every way a user can hand us bad data fails with a clear error (issue 5, part 1).

One table of failure modes, grouped by kind (scene, graph, energy, file,
labels, parameter).  Each case builds the bad input, calls the public entry
point and checks both the exception type and a message fragment that names
the field (or file) and the problem.
"""

import warnings
from collections import Counter

import numpy as np
import pytest

from sklearn_scenecrf import (
    EdgeGraphBuilder,
    Energy,
    NodeFeaturizer,
    ParsimoniousMRFClassifier,
    Scene,
    SceneGraph,
    SceneGraphBinner,
    SceneGraphStacker,
    SceneSegmenter,
    attribute_scores,
    fold_average,
    get_inference,
    labelling_scores,
    load_cornell,
    make_scene_graphs,
    make_scene_pipeline,
)
from sklearn_scenecrf.crf import JointFeatureMap, class_pair_mask
from sklearn_scenecrf.datasets import (
    read_fold_file,
    read_label_map,
    read_object_map,
    read_raw_node_features,
    read_svmstruct_scene,
)
from sklearn_scenecrf.features import QuantileStumpBinner
from sklearn_scenecrf.graphs import check_graphs
from sklearn_scenecrf.inference import condition, icm, mplp, solve_qpbo, solve_qpbo_complete
from sklearn_scenecrf.metrics import get_scorer
from sklearn_scenecrf.pointcloud import (
    check_scenes,
    class_colors,
    read_scene,
    write_labelled_scene,
    write_scene,
)

R = np.random.default_rng(0)
P5 = R.random((5, 3))
CAM = np.eye(4)[None]
IMG = np.zeros((1, 4, 6, 3))


def _o3d():
    import open3d

    return open3d


def scene(**kw):
    return Scene(kw.pop("points", P5.copy()), **kw)  # a copy: some cases write into it


def graph(**kw):
    args = dict(node_features=np.eye(3), edges=[[0, 1], [1, 2]],
                edge_features={"associative": np.ones((2, 2))}, labels=["a", "b", "a"])
    args.update(kw)
    return SceneGraph(**args)


def energy(**kw):
    args = dict(unary=np.zeros((3, 2)), edges=[[0, 1]], pairwise=np.zeros((1, 2, 2)))
    args.update(kw)
    return Energy(**args)


def _changed(g, field, value):
    getattr(g, field)[0, -1] = value
    return g


def mutated(field, value):
    s = scene(name="s")
    getattr(s, field)[0] = value
    return s


# -- helpers for file cases: each gets tmp_path and returns the call to make --------
def write(tmp, name, data):
    p = tmp / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


def pcd_ascii(rows, n=3, fields="x y z", extra=""):
    k = len(fields.split())
    return (f"VERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * k)}\n"
            f"TYPE {' '.join(['F'] * k)}\nCOUNT {' '.join(['1'] * k)}\n{extra}WIDTH {n}\n"
            f"HEIGHT 1\nPOINTS {n}\nDATA ascii\n" + rows)


def ply_ascii(rows, n=3, props="x y z"):
    head = "".join(f"property float {p}\n" for p in props.split())
    return f"ply\nformat ascii 1.0\nelement vertex {n}\n{head}end_header\n" + rows


def written(tmp, ext, binary=True, cut=0):
    p = write_scene(Scene(R.random((20, 3)), segments=np.arange(20)), tmp / f"w.{ext}",
                    binary=binary)
    if cut:
        p.write_bytes(p.read_bytes()[:-cut])
    return p


SVM = """3 2 17 1
1 7 1:1 2:0 3:1
3 8 1:0 2:1 3:1
16 9 1:1 2:1 3:0
3 16 8 9 1:1 2:0 3:1
16 3 9 8 1:0 2:1 3:1
"""


def svm(tmp, text):
    return read_svmstruct_scene(write(tmp, "datas_1.txt", text))


def cornell_dir(tmp, labelmap="1 1\n2 2\n", labels="top\nleg\n", objectmap="1 2\n",
                train="datas_1.txt\n", test="datas_2.txt\n"):
    (tmp / "home").mkdir()
    (tmp / "meta").mkdir()
    text = "2 2 2 1\n1 7 1:1 2:0\n2 8 1:0 2:1\n1 2 7 8 1:1 2:0\n2 1 8 7 1:1 2:1\n"
    for f in ("datas_1.txt", "datas_2.txt"):
        write(tmp / "home", f, text)
    write(tmp / "home", "fold1_train.txt", train)
    write(tmp / "home", "fold1_test.txt", test)
    write(tmp / "meta", "labels.txt", labels)
    write(tmp / "meta", "home_labelmap.txt", labelmap)
    write(tmp / "meta", "home_objectmap.txt", objectmap)
    return load_cornell(tmp, "home")


def raw_feats(tmp, body, head="#scene\n#segment\n#label\n#f1\n@DATA\n"):
    return read_raw_node_features(write(tmp, "home_data_nodefeats.txt", head + body))


def garbage_pcd_open3d_vs_ours(tmp):
    """Open3D returns an empty cloud (with a printed warning) for a broken file."""
    import open3d as o3d

    p = write(tmp, "g.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
              b"COUNT 1 1 1\nWIDTH 9\nHEIGHT 1\nPOINTS 9\nDATA binary\n\x00\x01")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        assert len(o3d.io.read_point_cloud(str(p)).points) == 0  # silently empty
    return read_scene(p)


_GS = make_scene_graphs(4, random_state=0)


def fitted_binner():
    return SceneGraphBinner(n_bins=2).fit([graph()])


def node_only():
    return ParsimoniousMRFClassifier(potentials="node_only", max_iter=3).fit(_GS)


# kind, id, call (taking tmp_path), exception type, message fragment (regex)
CASES = [
    # -- scenes ---------------------------------------------------------------------
    ("scene", "points None", lambda t: Scene(None), ValueError, "points is required"),
    ("scene", "points empty", lambda t: Scene(np.empty((0, 3))), ValueError, "points is empty"),
    ("scene", "points (n, 2)", lambda t: Scene(np.zeros((4, 2))), ValueError,
     r"points must have shape \(n, 3\)"),
    ("scene", "points 1-D", lambda t: Scene(np.zeros(3)), ValueError, "points must have shape"),
    ("scene", "points strings", lambda t: Scene([["1", "2", "3"]]), TypeError,
     "points must be a numeric array"),
    ("scene", "points bool", lambda t: Scene(np.ones((2, 3), bool)), TypeError,
     "points must be a numeric array, got dtype bool"),
    ("scene", "points complex", lambda t: Scene(np.ones((2, 3)) * 1j), TypeError,
     "points must be a numeric array"),
    ("scene", "points ragged", lambda t: Scene([[0, 0, 0], [1, 1]]), TypeError,
     "points must be a numeric array"),
    ("scene", "points NaN", lambda t: Scene([[0, 0, 0], [np.nan, 0, 0]]), ValueError,
     "points holds NaN or inf in 1 rows.*drop_nonfinite"),
    ("scene", "points inf", lambda t: Scene([[0, 0, np.inf]]), ValueError,
     "points holds NaN or inf"),
    ("scene", "colors rows", lambda t: scene(colors=np.zeros((4, 3))), ValueError,
     "colors has 4 rows but the scene has 5 points"),
    ("scene", "colors 0-255", lambda t: scene(colors=np.full((5, 3), 200.0)), ValueError,
     "colors must lie in \\[0, 1\\]; divide 0-255"),
    ("scene", "colors negative", lambda t: scene(colors=np.full((5, 3), -1.0)), ValueError,
     "colors must lie in"),
    ("scene", "colors NaN", lambda t: scene(colors=np.full((5, 3), np.nan)), ValueError,
     "colors holds NaN or inf in 5 rows"),
    ("scene", "normals shape", lambda t: scene(normals=np.zeros((5, 2))), ValueError,
     "normals must have shape"),
    ("scene", "normals inf", lambda t: scene(normals=np.full((5, 3), np.inf)), ValueError,
     "normals holds NaN or inf"),
    ("scene", "camera_index fractional", lambda t: scene(camera_index=np.full(5, 0.5)),
     ValueError, "camera_index must hold integers"),
    ("scene", "camera_index strings", lambda t: scene(camera_index=["a"] * 5), TypeError,
     "camera_index must be an integer array"),
    ("scene", "camera_index < -1", lambda t: scene(camera_index=np.full(5, -2)), ValueError,
     "camera_index must lie in"),
    ("scene", "camera_index beyond cameras", lambda t: scene(camera_index=np.full(5, 1),
                                                             cameras=CAM),
     ValueError, r"camera_index must lie in -1\.\.0"),
    ("scene", "camera_index beyond images", lambda t: scene(camera_index=np.full(5, 3),
                                                            images=IMG),
     ValueError, r"camera_index must lie in -1\.\.0"),
    ("scene", "cameras shape", lambda t: scene(cameras=np.zeros((1, 3, 3))), ValueError,
     "cameras must have shape"),
    ("scene", "cameras NaN", lambda t: scene(cameras=CAM * np.nan), ValueError,
     "cameras holds NaN or inf"),
    ("scene", "intrinsics shape", lambda t: scene(intrinsics=np.eye(4)), ValueError,
     r"intrinsics must have shape \(3, 3\)"),
    ("scene", "intrinsics strings", lambda t: scene(intrinsics=[["a"] * 3] * 3), TypeError,
     "intrinsics must be a numeric array"),
    ("scene", "intrinsics NaN", lambda t: scene(intrinsics=np.eye(3) * np.nan), ValueError,
     "intrinsics holds NaN or inf"),
    ("scene", "images 3-D", lambda t: scene(images=np.zeros((4, 6, 3))), ValueError,
     "images must have shape"),
    ("scene", "images int16", lambda t: scene(images=np.zeros((1, 4, 6, 3), np.int16)),
     TypeError, "images must be floats in \\[0, 1\\] or uint8"),
    ("scene", "images range", lambda t: scene(images=IMG + 2), ValueError,
     "images must lie in"),
    ("scene", "images NaN", lambda t: scene(images=IMG * np.nan), ValueError,
     "images holds NaN or inf"),
    ("scene", "images vs cameras", lambda t: scene(images=np.zeros((2, 4, 6, 3)), cameras=CAM),
     ValueError, "2 images for 1 cameras"),
    ("scene", "pixels without images", lambda t: scene(pixels=np.zeros((5, 2), int)),
     ValueError, "pixels need camera_index and images"),
    ("scene", "pixels outside image", lambda t: scene(
        pixels=np.tile([6, 0], (5, 1)), camera_index=np.zeros(5, int), images=IMG),
     ValueError, r"pixels \(u, v\) must lie inside the 6x4 images"),
    ("scene", "pixels shape", lambda t: scene(pixels=np.zeros((5, 3), int),
                                              camera_index=np.zeros(5, int), images=IMG),
     ValueError, "pixels must have shape"),
    ("scene", "segments < -1", lambda t: scene(segments=np.full(5, -3)), ValueError,
     "segments must be >= -1"),
    ("scene", "segments length", lambda t: scene(segments=np.zeros(4, int)), ValueError,
     r"segments must have shape \(5,\)"),
    ("scene", "labels 2-D", lambda t: scene(labels=np.zeros((5, 2), int)), ValueError,
     r"labels must have shape \(5,\)"),
    ("scene", "labels length", lambda t: scene(labels=["a"] * 4), ValueError,
     r"labels must have shape \(5,\)"),
    ("scene", "labels fractional", lambda t: scene(labels=np.full(5, 0.5)), ValueError,
     "labels must be ints or strings"),
    ("scene", "labels NaN", lambda t: scene(labels=np.full(5, np.nan)), ValueError,
     "labels must be ints or strings"),
    ("scene", "labels bool", lambda t: scene(labels=np.ones(5, bool)), TypeError,
     "labels must be ints or strings, got dtype bool"),
    ("scene", "name int", lambda t: scene(name=3), TypeError, "name must be a str"),
    ("scene", "metadata list", lambda t: scene(metadata=[1]), TypeError,
     "metadata must be a dict"),
    ("scene", "NaN written in place, validate", lambda t: mutated("points", np.nan).validate(),
     ValueError, "points holds NaN or inf"),
    ("scene", "NaN written in place, check_scenes",
     lambda t: check_scenes([scene(), mutated("points", np.inf)]), ValueError,
     r"X\[1\] \(scene 's'\): points holds NaN or inf"),
    ("scene", "NaN written in place, NodeFeaturizer",
     lambda t: NodeFeaturizer().fit([mutated("points", np.nan)]), ValueError,
     r"X\[0\] \(scene 's'\): points holds NaN"),
    ("scene", "check_scenes single Scene", lambda t: check_scenes(scene()), TypeError,
     "got a single Scene"),
    ("scene", "check_scenes empty", lambda t: check_scenes([]), ValueError, "X is empty"),
    ("scene", "check_scenes non-Scene", lambda t: check_scenes([scene(), np.zeros(3)]),
     TypeError, r"X\[1\] is a ndarray, not a Scene"),
    ("scene", "check_scenes array", lambda t: check_scenes(np.zeros(3)), TypeError,
     "X must be a list of Scene"),
    ("scene", "drop_nonfinite all NaN", lambda t: Scene.drop_nonfinite(np.full((2, 3), np.nan)),
     ValueError, "all 2 points hold NaN or inf"),
    ("scene", "drop_nonfinite no points", lambda t: Scene.drop_nonfinite(np.empty((0, 3))),
     ValueError, "points is empty"),
    ("scene", "drop_nonfinite lengths", lambda t: Scene.drop_nonfinite(P5, colors=np.zeros((2, 3))),
     ValueError, r"colors has shape \(2, 3\) but points has 5 rows"),
    ("scene", "drop_nonfinite unknown field", lambda t: Scene.drop_nonfinite(P5, colours=P5),
     TypeError, "unknown Scene fields \\['colours'\\]"),
    ("scene", "subset mask length", lambda t: scene().subset(np.ones(3, bool)), ValueError,
     r"mask must have shape \(5,\)"),
    ("scene", "Open3D cloud empty", lambda t: Scene.from_open3d(_o3d().geometry.PointCloud()),
     ValueError, "the Open3D cloud has no points"),
    ("scene", "Open3D tensor cloud empty", lambda t: Scene.from_open3d(
        _o3d().t.geometry.PointCloud()), ValueError, "the Open3D cloud has no points"),
    ("scene", "Open3D cloud NaN", lambda t: Scene.from_open3d(_o3d().geometry.PointCloud(
        _o3d().utility.Vector3dVector(np.array([[np.nan, 0, 0], [0, 0, 0]])))),
     ValueError, "points holds NaN or inf in 1 rows"),
    ("scene", "from_open3d not a cloud", lambda t: Scene.from_open3d(P5), TypeError,
     "expected an open3d PointCloud, got ndarray"),
    ("scene", "to_open3d colours rows", lambda t: scene().to_open3d(colors=np.zeros((2, 3))),
     ValueError, "colors has 2 rows but the scene has 5 points"),
    ("scene", "segmenter: 1 point", lambda t: SceneSegmenter().fit([Scene(np.zeros((1, 3)))]),
     ValueError, "X\\[0\\] has 1 points; segmenting needs at least 3"),
    ("scene", "featurizer: no segments", lambda t: NodeFeaturizer().fit_transform([scene()]),
     ValueError, "has no segments; run SceneSegmenter first"),
    ("scene", "edge builder: scenes not graphs", lambda t: EdgeGraphBuilder().fit([scene()]),
     TypeError, r"X\[0\] is a Scene, expected SceneGraph"),
    ("scene", "edge builder: no segment geometry", lambda t: EdgeGraphBuilder().fit_transform(_GS),
     ValueError, "lacks the segment geometry"),

    # -- scene graphs -----------------------------------------------------------------
    ("graph", "node_features empty", lambda t: graph(node_features=np.empty((0, 3))), ValueError,
     "no nodes"),
    ("graph", "node_features 1-D", lambda t: graph(node_features=np.ones(3)), ValueError,
     "node_features must be 2-D"),
    ("graph", "node_features NaN", lambda t: graph(node_features=np.eye(3) * np.nan), ValueError,
     r"node_features contains NaN or infinite values \(first at row 0"),
    ("graph", "node_features strings", lambda t: graph(node_features=[["a"] * 3] * 3), TypeError,
     "node_features must be a numeric array"),
    ("graph", "node_features bool", lambda t: graph(node_features=np.eye(3, dtype=bool)),
     TypeError, "node_features must be a numeric array, got dtype bool"),
    ("graph", "edges out of range", lambda t: graph(edges=[[0, 5], [1, 2]]), ValueError,
     r"edges refer to node 5, outside 0\.\.2"),
    ("graph", "edges negative", lambda t: graph(edges=[[0, -1], [1, 2]]), ValueError,
     "edges refer to node -1"),
    ("graph", "edges (n, 3)", lambda t: graph(edges=[[0, 1, 2]]), ValueError,
     r"edges must have shape \(n_edges, 2\)"),
    ("graph", "edges fractional", lambda t: graph(edges=[[0.5, 1], [1, 2]]), TypeError,
     "edges must hold integer node indices"),
    ("graph", "edges NaN", lambda t: graph(edges=[[np.nan, 1], [1, 2]]), TypeError,
     "edges must hold integer node indices"),
    ("graph", "edges strings", lambda t: graph(edges=[["a", "b"], ["b", "c"]]), TypeError,
     "edges must hold integer node indices, got dtype"),
    ("graph", "edges ragged", lambda t: graph(edges=[[0, 1], [1]]), TypeError,
     "edges must be an \\(n_edges, 2\\) integer array"),
    ("graph", "self loop", lambda t: graph(edges=[[0, 1], [2, 2]]), ValueError,
     r"edges hold 1 self loops \(first: edge 1 = \(2, 2\)\)"),
    ("graph", "edge_features list", lambda t: graph(edge_features=[np.ones((2, 2))]), TypeError,
     "edge_features must be a dict"),
    ("graph", "edge_features int key", lambda t: graph(edge_features={1: np.ones((2, 2))}),
     TypeError, "edge_features keys must be str"),
    ("graph", "edge_features rows", lambda t: graph(edge_features={"associative": np.ones((3, 2))}),
     ValueError, r"edge_features\['associative'\] has 3 rows, expected 2 \(one per edge\)"),
    ("graph", "edge_features NaN", lambda t: graph(
        edge_features={"associative": np.array([[np.inf, 0], [0, 0]])}),
     ValueError, r"edge_features\['associative'\] contains NaN or infinite"),
    ("graph", "edge_features 1-D", lambda t: graph(edge_features={"associative": np.ones(2)}),
     ValueError, r"edge_features\['associative'\] must be 2-D"),
    ("graph", "edge_features strings", lambda t: graph(
        edge_features={"associative": [["a", "b"]] * 2}),
     TypeError, r"edge_features\['associative'\] must be a numeric array"),
    ("graph", "labels length", lambda t: graph(labels=["a", "b"]), ValueError,
     r"labels has shape \(2,\), expected \(3,\)"),
    ("graph", "attributes not 0/1", lambda t: graph(attributes=np.full((3, 2), 2)), ValueError,
     "attributes must be a 0/1 indicator matrix"),
    ("graph", "attributes rows", lambda t: graph(attributes=np.ones((2, 2))), ValueError,
     "attributes has 2 rows, expected 3"),
    ("graph", "segment_ids length", lambda t: graph(segment_ids=[1, 2]), ValueError,
     r"segment_ids has shape \(2,\)"),
    ("graph", "scene_id int", lambda t: graph(scene_id=3), TypeError, "scene_id must be a str"),
    ("graph", "metadata list", lambda t: graph(metadata=[]), TypeError, "metadata must be a dict"),
    ("graph", "NaN written in place, check_graphs", lambda t: check_graphs(
        [graph(), _changed(graph(scene_id="g"), "node_features", np.nan)]),
     ValueError, r"X\[1\] \(scene 'g'\): node_features contains NaN"),
    ("graph", "self loop written in place, classifier", lambda t: node_only().predict(
        [_changed(SceneGraph(np.ones((2, 6)), [[0, 1]]), "edges", 0)]),
     ValueError, r"X\[0\] \(scene None\): edges hold 1 self loops"),
    ("graph", "check_graphs single", lambda t: check_graphs(graph()), TypeError,
     "got a single SceneGraph"),
    ("graph", "check_graphs empty", lambda t: check_graphs([]), ValueError, "X is empty"),
    ("graph", "check_graphs dict", lambda t: check_graphs({"a": graph()}), TypeError,
     "X must be a list of SceneGraph, got dict"),
    ("graph", "check_graphs non-graph", lambda t: check_graphs([graph(), np.eye(3)]), TypeError,
     r"X\[1\] is a ndarray, expected SceneGraph"),
    ("graph", "check_graphs widths", lambda t: check_graphs([graph(), SceneGraph(np.ones((2, 5)))]),
     ValueError, r"different node feature sizes \[3, 5\]"),
    ("graph", "binner fit empty", lambda t: SceneGraphBinner().fit([]), ValueError, "X is empty"),
    ("graph", "binner fit edge widths", lambda t: SceneGraphBinner().fit(
        [graph(), graph(edge_features={"associative": np.ones((2, 3))})]),
     ValueError, r"edge_features\['associative'\] has different widths \[2, 3\]"),
    ("graph", "binner transform node width", lambda t: fitted_binner().transform(
        [SceneGraph(np.ones((2, 4)))]),
     ValueError, r"X\[0\]\.node_features has 4 columns, the binner was fitted on 3"),
    ("graph", "binner transform edge width", lambda t: fitted_binner().transform(
        [graph(edge_features={"associative": np.ones((2, 5))})]),
     ValueError, r"X\[0\]\.edge_features\['associative'\] has 5 columns.*fitted on 2"),
    ("graph", "binner transform unseen type", lambda t: fitted_binner().transform(
        [graph(edge_features={"other": np.ones((2, 2))})]),
     ValueError, r"X\[0\]: edge-feature type 'other' was not seen in fit"),
    ("graph", "classifier: node width", lambda t: node_only().predict([SceneGraph(np.ones((2, 4)))]),
     ValueError, r"X\[0\] has 4 node features, the classifier was fitted with 6"),
    ("graph", "classifier: edges without features", lambda t: ParsimoniousMRFClassifier(
        max_iter=2).fit([SceneGraph(np.eye(2), [[0, 1]], labels=["a", "b"])]),
     ValueError, r"X\[0\] has edges but no edge features"),

    # -- energies (what inference receives) --------------------------------------------
    ("energy", "unary 1-D", lambda t: energy(unary=np.zeros(3)), ValueError,
     r"unary must have shape \(n_nodes, n_classes\)"),
    ("energy", "pairwise shape", lambda t: energy(pairwise=np.zeros((1, 3, 3))), ValueError,
     r"pairwise must have shape \(1, 2, 2\)"),
    ("energy", "unary NaN", lambda t: energy(unary=np.full((3, 2), np.nan)), ValueError,
     "unary holds NaN or inf"),
    ("energy", "pairwise inf", lambda t: energy(pairwise=np.full((1, 2, 2), np.inf)), ValueError,
     "pairwise holds NaN or inf"),
    ("energy", "unary strings", lambda t: energy(unary=[["a", "b"]] * 3), TypeError,
     "unary must be a numeric array"),
    ("energy", "edges fractional", lambda t: energy(edges=[[0.5, 1]]), TypeError,
     "edges must hold integer node indices"),
    ("energy", "edges shape", lambda t: energy(edges=[[0, 1, 2]]), ValueError,
     r"edges must have shape \(n_edges, 2\)"),
    ("energy", "edges out of range", lambda t: energy(edges=[[0, 3]]), ValueError,
     r"edges refer to nodes outside 0\.\.2"),
    ("energy", "score: labels length", lambda t: energy().score([0, 1]), ValueError,
     r"labels must have shape \(3,\)"),
    ("energy", "score: class beyond K", lambda t: energy().score([0, 1, 2]), ValueError,
     r"labels must lie in -1\.\.1"),
    ("energy", "score: Y shape", lambda t: energy().score(np.zeros((3, 3))), ValueError,
     r"Y must have shape \(3, 2\)"),
    ("energy", "object_parts beyond K", lambda t: class_pair_mask("object_associative", 3, [[0, 3]]),
     ValueError, r"object_parts\[0\] = \[0, 3\] holds classes outside 0\.\.2"),
    ("energy", "object_parts negative", lambda t: class_pair_mask("object_associative", 3, [[-1, 0]]),
     ValueError, r"object_parts\[0\].*outside 0\.\.2"),
    ("energy", "object_parts names", lambda t: class_pair_mask("object_associative", 3, [["a"]]),
     TypeError, r"object_parts\[0\] must be a list of class indices"),
    ("energy", "condition: class beyond K", lambda t: condition(energy(), [0, 2, -1]), ValueError,
     "fixed_labels contains a class >= n_classes"),
    ("energy", "icm: class beyond K", lambda t: icm(energy(), [0, 5, 0]), ValueError,
     r"labels must lie in -1\.\.1"),

    # -- files ---------------------------------------------------------------------------
    ("file", "pcd missing", lambda t: read_scene(t / "nope.pcd"), FileNotFoundError,
     "no such point-cloud file: .*nope.pcd"),
    ("file", "pcd is a directory", lambda t: read_scene((t / "d.pcd").mkdir() or t / "d.pcd"),
     ValueError, "d.pcd: is not a file"),
    ("file", "wrong extension", lambda t: read_scene(write(t, "s.obj", "v 0 0 0\n")), ValueError,
     r"unsupported point-cloud extension '\.obj'; supported: \.pcd, \.ply, \.xyz"),
    ("file", "pcd empty", lambda t: read_scene(write(t, "e.pcd", b"")), ValueError,
     "e.pcd: the file is empty"),
    ("file", "ply whitespace only", lambda t: read_scene(write(t, "e.ply", " \n\n")), ValueError,
     "e.ply: the file is empty"),
    ("file", "pcd garbage bytes", lambda t: read_scene(write(t, "g.pcd", R.bytes(300))),
     ValueError, "g.pcd: bad PCD header"),
    ("file", "ply garbage bytes", lambda t: read_scene(write(t, "g.ply", R.bytes(300))),
     ValueError, "g.ply: bad PLY header"),
    ("file", "pcd garbage Open3D reads as empty", garbage_pcd_open3d_vs_ours, ValueError,
     "g.pcd: truncated: the header declares 9 points"),
    ("file", "pcd binary truncated", lambda t: read_scene(written(t, "pcd", cut=7)), ValueError,
     "w.pcd: truncated: the header declares 20 points"),
    ("file", "ply binary truncated", lambda t: read_scene(written(t, "ply", cut=7)), ValueError,
     "w.ply: truncated: the header declares 20 points"),
    ("file", "pcd ascii truncated", lambda t: read_scene(write(t, "a.pcd", pcd_ascii("0 0 0\n"))),
     ValueError, "truncated: the header declares 3 points.*the data holds 6 bytes in 1 lines"),
    ("file", "ply ascii truncated", lambda t: read_scene(write(t, "a.ply", ply_ascii("0 0 0\n"))),
     ValueError, "a.ply: truncated"),
    ("file", "pcd ascii extra rows", lambda t: read_scene(write(t, "a.pcd", pcd_ascii(
        "0 0 0\n" * 4))), ValueError, "more data rows than the 3 points"),
    ("file", "pcd 0 points", lambda t: read_scene(write(t, "z.pcd", pcd_ascii("", n=0))),
     ValueError, "z.pcd: the PCD file holds 0 points"),
    ("file", "ply 0 points", lambda t: read_scene(write(t, "z.ply", ply_ascii("", n=0))),
     ValueError, "z.ply: the PLY file holds 0 points"),
    ("file", "pcd NaN points", lambda t: read_scene(write(t, "n.pcd", pcd_ascii(
        "0 0 0\nnan 0 0\n1 1 1\n"))),
     ValueError, "n.pcd: 1 of 3 points hold NaN or inf.*remove_nonfinite=True"),
    ("file", "ply all NaN, dropped", lambda t: read_scene(write(t, "n.ply", ply_ascii(
        "nan 0 0\n0 inf 0\nnan nan nan\n")), remove_nonfinite=True),
     ValueError, "n.ply: all 3 points hold NaN or inf"),
    ("file", "pcd non-numeric", lambda t: read_scene(write(t, "x.pcd", pcd_ascii(
        "0 0 0\n1 x 1\n2 2 2\n"))), ValueError, "x.pcd: bad ASCII data"),
    ("file", "pcd row width", lambda t: read_scene(write(t, "x.pcd", pcd_ascii(
        "0 0\n1 1\n2 2\n"))), ValueError, "x.pcd: bad ASCII data"),
    ("file", "ply no z", lambda t: read_scene(write(t, "x.ply", ply_ascii("0 0\n", 1, "x y"))),
     ValueError, "x.ply: no z field"),
    ("file", "ply header never ends", lambda t: read_scene(write(
        t, "h.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n")),
     ValueError, "h.ply: bad PLY header: it never ends"),
    ("file", "ply unknown type", lambda t: read_scene(write(
        t, "h.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n")),
     ValueError, "h.ply: bad PLY header: unexpected line 'property quad x'"),
    ("file", "pcd FIELDS vs SIZE", lambda t: read_scene(write(t, "h.pcd", pcd_ascii(
        "0 0 0\n", 1, extra="SIZE 4 4\n"))), ValueError, "3 FIELDS but 2 SIZE"),
    ("file", "pcd DATA kind", lambda t: read_scene(write(t, "h.pcd", pcd_ascii(
        "0 0 0\n", 1).replace("DATA ascii", "DATA zip"))),
     ValueError, "h.pcd: bad PCD header: DATA 'zip'"),
    ("file", "pcd label codes beyond classes", lambda t: read_scene(write(
        t, "l.pcd", "# scenecrf_classes a b\n" + pcd_ascii("0 0 0 5\n", 1, "x y z labels"))),
     ValueError, r"l.pcd: label codes must lie in -1\.\.1"),
    ("file", "ply colours beyond [0, 1]", lambda t: read_scene(write(t, "c.ply", ply_ascii(
        "0 0 0 2 2 2\n", 1, "x y z red green blue"))),
     ValueError, "c.ply: colors must lie in"),
    ("file", "write_scene: NaN written in place", lambda t: write_scene(
        mutated("points", np.nan), t / "o.ply"), ValueError, "points holds NaN or inf"),
    ("file", "write_scene: wrong extension", lambda t: write_scene(scene(), t / "o.obj"),
     ValueError, "unsupported point-cloud extension"),
    ("file", "write_scene: not a Scene", lambda t: write_scene(P5, t / "o.ply"), TypeError,
     "scene must be a Scene"),
    ("file", "read_scene: path None", lambda t: read_scene(None), TypeError,
     "path must be a str or path-like"),
    ("file", "svm_struct missing", lambda t: read_svmstruct_scene(t / "datas_9.txt"),
     FileNotFoundError, "no such svm_struct scene file"),
    ("file", "svm_struct empty", lambda t: svm(t, ""), ValueError, "datas_1.txt: empty file"),
    ("file", "svm_struct binary", lambda t: svm(t, b"\x00\x01\xff" * 20), ValueError,
     "datas_1.txt: not a text file"),
    ("file", "svm_struct not UTF-8", lambda t: svm(t, b"3 2 17 1\n\xff\xfe\n"), ValueError,
     "datas_1.txt: not UTF-8 text"),
    ("file", "svm_struct header 3 ints", lambda t: svm(t, "3 2 17\n"), ValueError,
     "datas_1.txt:1: the header must be 'N E K A' \\(four integers\\)"),
    ("file", "svm_struct header text", lambda t: svm(t, "a b c d\n"), ValueError,
     "datas_1.txt:1: the header must be 'N E K A'"),
    ("file", "svm_struct N=0", lambda t: svm(t, "0 0 17 1\n"), ValueError,
     "N=0: the scene has no nodes"),
    ("file", "svm_struct E<0", lambda t: svm(t, SVM.replace("3 2 17 1", "3 -2 17 1")),
     ValueError, "need E >= 0, K >= 1 and A >= 0, got E=-2"),
    ("file", "svm_struct truncated", lambda t: svm(t, SVM.rsplit("\n", 2)[0]), ValueError,
     "truncated file: header announces 3 nodes and 2 edges .*found 4 data lines, the last"),
    ("file", "svm_struct extra lines", lambda t: svm(t, SVM + "1 2 3\n"), ValueError,
     "datas_1.txt:7: more data lines than the 3 nodes and 2 edges"),
    ("file", "svm_struct non-numeric feature", lambda t: svm(t, SVM.replace("1:1 2:0 3:1\n3 8",
                                                                             "1:x 2:0 3:1\n3 8")),
     ValueError, "datas_1.txt:2: features must be 'index:value' pairs"),
    ("file", "svm_struct NaN feature", lambda t: svm(t, SVM.replace("2:1 3:1\n16 9", "2:nan 3:1\n16 9")),
     ValueError, "datas_1.txt:3: feature values hold NaN or inf"),
    ("file", "svm_struct repeated index", lambda t: svm(t, SVM.replace("1:0 2:1 3:1\n16", "1:0 1:1 3:1\n16")),
     ValueError, "datas_1.txt:3: repeated feature index"),
    ("file", "svm_struct index 0", lambda t: svm(t, SVM.replace("1 7 1:1", "1 7 0:1")), ValueError,
     "datas_1.txt:2: feature indices start at 1"),
    ("file", "svm_struct class beyond K", lambda t: svm(t, SVM.replace("16 9 1:1", "18 9 1:1")),
     ValueError, r"datas_1.txt:4: node class 18 outside 1\.\.17"),
    ("file", "svm_struct unknown segment", lambda t: svm(t, SVM.replace("3 16 8 9", "3 16 8 99")),
     ValueError, "datas_1.txt:5: edge names unknown segment 99"),
    ("file", "svm_struct repeated segment", lambda t: svm(t, SVM.replace("3 8 1:0", "3 7 1:0")),
     ValueError, "repeated segment ids"),
    ("file", "svm_struct self loop", lambda t: svm(t, SVM.replace("3 16 8 9", "3 3 8 8")),
     ValueError, "datas_1.txt:5: edge joins segment 8 to itself"),
    ("file", "svm_struct edge classes", lambda t: svm(t, SVM.replace("3 16 8 9", "3 1 8 9")),
     ValueError, r"datas_1.txt:5: edge classes \(3, 1\) differ from the classes \(3, 16\)"),
    ("file", "svm_struct A too large", lambda t: svm(t, SVM.replace("3 2 17 1", "3 2 17 5")),
     ValueError, "A=5 associative features but edges have 3"),
    ("file", "svm_struct class names", lambda t: read_svmstruct_scene(
        write(t, "datas_1.txt", SVM), class_names=["a", "b"]),
     ValueError, "K=17 but 2 class names given"),
    ("file", "fold file empty", lambda t: read_fold_file(write(t, "fold1_test.txt", "\n")),
     ValueError, "fold1_test.txt: empty fold file"),
    ("file", "fold file repeated", lambda t: read_fold_file(write(t, "f.txt", "a.txt\na.txt\n")),
     ValueError, r"f.txt: repeated scene files \['a.txt'\]"),
    ("file", "fold file two names a line", lambda t: read_fold_file(write(t, "f.txt", "a b\n")),
     ValueError, "f.txt:1: one scene file name a line"),
    ("file", "fold names unknown scene", lambda t: cornell_dir(t, test="datas_7.txt\n"),
     ValueError, "fold 1 names scene file datas_7.txt that is not in"),
    ("file", "fold train/test overlap", lambda t: cornell_dir(t, test="datas_1.txt\n"),
     ValueError, r"fold 1: scene files \['datas_1.txt'\] are in both fold1_train.txt"),
    ("file", "label map non-integer", lambda t: read_label_map(write(t, "m.txt", "1 a\n")),
     ValueError, "m.txt:1: a label map must hold integers"),
    ("file", "label map 3 ints", lambda t: read_label_map(write(t, "m.txt", "1 2 3\n")),
     ValueError, "m.txt:1: every label-map line needs 'raw_label class'"),
    ("file", "label map raw twice", lambda t: read_label_map(write(t, "m.txt", "1 1\n1 2\n")),
     ValueError, "m.txt:2: raw label 1 is mapped twice"),
    ("file", "label map class 0", lambda t: read_label_map(write(t, "m.txt", "1 0\n")),
     ValueError, "m.txt:1: raw labels and classes start at 1"),
    ("file", "label map beyond labels.txt", lambda t: cornell_dir(t, labelmap="1 1\n5 2\n"),
     ValueError, r"home_labelmap.txt: raw labels \[5\] are beyond the 2 lines"),
    ("file", "label map class gap", lambda t: cornell_dir(t, labelmap="1 1\n2 3\n"),
     ValueError, "home_labelmap.txt: class 2 has no raw label"),
    ("file", "object map beyond classes", lambda t: cornell_dir(t, objectmap="1 2 3\n"),
     ValueError, r"home_objectmap.txt: classes \[3\] are beyond the 2 classes"),
    ("file", "object map non-integer", lambda t: read_object_map(write(t, "o.txt", "1 x\n")),
     ValueError, "o.txt:1: an object map must hold integers"),
    ("file", "object map class 0", lambda t: read_object_map(write(t, "o.txt", "0 1\n")),
     ValueError, "o.txt:1: object-map classes start at 1"),
    ("file", "raw features no @DATA", lambda t: raw_feats(t, "", head="#a\n#b\n"), ValueError,
     "no @DATA section with rows"),
    ("file", "raw features row length", lambda t: raw_feats(t, "1 2 3\n"), ValueError,
     "home_data_nodefeats.txt:6: 3 values, header names 4 columns"),
    ("file", "raw features NaN", lambda t: raw_feats(t, "1 2 3 nan\n"), ValueError,
     "home_data_nodefeats.txt:6: NaN or inf value"),
    ("file", "raw features non-numeric", lambda t: raw_feats(t, "1 2 3 x\n"), ValueError,
     "home_data_nodefeats.txt:6: non-numeric value"),
    ("file", "raw features fractional ids", lambda t: raw_feats(t, "1 2.5 3 0\n"), ValueError,
     "segment and label columns must hold integers"),
    ("file", "raw features too few columns", lambda t: raw_feats(t, "1 2\n", head="#s\n#g\n@DATA\n"),
     ValueError, "the header names 2 columns"),
    ("file", "Cornell directory missing", lambda t: load_cornell(t / "nope"), ValueError,
     "data directory .*nope does not exist"),
    ("file", "Cornell directory empty", lambda t: load_cornell(t), ValueError,
     "holds neither home/datas_\\*.txt nor home_data_nodefeats.txt"),

    # -- labels (targets and metric inputs) ------------------------------------------------
    ("labels", "scores: scene counts", lambda t: labelling_scores([[1]], [[1], [2]]), ValueError,
     "y_true has 1 scenes but y_pred has 2"),
    ("labels", "scores: scene shapes", lambda t: labelling_scores([[1, 2]], [[1]]), ValueError,
     r"scene 0: y_true has shape \(2,\), y_pred \(1,\)"),
    ("labels", "scores: flat shapes", lambda t: labelling_scores(np.array([1, 2]), np.array([1])),
     ValueError, r"y_true has shape \(2,\), y_pred \(1,\)"),
    ("labels", "scores: no scenes", lambda t: labelling_scores([], []), ValueError,
     "no scenes to score"),
    ("labels", "scores: no segments", lambda t: labelling_scores([[]], [[]]), ValueError,
     "no segments to score"),
    ("labels", "scores: strings vs numbers", lambda t: labelling_scores([["wall"]], [[3]]),
     TypeError, "y_true holds string labels but y_pred holds number labels"),
    ("labels", "scores: NaN", lambda t: labelling_scores([[1.0]], [[np.nan]]), ValueError,
     "y_pred holds NaN labels"),
    ("labels", "scores: 2-D", lambda t: labelling_scores([np.ones((2, 2))], [np.ones((2, 2))]),
     ValueError, "must hold one label per segment.*attribute_scores"),
    ("labels", "scores: unknown macro class", lambda t: labelling_scores(
        [["a", "b"]], [["a", "a"]], labels=["a", "c"]),
     ValueError, r"labels names classes that are not in y_true: \['c'\]"),
    ("labels", "scores: repeated macro class", lambda t: labelling_scores(
        [["a", "b"]], [["a", "a"]], labels=["a", "a"]),
     ValueError, "labels holds repeated classes"),
    ("labels", "attributes: shapes", lambda t: attribute_scores([np.ones((2, 2))], [np.ones((2, 3))]),
     ValueError, r"Y_true has shape \(2, 2\), Y_pred \(2, 3\)"),
    ("labels", "attributes: not 0/1", lambda t: attribute_scores([np.ones((2, 2))],
                                                                  [np.full((2, 2), 3)]),
     ValueError, r"Y_pred\[0\] must be a 0/1 matrix"),
    ("labels", "attributes: empty", lambda t: attribute_scores([], []), ValueError,
     "Y_true is empty"),
    ("labels", "fold_average: empty", lambda t: fold_average([]), ValueError,
     "per_fold is empty"),
    ("labels", "fold_average: keys", lambda t: fold_average([{"a": 1.0}, {"b": 1.0}]),
     ValueError, r"per_fold\[1\] has keys \['b'\]"),
    ("labels", "classifier: y scenes", lambda t: ParsimoniousMRFClassifier().fit(
        _GS, [g.labels for g in _GS[:2]]),
     ValueError, "X has 4 graphs but y has 2 label arrays"),
    ("labels", "classifier: y per scene", lambda t: ParsimoniousMRFClassifier().fit(
        _GS, [g.labels[:-1] for g in _GS]),
     ValueError, r"y\[0\] has shape \(3,\)"),
    ("labels", "classifier: one class", lambda t: ParsimoniousMRFClassifier().fit(
        [g.with_labels(np.full(g.n_nodes, "a")) for g in _GS]),
     ValueError, "need at least two classes"),
    ("labels", "classifier: no labels", lambda t: ParsimoniousMRFClassifier().fit(
        [SceneGraph(np.ones((2, 3)))]),
     ValueError, "carry no labels; pass y"),
    ("labels", "labelled scene: class not listed", lambda t: write_labelled_scene(
        scene(), t / "l.ply", ["a"] * 5, classes=["b"]),
     ValueError, r"labels \['a'\] are not in classes"),
    ("labels", "labelled scene: length", lambda t: write_labelled_scene(
        scene(), t / "l.ply", ["a"] * 3),
     ValueError, r"labels must have shape \(5,\)"),
    ("labels", "labelled scene: none", lambda t: write_labelled_scene(scene(), t / "l.ply"),
     ValueError, "the scene has no labels: pass labels_per_point"),

    # -- parameters ------------------------------------------------------------------------
    ("parameter", "QuantileStumpBinner n_bins=0", lambda t: QuantileStumpBinner(0).fit(np.ones((3, 1))),
     ValueError, "'n_bins' parameter"),
    ("parameter", "SceneGraphBinner n_bins str", lambda t: SceneGraphBinner(n_bins="a").fit([graph()]),
     TypeError, "'n_bins' parameter"),
    ("parameter", "make_scene_graphs n_scenes=0", lambda t: make_scene_graphs(0), ValueError,
     "n_scenes must be >= 1"),
    ("parameter", "make_scene_graphs n_scenes float", lambda t: make_scene_graphs(1.5), TypeError,
     "n_scenes must be an int"),
    ("parameter", "make_scene_graphs objects_per_scene", lambda t: make_scene_graphs(
        2, objects_per_scene=(3, 1)), ValueError, "objects_per_scene must be \\(lo, hi\\)"),
    ("parameter", "make_scene_graphs noise", lambda t: make_scene_graphs(2, noise=-1), ValueError,
     "noise must be a finite number >= 0"),
    ("parameter", "mplp check_every=0", lambda t: mplp(energy(), check_every=0), ValueError,
     "check_every must be an int >= 1"),
    ("parameter", "mplp max_iter=-1", lambda t: mplp(energy(), max_iter=-1), ValueError,
     "max_iter must be an int >= 0"),
    ("parameter", "solve_qpbo scale=0", lambda t: solve_qpbo(energy(), scale=0), ValueError,
     "scale must be positive"),
    ("parameter", "solve_qpbo_complete max_enumeration=0", lambda t: solve_qpbo_complete(
        energy(), max_enumeration=0), ValueError, "max_enumeration must be an int >= 1"),
    ("parameter", "get_inference unknown", lambda t: get_inference("foo"), ValueError,
     "unknown inference method 'foo'"),
    ("parameter", "get_inference type", lambda t: get_inference(3), TypeError,
     "inference must be a name or a callable"),
    ("parameter", "classifier C<0", lambda t: ParsimoniousMRFClassifier(C=-1).fit(_GS), ValueError,
     "'C' parameter"),
    ("parameter", "classifier potentials", lambda t: ParsimoniousMRFClassifier(
        potentials="foo").fit(_GS), ValueError, "'potentials' parameter|unknown potentials"),
    ("parameter", "SceneSegmenter radius<0", lambda t: SceneSegmenter(radius=-1).fit([scene()]),
     ValueError, "'radius' parameter"),
    ("parameter", "NodeFeaturizer hog_cell_size=1", lambda t: NodeFeaturizer(
        hog_cell_size=1).fit([scene()]), ValueError, "'hog_cell_size' parameter"),
    ("parameter", "EdgeGraphBuilder context_range<0", lambda t: EdgeGraphBuilder(
        context_range=-1).fit(_GS), ValueError, "'context_range' parameter"),
    ("parameter", "read_scene remove_nonfinite str", lambda t: read_scene(
        t / "s.pcd", remove_nonfinite="yes"), TypeError, "remove_nonfinite must be True or False"),
    ("parameter", "read_scene name int", lambda t: read_scene(t / "s.pcd", name=3), TypeError,
     "name must be a str or None"),
    ("parameter", "write_scene binary str", lambda t: write_scene(scene(), t / "s.pcd",
                                                                  binary="no"),
     TypeError, "binary must be True or False"),
    ("parameter", "get_scorer unknown", lambda t: get_scorer("f1"), ValueError,
     "unknown scorer 'f1'"),
    ("parameter", "load_cornell kind path", lambda t: load_cornell(t, kind="../x"), ValueError,
     "kind must be a name"),
    ("parameter", "class_pair_mask kind", lambda t: class_pair_mask("foo", 3), ValueError,
     "unknown class-pair set 'foo'"),
    ("parameter", "JointFeatureMap potentials", lambda t: JointFeatureMap(3, 2, {}, "foo"),
     ValueError, "unknown potentials 'foo'"),
    ("parameter", "class_colors negative", lambda t: class_colors(-1), ValueError,
     "the number of classes must be >= 0"),
    # n_jobs=0 means nothing to joblib: refused at fit, as scikit-learn does
    ("parameter", "SceneSegmenter n_jobs=0", lambda t: SceneSegmenter(n_jobs=0).fit([scene()]),
     ValueError, "'n_jobs' parameter"),
    ("parameter", "NodeFeaturizer n_jobs=0", lambda t: NodeFeaturizer(n_jobs=0).fit([scene()]),
     ValueError, "'n_jobs' parameter"),
    ("parameter", "EdgeGraphBuilder n_jobs=0", lambda t: EdgeGraphBuilder(n_jobs=0).fit(_GS),
     ValueError, "'n_jobs' parameter"),
    ("parameter", "SceneGraphStacker n_jobs=0", lambda t: SceneGraphStacker(n_jobs=0).fit(_GS),
     ValueError, "'n_jobs' parameter"),
    ("parameter", "classifier n_jobs=0", lambda t: ParsimoniousMRFClassifier(n_jobs=0).fit(_GS),
     ValueError, "'n_jobs' parameter"),
    ("parameter", "make_scene_pipeline n_jobs=0", lambda t: make_scene_pipeline(n_jobs=0).fit(
        [scene()]), ValueError, "'n_jobs' parameter"),
]

KINDS = ("scene", "graph", "energy", "file", "labels", "parameter")


@pytest.mark.parametrize("kind, case, call, exc, match", CASES,
                         ids=[f"{c[0]}: {c[1]}" for c in CASES])
def test_failure_mode_raises_a_clear_error(tmp_path, kind, case, call, exc, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the cutting plane's max_iter warning
        with pytest.raises(exc, match=match):
            call(tmp_path)


def test_the_table_covers_every_kind():
    counts = Counter(c[0] for c in CASES)
    assert set(counts) == set(KINDS)
    assert all(counts[k] >= 10 for k in KINDS), counts
    assert len({(c[0], c[1]) for c in CASES}) == len(CASES)  # ids are unique


# -- the explicit NaN option, and what it must not do ------------------------------------
def test_drop_nonfinite_drops_rows_of_every_per_point_field():
    pts = np.array([[0.0, 0, 0], [np.nan, 0, 0], [1, 1, 1], [2, 2, 2]])
    colors = np.array([[0.1] * 3, [0.2] * 3, [np.inf] * 3, [0.4] * 3])
    s = Scene.drop_nonfinite(pts, colors=colors, segments=[0, 1, 2, 3],
                             labels=["a", "b", "c", "d"],
                             metadata={"distance": np.arange(4.0),
                                       "extra_fields": {"i": np.arange(4)}, "kind": "x"})
    assert s.n_points == 2 and s.metadata["n_removed_nonfinite"] == 2
    np.testing.assert_array_equal(s.points, [[0, 0, 0], [2, 2, 2]])
    np.testing.assert_array_equal(s.colors, [[0.1] * 3, [0.4] * 3])
    assert s.segments.tolist() == [0, 3] and s.labels.tolist() == ["a", "d"]
    assert s.metadata["distance"].tolist() == [0, 3]
    assert s.metadata["extra_fields"]["i"].tolist() == [0, 3] and s.metadata["kind"] == "x"


def test_drop_nonfinite_keeps_a_finite_scene_whole_and_still_checks_the_capture():
    s = Scene.drop_nonfinite(P5, name="ok")
    assert s.n_points == 5 and s.metadata["n_removed_nonfinite"] == 0 and s.name == "ok"
    with pytest.raises(ValueError, match="cameras holds NaN or inf"):
        Scene.drop_nonfinite(P5, cameras=CAM * np.nan)


def test_from_open3d_drops_nonfinite_points_on_request():
    o3d = _o3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
        np.array([[np.nan, 0, 0], [0, 0, 0], [1, 1, 1]])))
    cloud.colors = o3d.utility.Vector3dVector(np.full((3, 3), 0.5))
    s = Scene.from_open3d(cloud, remove_nonfinite=True)
    assert s.n_points == 2 and s.metadata["n_removed_nonfinite"] == 1
    assert s.colors.shape == (2, 3)


def test_subset_cuts_per_point_metadata():
    s = scene(metadata={"distance": np.arange(5.0), "extra_fields": {"i": np.arange(5)}})
    t = s.subset(np.array([True, False, True, False, False]))
    assert t.metadata["distance"].tolist() == [0, 2]
    assert t.metadata["extra_fields"]["i"].tolist() == [0, 2]
    assert s.metadata["distance"].shape == (5,)  # the original is left alone
    assert s.subset(np.array([4, 1])).points.tolist() == [P5[4].tolist(), P5[1].tolist()]


def test_valid_inputs_still_pass():
    # the stricter checks refuse nothing the package itself produces or documents
    Scene(P5, colors=np.zeros((5, 3)), camera_index=[0, 0, -1, 0, 0], images=IMG,
          pixels=[[5, 3], [0, 0], [99, 99], [1, 1], [2, 2]], cameras=CAM,
          intrinsics=np.eye(3), labels=[1.0, 2.0, -1.0, 0.0, 3.0], name="n")
    Scene(P5, labels=np.array(["a", None, "b", "c", "d"], dtype=object))
    graph(edges=np.array([[0, 1], [1, 0]], dtype=np.uint8),
          edge_features={"associative": np.ones((2, 0))})
    graph(edges=[[0, 1], [0, 1]])  # repeated edges are allowed (each adds its score)
    SceneGraph(np.eye(2), edges=np.array([[0.0, 1.0]]))  # whole floats are indices
    assert energy(edges=[[0, 0]]).canonical().edges.shape == (0, 2)  # Energy keeps loops
    assert labelling_scores([[1, 2]], [[1, -1]])["coverage"] == 0.5
    assert attribute_scores([[1, 0], [0, 1]], [[1, 1], [0, 1]])["recall"] == 1.0
