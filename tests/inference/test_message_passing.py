import itertools

import numpy as np
import pytest

from sklearn_scenecrf import Energy
from sklearn_scenecrf.inference import solve_mip
from sklearn_scenecrf.inference._message_passing import (
    _best_triangles,
    _first_fit,
    _triangles,
    edge_matchings,
    mplp,
    mplp_triplets,
    prune_labels,
)


def random_energy(rng, n=5, K=3, density=0.8, scale=2.0):
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    keep = rng.random(len(i)) < density
    edges = np.column_stack([i[keep], j[keep]])
    return Energy(rng.normal(size=(n, K)), edges, scale * rng.normal(size=(len(edges), K, K)))


def all_scores(e):
    n, K = e.unary.shape
    labs = np.array(list(itertools.product(range(K), repeat=n)))
    return labs, np.array([e.score(y) for y in labs])


def assert_pruning_keeps_the_better_labellings(e, res, labs, scores):
    # prune against a mediocre labelling: every labelling at least as good
    # must survive, on its nodes and on its edges
    value = np.quantile(scores, 0.9)
    node, pair = prune_labels(res, value)
    good = labs[scores >= value]
    assert node[np.arange(e.n_nodes), good].all()
    i, j = e.edges[:, 0], e.edges[:, 1]
    assert pair[np.arange(len(i)), good[:, i], good[:, j]].all()


def test_matchings_cover_every_edge_once_and_share_no_node(rng):
    e = random_energy(rng, n=12, density=0.6).canonical()
    groups = edge_matchings(e.edges, e.n_nodes)
    allidx = np.concatenate(groups)
    assert np.array_equal(np.sort(allidx), np.arange(len(e.edges)))
    for g in groups:
        nodes = e.edges[g].ravel()
        assert len(np.unique(nodes)) == len(nodes)



def test_matchings_of_a_complete_graph_need_few_colours():
    # K_8 needs 7 colours (its degree); first fit may need a few more, never 2 * 7 - 1
    i, j = np.nonzero(np.triu(np.ones((8, 8)), 1))
    groups = edge_matchings(np.column_stack([i, j]), 8)
    assert 7 <= len(groups) <= 9


def test_first_fit_colours_rows_that_share_no_entry(rng):
    rows = np.argsort(rng.random((200, 30)), axis=1)[:, :3]  # three distinct entries a row
    groups = _first_fit(rows)
    assert np.array_equal(np.sort(np.concatenate(groups)), np.arange(len(rows)))
    for g in groups:
        assert len(np.unique(rows[g])) == rows[g].size


def test_matchings_refuse_edges_outside_the_nodes():
    with pytest.raises(ValueError, match="index nodes"):
        edge_matchings([[0, 3]], 3)


@pytest.mark.parametrize("seed", range(5))
def test_triangle_choice_is_the_exact_top_of_the_guaranteed_decreases(seed):
    rng = np.random.default_rng(seed)
    n, K = 9, 4
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    edges = np.column_stack([i, j])
    tri = _triangles(edges, n)
    P = rng.normal(size=(len(edges), K, K))
    ab, bc, ac = tri.T
    joint = P[ab][:, :, :, None] + P[bc][:, None, :, :] + P[ac][:, :, None, :]
    mx = P.reshape(len(P), -1).max(axis=1)
    gain = mx[ab] + mx[bc] + mx[ac] - joint.reshape(len(tri), -1).max(axis=1)
    candidate = rng.random(len(tri)) < 0.7
    for n_add in (1, 5, 40, 200):
        got = _best_triangles(P, tri, candidate, n_add)
        want = np.flatnonzero(candidate & (gain > 1e-12))
        want = want[np.argsort(-gain[want], kind="stable")][:n_add]
        assert np.allclose(np.sort(gain[got]), np.sort(gain[want]))
        assert candidate[got].all()

@pytest.mark.parametrize("seed", range(10))
def test_bound_is_above_the_optimum_and_pruning_keeps_every_better_labelling(seed):
    rng = np.random.default_rng(seed)
    e = random_energy(rng).canonical()
    labs, scores = all_scores(e)
    opt = scores.max()
    for n_iter in (1, 5, 50):
        res = mplp(e, max_iter=n_iter, tol=0)
        assert res.bound >= opt - 1e-9
    assert_pruning_keeps_the_better_labellings(e, res, labs, scores)


def test_pruning_removes_most_of_a_weakly_coupled_problem(rng):
    e = random_energy(rng, n=6, K=4, scale=0.3).canonical()
    opt = all_scores(e)[1].max()
    node, pair = prune_labels(mplp(e), opt)
    assert node.mean() < 0.5 and pair.mean() < 0.25


def test_bound_is_tight_on_a_tree(rng):
    # the local polytope is exact on trees, and MPLP reaches it there
    n, K = 6, 3
    edges = np.array([[0, 1], [1, 2], [1, 3], [3, 4], [4, 5]])
    e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))
    opt = all_scores(e)[1].max()
    assert np.isclose(mplp(e, max_iter=200, tol=0).bound, opt, atol=1e-6)


