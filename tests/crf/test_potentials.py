import numpy as np
import pytest

from sklearn_scenecrf import SceneGraph
from sklearn_scenecrf.crf import JointFeatureMap, class_pair_mask


def random_graph(rng, n=5, d=3, sizes=None):
    sizes = {"associative": 2, "non_associative": 3} if sizes is None else sizes
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    keep = rng.random(len(i)) < 0.6
    edges = np.column_stack([i[keep], j[keep]])
    feats = {t: rng.normal(size=(len(edges), s)) for t, s in sizes.items()}
    return SceneGraph(rng.normal(size=(n, d)), edges, feats)


def test_class_pair_sets():
    assert class_pair_mask("associative", 3).sum() == 3
    assert class_pair_mask("non_associative", 3).sum() == 9
    m = class_pair_mask("object_associative", 4, [[0, 2]])
    assert m[0, 2] and m[2, 0] and m[1, 1] and not m[0, 1]
    assert m.sum() == 6
    with pytest.raises(ValueError, match="unknown class-pair set"):
        class_pair_mask("bogus", 3)


@pytest.mark.parametrize("potentials", ["parsimonious", "associative", "non_associative",
                                        "node_only", {"non_associative": "associative"}])
def test_score_is_linear_in_joint_features(rng, potentials):
    K = 3
    g = random_graph(rng)
    jfm = JointFeatureMap(K, 3, {"associative": 2, "non_associative": 3}, potentials, [[0, 1]])
    prep = jfm.prepare(g)
    w = rng.normal(size=jfm.size)
    energy = jfm.energy(prep, w)
    for _ in range(10):
        y = rng.integers(0, K, g.n_nodes)
        Y = np.eye(K)[y]
        assert np.isclose(w @ jfm.psi(prep, Y), energy.score(y))
        assert np.isclose(energy.canonical().score(y), energy.score(y))


def test_parameter_counts_follow_the_class_pair_sets():
    K, sizes = 4, {"associative": 2, "non_associative": 3}
    par = JointFeatureMap(K, 5, sizes, "parsimonious", [[0, 1, 2]])
    # node (K x (5+1)), object pairs (4 + 6) x (2+1), all pairs 16 x (3+1)
    assert par.size == K * 6 + 10 * 3 + 16 * 4
    assoc = JointFeatureMap(K, 5, sizes, "associative")
    assert assoc.size == K * 6 + K * 6
    nona = JointFeatureMap(K, 5, sizes, "non_associative")
    assert nona.size == K * 6 + 16 * 6
    assert JointFeatureMap(K, 5, sizes, "node_only").size == K * 6


def test_hand_made_joint_features():
    # two nodes, one directed edge 0 -> 1 with feature 2.0
    g = SceneGraph(np.array([[1.0], [3.0]]), [[0, 1]], {"non_associative": [[2.0]]})
    jfm = JointFeatureMap(2, 1, {"non_associative": 1}, "non_associative")
    prep = jfm.prepare(g)
    psi = jfm.psi(prep, np.eye(2)[[1, 0]])
    node = psi[:4].reshape(2, 2)
    np.testing.assert_allclose(node, [[3.0, 1.0], [1.0, 1.0]])  # class 0 <- node 1
    pair = psi[4:].reshape(4, 2)
    # only pair (l=1, k=0), index 2, is on: feature 2 and the constant 1
    np.testing.assert_allclose(pair, [[0, 0], [0, 0], [2, 1], [0, 0]])


def test_fractional_Z_on_reversed_edges(rng):
    g = SceneGraph(np.ones((2, 1)), [[1, 0]], {"non_associative": [[1.0]]})
    jfm = JointFeatureMap(2, 1, {"non_associative": 1}, "non_associative")
    prep = jfm.prepare(g)
    Z = np.array([[[0.0, 0.7], [0.3, 0.0]]])  # canonical edge (0, 1)
    psi = jfm.psi(prep, np.full((2, 2), 0.5), Z)
    pair = psi[4:].reshape(4, 2)[:, 0]
    # the directed edge 1 -> 0 sees Z transposed
    np.testing.assert_allclose(pair, [0.0, 0.3, 0.7, 0.0])


@pytest.mark.parametrize("potentials", ["parsimonious", "non_associative"])
def test_sparse_psi_equals_the_dense_products(rng, potentials):
    # psi sums Z_e F_e over the nonzero pairwise indicators only; the dense
    # reference is directed_Z's full (n_edges, K, K) array.  Repeated and
    # reversed edges, fractional Y and a mostly zero Z.
    K, n = 4, 7
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    keep = rng.random(len(i)) < 0.5
    edges = np.vstack([np.column_stack([i[keep], j[keep]]), [[0, 1]]])
    feats = {"associative": rng.normal(size=(len(edges), 2)),
             "non_associative": rng.normal(size=(len(edges), 3))}
    g = SceneGraph(rng.normal(size=(n, 3)), edges, feats)
    jfm = JointFeatureMap(K, 3, {"associative": 2, "non_associative": 3}, potentials,
                          object_parts=[[0, 1]])
    prep = jfm.prepare(g)
    Y = rng.choice([0.0, 0.5, 1.0], p=[0.7, 0.15, 0.15], size=(n, K))
    for Z in (None, rng.choice([0.0, 0.5, 1.0], p=[0.9, 0.05, 0.05],
                               size=(len(prep["canon"]), K, K))):
        Zd = jfm.directed_Z(prep, Y, Z).reshape(len(edges), K * K)
        ref = [(Y.T @ prep["X"]).ravel()]
        ref += [(Zd[:, b.mask.ravel()].T @ F).ravel() for b, F in zip(jfm.blocks, prep["F"])]
        np.testing.assert_allclose(jfm.psi(prep, Y, Z), np.concatenate(ref), atol=1e-12)


def test_canonical_energy_equals_canonicalising_the_directed_one(rng):
    K, n = 3, 6
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    keep = rng.random(len(i)) < 0.5
    one_way = np.column_stack([i[keep], j[keep]])
    # pairs at most once each way (index merge) and a pair given twice (fallback)
    for edges in (one_way, np.vstack([one_way, one_way[:1]])):
        g = SceneGraph(rng.normal(size=(n, 2)), edges,
                       {"associative": rng.normal(size=(len(edges), 2)),
                        "non_associative": rng.normal(size=(len(edges), 3))})
        jfm = JointFeatureMap(K, 2, {"associative": 2, "non_associative": 3},
                              object_parts=[[0, 1]])
        prep = jfm.prepare(g)
        w = rng.normal(size=jfm.size)
        extra = rng.normal(size=(n, K))
        ref = jfm.energy(prep, w, unary_extra=extra).canonical()
        got = jfm.energy(prep, w, unary_extra=extra, canonical=True)
        np.testing.assert_array_equal(got.edges, ref.edges)
        np.testing.assert_allclose(got.unary, ref.unary)
        np.testing.assert_allclose(got.pairwise, ref.pairwise, atol=1e-12)
    assert prep["merge"] is None  # the repeated pair took the fallback


def test_unknown_potentials():
    with pytest.raises(ValueError, match="unknown potentials"):
        JointFeatureMap(2, 1, {"a": 1}, "bogus")
    with pytest.raises(ValueError, match="do not have"):
        JointFeatureMap(2, 1, {"a": 1}, {"b": "associative"})
