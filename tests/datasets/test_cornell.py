import re
import tracemalloc

import numpy as np
import pytest

from sklearn_scenecrf.datasets import load_cornell, read_raw_node_features, read_svmstruct_scene
from sklearn_scenecrf.features import QuantileStumpBinner

SCENE = """3 2 17 1
1 7 1:1 2:0 3:1
3 8 1:0 2:1 3:1
16 9 1:1 2:1 3:0
3 16 8 9 1:1 2:0 3:1
16 3 9 8 1:0 2:1 3:1
"""


def test_reads_a_hand_made_scene(tmp_path):
    f = tmp_path / "datas_42.txt"
    f.write_text(SCENE)
    g = read_svmstruct_scene(f)
    assert g.scene_id == "42" and g.n_nodes == 3 and g.n_edges == 2
    np.testing.assert_array_equal(g.labels, [1, 3, 16])
    np.testing.assert_array_equal(g.edges, [[1, 2], [2, 1]])
    assert g.edge_features["associative"].shape == (2, 1)
    np.testing.assert_array_equal(g.edge_features["non_associative"], [[0, 1], [1, 1]])


@pytest.mark.parametrize("text, match", [
    ("", "empty"),
    ("3 2 17\n", "N E K A"),
    (SCENE.rsplit("\n", 2)[0], "truncated"),
    (SCENE.replace("1:1 2:0 3:1\n3 8", "1:x 2:0 3:1\n3 8"), "index:value"),
    (SCENE.replace("3 16 8 9", "3 16 8 99"), "unknown segment"),
    (SCENE.replace("16 9 1:1", "18 9 1:1"), "1..17"),
    (SCENE.replace("3 8 1:0", "3 7 1:0"), "repeated segment"),
])
def test_corrupted_files_give_clean_errors(tmp_path, text, match):
    f = tmp_path / "datas_1.txt"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_svmstruct_scene(f)


def test_real_home_data(cornell_dir):
    b = load_cornell(cornell_dir, "home")
    assert len(b.graphs) == 28 and len(b.folds) == 4
    assert sum(g.n_nodes for g in b.graphs) == 800
    assert sum(g.n_edges for g in b.graphs) == 6330
    assert len(b.class_names) == 17 and b.class_names[0] == "wall"
    labels = np.concatenate([g.labels for g in b.graphs])
    assert np.mean(labels == "wall") == pytest.approx(0.29375)
    assert [len(te) for _, te in b.folds] == [7, 7, 7, 7]
    assert ["tableTop", "tableLeg", "tableDrawer"] in [
        [b.class_names[c] for c in obj] for obj in b.object_parts]
    assert b.raw.data.shape == (1387, 52)


def test_our_binning_reproduces_most_shipped_bits(cornell_dir):
    b = load_cornell(cornell_dir, "home")
    key = {(s, g): r for r, (s, g) in enumerate(zip(b.raw.scene, b.raw.segment))}
    rows = [key[(int(g.scene_id), int(s))] for g in b.graphs for s in g.segment_ids]
    raw = b.raw.data[rows]
    bits = QuantileStumpBinner(10).fit(raw).transform(raw)
    shipped = np.vstack([g.node_features for g in b.graphs])
    assert np.mean(bits == shipped) > 0.95