def test_triangles_of_a_complete_graph():
    e = random_energy(np.random.default_rng(0), n=6, density=1.0).canonical()
    tri = _triangles(e.edges, 6)
    assert len(tri) == 20
    got = {tuple(int(v) for v in sorted(set(e.edges[t].ravel()))) for t in tri}
    assert got == set(itertools.combinations(range(6), 3))
    # (ab, bc, ac) with a < b < c
    a, b, c = e.edges[tri[:, 0], 0], e.edges[tri[:, 0], 1], e.edges[tri[:, 1], 1]
    assert np.array_equal(e.edges[tri[:, 1], 0], b)
    assert np.array_equal(e.edges[tri[:, 2]], np.c_[a, c])


def test_triangle_clusters_close_the_gap_of_a_frustrated_cycle():
    # three nodes that all want to differ from each other with two classes:
    # the local polytope allows 3 (halves everywhere), the best labelling 2
    differ = np.array([[0.0, 1.0], [1.0, 0.0]])
    e = Energy(np.zeros((3, 2)), [[0, 1], [1, 2], [0, 2]], np.stack([differ] * 3))
    assert np.isclose(mplp(e, max_iter=200).bound, 3.0)
    res = mplp_triplets(e)
    assert np.isclose(res.bound, 2.0) and res.n_triplets == 1


@pytest.mark.parametrize("seed", range(10))
def test_triplet_bound_is_valid_tighter_and_prunes_safely(seed):
    rng = np.random.default_rng(200 + seed)
    e = random_energy(rng, n=6, K=3, density=0.9, scale=3.0).canonical()
    labs, scores = all_scores(e)
    opt = scores.max()
    edge = mplp(e, max_iter=300)
    res = mplp_triplets(e, result=edge)
    assert opt - 1e-9 <= res.bound <= edge.bound + 1e-9
    assert_pruning_keeps_the_better_labellings(e, res, labs, scores)


def frustrated_complete_graph(rng, n):
    """Two classes on a complete graph where every pair wants to differ, plus noise."""
    differ = np.array([[0.0, 1.0], [1.0, 0.0]])
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    P = differ + 0.3 * rng.normal(size=(len(i), 2, 2))
    return Energy(0.3 * rng.normal(size=(n, 2)), np.column_stack([i, j]), P).canonical()


@pytest.mark.parametrize("seed", range(4))
def test_triplet_decoding_raises_the_target_and_returns_the_best_labelling(seed):
    e = frustrated_complete_graph(np.random.default_rng(300 + seed), 5)
    labs, scores = all_scores(e)
    best = labs[np.argmax(scores)]
    seen = []

    def decode(labels):  # an oracle that knows the optimum
        seen.append(labels.copy())
        return best

    edge = mplp(e, max_iter=300)
    low = np.quantile(scores, 0.5)
    res = mplp_triplets(e, result=edge, target=low, decode=decode)
    plain = mplp_triplets(e, result=edge, target=low)
    assert seen and np.array_equal(res.labels, best)
    # with the optimum as the target the rounds stop no later
    assert res.n_triplets <= plain.n_triplets and scores.max() - 1e-9 <= res.bound
    assert_pruning_keeps_the_better_labellings(e, res, labs, scores)


@pytest.mark.parametrize("seed", range(4))
def test_triplet_stop_ends_the_rounds_with_a_valid_result(seed):
    # a stop after the first round gives that round's result (one round's
    # clusters), still a valid bound that prunes safely
    e = frustrated_complete_graph(np.random.default_rng(400 + seed), 6)
    labs, scores = all_scores(e)
    edge = mplp(e, max_iter=300)
    calls = []

    def stop(r):
        calls.append(r.n_triplets)
        return True

    res = mplp_triplets(e, result=edge, n_add=2, stop=stop)
    one = mplp_triplets(e, result=edge, n_add=2, max_rounds=1)
    full = mplp_triplets(e, result=edge, n_add=2)
    assert calls == [res.n_triplets] == [one.n_triplets]
    assert np.isclose(res.bound, one.bound) and full.n_triplets > res.n_triplets
    assert scores.max() - 1e-9 <= res.bound
    assert_pruning_keeps_the_better_labellings(e, res, labs, scores)


def test_triplets_tighten_random_frustrated_problems_on_average():
    # strong random couplings on complete graphs: a loose local polytope
    gaps = []
    for seed in range(6):
        e = random_energy(np.random.default_rng(300 + seed), n=6, K=3, density=1.0,
                          scale=3.0).canonical()
        opt = all_scores(e)[1].max()
        gaps.append((mplp(e, max_iter=300).bound - opt, mplp_triplets(e).bound - opt))
    edge_gap, tri_gap = np.array(gaps).sum(axis=0)
    assert edge_gap > 1e-3 and tri_gap < 0.5 * edge_gap


@pytest.mark.parametrize("kw", [{"n_add": 0}, {"sweeps": 1.5}, {"max_rounds": True},
                                {"min_progress": 1.0}, {"min_progress": -0.1},
                                {"min_progress": float("nan")}])