def test_missing_directory(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_cornell(tmp_path / "nope")
    with pytest.raises(ValueError, match="neither"):
        load_cornell(tmp_path)


SIGNED = {"saturation_diff", "value_diff", "vertical_displacement", "vertical_angle_diff",
          "camera_position"}


def test_edge_feature_layout_matches_the_files(cornell_dir):
    # the named layout must fit the data: 43 thermometer blocks of 10 bits, equal on
    # both directions of an edge for the symmetric features, unequal for the signed ones
    from sklearn_scenecrf.datasets import CORNELL_EDGE_FEATURES

    b = load_cornell(cornell_dir, "home")
    same = []
    for g in b.graphs:
        F = np.hstack([g.edge_features["associative"], g.edge_features["non_associative"]])
        F = F.reshape(len(F), len(CORNELL_EDGE_FEATURES), 10)
        assert np.all(np.diff(F, axis=2) >= 0)  # bit k = value <= k-th stump
        back = {(i, j): e for e, (i, j) in enumerate(g.edges.tolist())}
        pairs = [(e, back[(j, i)]) for e, (i, j) in enumerate(g.edges.tolist()) if (j, i) in back]
        a, r = np.array(pairs).T
        same.append(np.all(F[a] == F[r], axis=2))
    same = np.concatenate(same).mean(axis=0)
    for name, share in zip(CORNELL_EDGE_FEATURES, same):
        if name in SIGNED:
            assert share < 0.2, name
        elif name not in ("coplanarity", "occupancy"):
            assert share == 1.0, name


@pytest.mark.slow
def test_paper_edge_features(cornell_dir):
    file_ = load_cornell(cornell_dir, "home")
    paper = load_cornell(cornell_dir, "home", edge_features="paper")
    g, h = file_.graphs[0], paper.graphs[0]
    full = np.hstack([g.edge_features["associative"], g.edge_features["non_associative"]])
    # E1-E2: blocks 31-35 (hue, saturation, value, coplanarity, convexity); E3-E8: 36-41
    np.testing.assert_array_equal(h.edge_features["associative"], full[:, 310:360])
    np.testing.assert_array_equal(h.edge_features["non_associative"], full[:, 360:420])
    np.testing.assert_array_equal(h.node_features, g.node_features)
    np.testing.assert_array_equal(h.edges, g.edges)
    # with the occupancy value, the 43rd block, after E3-E8
    o = load_cornell(cornell_dir, "home", edge_features="paper+occupancy").graphs[0]
    np.testing.assert_array_equal(o.edge_features["associative"], full[:, 310:360])
    np.testing.assert_array_equal(o.edge_features["non_associative"],
                                  np.hstack([full[:, 360:420], full[:, 420:430]]))


def test_paper_edge_features_needs_the_authors_layout(tmp_path):
    from sklearn_scenecrf.datasets import paper_edge_features

    f = tmp_path / "datas_42.txt"
    f.write_text(SCENE)
    with pytest.raises(ValueError, match="43 x 10"):
        paper_edge_features(read_svmstruct_scene(f))
    with pytest.raises(ValueError, match="'file', 'paper', 'paper\\+occupancy'"):
        load_cornell(tmp_path, edge_features="E1-E8")
    # a scene without edges keeps its (empty) edge types, at the paper's widths
    f.write_text("1 0 17 10\n1 7 1:1 2:0 3:1\n")
    g = paper_edge_features(read_svmstruct_scene(f))
    assert {t: v.shape for t, v in g.edge_features.items()} == {
        "associative": (0, 50), "non_associative": (0, 60)}
    g = paper_edge_features(read_svmstruct_scene(f), occupancy=True)
    assert g.edge_features["non_associative"].shape == (0, 70)


# -- no garbage from a bad file -----------------------------------------------------------
def _peak_error(call):
    """The ValueError of ``call`` and the peak memory (bytes) traced while it ran."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    try:
        with pytest.raises(ValueError) as info:
            call()
        return info.value, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("text, match", [
    # an index typo allocated 3 x 99999999 floats (2.4 GB) and returned them
    (SCENE.replace("3 8 1:0", "3 8 99999999:0"), r":3: feature index 99999999 is beyond 100000"),
    (SCENE.replace("3 8 1:0", "3 8 200000:0"), r":3: feature index 200000 is beyond 100000"),
    (SCENE.replace("3 16 8 9 1:1", "3 16 8 9 " + "9" * 30 + ":1"), r":5: feature index 9{30} is"),
    # within the bound, but 50 dense rows of 100000 floats for a 700-byte file
    ("50 0 1 0\n" + "".join(f"1 {i} 100000:1\n" for i in range(50)),
     r":2: feature index 100000 makes the 50 node rows dense.*out of proportion"),
    ("1 0 17 1000000000000\n1 7 1:1\n", r":1: A=1000000000000 associative features, beyond"),
])
def test_feature_indices_are_bounded(tmp_path, text, match):
    f = tmp_path / "datas_1.txt"
    f.write_text(text)
    exc, peak = _peak_error(lambda: read_svmstruct_scene(f))
    assert re.search(match, str(exc)), str(exc)
    assert str(f) in str(exc)
    assert peak <= 64 * 2**20 + 20 * f.stat().st_size, f"peak {peak / 2**20:.0f} MiB"


@pytest.mark.parametrize("text, match", [
    # integers beyond int64 raised OverflowError, not ValueError
    (SCENE.replace("3 8 1:0", "3 " + "1" * 31 + " 1:0"), r":3: class and segment id .* int64"),
    (SCENE.replace("3 8 1:0", "1" * 31 + " 8 1:0"), r":3: class and segment id .* int64"),
    # the header's line, not "line 1", when blank lines come first
    ("\n\n3 2 17\n", r"datas_1.txt:3: the header must be 'N E K A'"),
    ("\n0 0 17 1\n", r"datas_1.txt:2: N=0"),
    # truncated: where the lines stop
    (SCENE.rsplit("\n", 2)[0], r"found 4 data lines, the last at line 5"),
])
def test_bad_lines_are_named(tmp_path, text, match):
    f = tmp_path / "datas_1.txt"
    f.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        read_svmstruct_scene(f)
    assert str(f) in str(info.value)


def test_huge_header_counts_against_the_lines_there(tmp_path):
    # (already refused before anything was allocated; kept as a guard)
    f = tmp_path / "datas_1.txt"
    for head in ("1000000000000 0 17 1", "3 1000000000000 17 1"):
        f.write_text(SCENE.replace("3 2 17 1", head, 1))
        exc, peak = _peak_error(lambda: read_svmstruct_scene(f))
        assert "truncated file: header announces" in str(exc) and str(f) in str(exc)
        assert peak <= 64 * 2**20


def test_raw_node_feature_ids_must_fit_int64(tmp_path):
    # 1e30 as a segment id became -2**63 in the cast to int
    f = tmp_path / "home_data_nodefeats.txt"
    f.write_text("#scene\n#segment\n#label\n#height\n@DATA\n1 7 3 0.5\n1 1e30 3 0.5\n")
    with pytest.raises(ValueError, match=r"must hold integers \(int64\); data row 2") as info:
        read_raw_node_features(f)
    assert str(f) in str(info.value)