def test_triplet_parameters_are_checked(kw):
    e = random_energy(np.random.default_rng(0)).canonical()
    with pytest.raises(ValueError, match=next(iter(kw))):
        mplp_triplets(e, **kw)


def test_no_triangles_leaves_the_result_as_it_is(rng):
    n, K = 6, 3
    edges = np.array([[0, 1], [1, 2], [1, 3], [3, 4], [4, 5]])
    e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))
    r = mplp(e)
    assert mplp_triplets(e, result=r) is r


@pytest.mark.parametrize("seed", range(8))
def test_pruned_mip_is_the_full_mip(seed):
    rng = np.random.default_rng(100 + seed)
    e = random_energy(rng, n=6, K=4, scale=3.0)
    full = solve_mip(e, prune=False)
    pruned = solve_mip(e)
    assert np.isclose(pruned.objective, full.objective, atol=1e-9)
    assert np.isclose(pruned.objective, all_scores(e.canonical())[1].max(), atol=1e-9)
    assert pruned.optimal
    assert pruned.info["bound"] >= pruned.objective - 1e-9


def test_an_energy_without_edges_is_solved_by_its_unary_terms():
    e = Energy(np.array([[1.0, 0.0], [0.0, 0.5]]), np.zeros((0, 2), int), np.zeros((0, 2, 2)))
    res = mplp(e)
    assert res.bound == 1.5 and res.labels.tolist() == [0, 1]
    node, pair = prune_labels(res, 1.5)
    assert node.tolist() == [[True, False], [False, True]] and pair.shape == (0, 2, 2)


def test_mplp_deadline_stops_early_with_a_valid_bound():
    import time

    rng = np.random.default_rng(0)
    n, K = 30, 5
    edges = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.2])
    e = Energy(rng.normal(size=(n, K)), edges, 2 * rng.normal(size=(len(edges), K, K)))
    full = mplp(e, max_iter=200, tol=0)
    cut = mplp(e, max_iter=200, tol=0, deadline=time.perf_counter())  # already past
    assert cut.n_iter == 5 < full.n_iter  # stopped at the first check
    assert cut.bound >= full.bound - 1e-9  # looser, still a bound


# ------------------------------------- the fast complete backends: "mplp" and "expansion"


@pytest.mark.parametrize("name", ["mplp", "expansion"])
@pytest.mark.parametrize("seed", range(12))
def test_fast_backends_label_every_node_at_a_local_optimum(seed, name):
    from sklearn_scenecrf import get_inference
    from sklearn_scenecrf.inference import icm

    rng = np.random.default_rng(seed)
    e = random_energy(rng, n=int(rng.integers(1, 6)), K=int(rng.integers(1, 4)))
    labs, scores = all_scores(e)
    res = get_inference(name)(e)
    n, K = e.unary.shape
    assert res.labels.shape == (n,) and np.all((res.labels >= 0) & (res.labels < K))
    assert np.array_equal(res.Y, e.as_indicator(res.labels))
    assert res.objective == pytest.approx(e.score(res.labels))
    assert res.objective <= scores.max() + 1e-9
    if res.optimal:
        assert res.objective == pytest.approx(scores.max(), abs=1e-9)
    # no single segment can change class for the better (ICM's fixed point)
    for i in range(n):
        for k in range(K):
            alt = res.labels.copy()
            alt[i] = k
            assert e.score(alt) <= res.objective + 1e-9
    if name == "mplp":
        assert res.info["bound"] >= scores.max() - 1e-9
        # at least as good as MPLP's own argmax
        assert res.objective >= e.score(mplp(e, max_iter=3, tol=0).labels) - 1e-9
    else:
        # at least as good as ICM from the unary argmax, where it starts
        assert res.objective >= e.score(icm(e, np.full(n, -1))) - 1e-9
        assert res.optimal == (len(e.canonical().edges) == 0)


def test_mplp_backend_is_exact_and_certified_where_the_bound_is_tight(rng):
    from sklearn_scenecrf import get_inference

    # no edges: the unary argmax, optimal by the bound
    e = Energy(rng.normal(size=(4, 3)), np.zeros((0, 2)), np.zeros((0, 3, 3)))
    res = get_inference("mplp")(e)
    assert np.array_equal(res.labels, np.argmax(e.unary, axis=1)) and res.optimal
    # a tree: with enough sweeps the bound meets the score, which certifies it
    from sklearn_scenecrf.inference._registry import _mplp_icm

    edges = np.array([[0, 1], [1, 2], [1, 3], [3, 4], [4, 5]])
    e = Energy(rng.normal(size=(6, 3)), edges, rng.normal(size=(len(edges), 3, 3)))
    res = _mplp_icm(e, sweeps=200)
    assert res.optimal and res.info["n_iter"] == 200
    assert res.objective == pytest.approx(all_scores(e)[1].max())
    fast = get_inference("mplp")(e)  # three sweeps: certified only if the bound says so
    assert fast.optimal == (fast.info["bound"] <= fast.objective + 1e-9)

