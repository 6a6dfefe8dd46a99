"""Tests of the roof-duality (QPBO) backend against brute force."""

import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from sklearn_scenecrf.crf import Energy, InferenceResult
from sklearn_scenecrf.inference import _qpbo as qpbo
from sklearn_scenecrf.inference import condition, icm, solve_qpbo, solve_qpbo_complete

# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def random_energy(rng, n, K, kind="mixed", integer=False, n_edges=None):
    """Random energy with random (possibly reversed / repeated) edges.

    kind: "submodular" (P >= 0, i.e. -score submodular), "nonsubmodular"
    (P <= 0, strongly frustrated) or "mixed".
    """
    if n_edges is None:
        n_edges = int(rng.integers(0, n * (n - 1) // 2 + 2)) if n > 1 else 0
    edges = rng.integers(0, n, size=(n_edges, 2)) if n > 1 else np.zeros((0, 2))
    if n > 1:
        # Self loops are legal for Energy but uninteresting here.
        loops = edges[:, 0] == edges[:, 1]
        edges[loops, 1] = (edges[loops, 0] + 1) % n
    if kind == "frustrated" and n > 2:
        # Complete graph of repulsive terms: odd cycles make the roof dual
        # loose, so some variables stay unlabelled.
        edges = np.array(list(itertools.combinations(range(n), 2)))
    U = rng.normal(size=(n, K))
    P = rng.normal(size=(len(edges), K, K))
    if kind == "frustrated":
        U = np.abs(U) + 0.5
        P = -(np.abs(P) + 1.0) * 2
    if kind == "submodular":
        P = np.abs(P)
    elif kind == "nonsubmodular":
        P = -2.0 * np.abs(P)
    if integer:
        # Small integers: many ties, which stresses the persistency logic.
        U, P = np.round(3 * U), np.round(3 * P)
    return Energy(U, edges, P)


def all_binary(n, K):
    N = n * K
    bits = (np.arange(2**N)[:, None] >> np.arange(N)) & 1
    return bits.reshape(-1, n, K).astype(float)


def scores(energy, X):
    """Score of a batch of indicator matrices X (B, n, K)."""
    c = energy.canonical()
    v = np.einsum("bik,ik->b", X, c.unary)
    if len(c.edges):
        v = v + np.einsum(
            "bel,elk,bek->b", X[:, c.edges[:, 0]], c.pairwise, X[:, c.edges[:, 1]]
        )
    return v


def brute_binary(energy):
    X = all_binary(*energy.unary.shape)
    return X, scores(energy, X)


def all_single_label(n, K):
    L = np.array(list(itertools.product(range(K), repeat=n)), dtype=int)
    return L.reshape(-1, n)


def brute_single_label(energy):
    n, K = energy.unary.shape
    L = all_single_label(n, K)
    X = np.zeros((len(L), n, K))
    X[np.arange(len(L))[:, None], np.arange(n), L] = 1.0
    v = scores(energy, X)
    return L, v


def lp_value(energy, Y, Z):
    c = energy.canonical()
    return float(np.sum(c.unary * Y) + np.sum(c.pairwise * Z))


def tiny_cases(seed, count, max_vars=12):
    rng = np.random.default_rng(seed)
    kinds = ["submodular", "nonsubmodular", "mixed", "frustrated"]
    out = []
    while len(out) < count:
        n = int(rng.integers(1, 5))
        K = int(rng.integers(1, 4))
        if n * K > max_vars:
            continue
        kind = kinds[len(out) % 4]
        integer = bool(len(out) % 2)
        out.append(random_energy(rng, n, K, kind, integer))
    return out


TOL = 1e-7


# --------------------------------------------------------------------------
# roof duality on tiny problems, against brute force over 2^(nK)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("resolve_weak", [True, False])
def test_bound_lp_value_and_persistency(resolve_weak):
    n_partial = 0
    for energy in tiny_cases(0, 300):
        res = solve_qpbo(energy, resolve_weak=resolve_weak)
        X, v = brute_binary(energy)
        best = v.max()
        Y, Z = res.Y, res.Z
        c = energy.canonical()
        assert Y.shape == c.unary.shape
        assert Z.shape == c.pairwise.shape
        assert np.array_equal(res.info["edges"], c.edges)
        assert set(np.unique(Y)) <= {0.0, 0.5, 1.0}

        # Upper bound for the maximisation, equal to the LP value of (Y, Z)
        # and to the max-flow bound.
        assert res.objective >= best - TOL
        assert res.objective == pytest.approx(lp_value(energy, Y, Z), abs=1e-9)
        assert res.objective == pytest.approx(res.info["flow_bound"], abs=1e-6)

        # Z is feasible and optimal for Y.
        yi = Y[c.edges[:, 0]][:, :, None]
        yj = Y[c.edges[:, 1]][:, None, :]
        assert np.all(Z <= np.minimum(yi, yj) + 1e-12)
        assert np.all(Z >= np.maximum(0.0, yi + yj - 1) - 1e-12)
        P = c.pairwise
        zmin = np.broadcast_to(np.minimum(yi, yj), P.shape)
        assert np.allclose(Z[P > 0], zmin[P > 0])
        assert np.allclose(
            Z[P < 0], np.broadcast_to(np.maximum(0, yi + yj - 1), P.shape)[P < 0]
        )

        # Persistency: some global optimum agrees with every labelled
        # variable, i.e. the best completion of the partial labelling is
        # globally optimal.
        lab = Y != 0.5
        agree = np.all(X[:, lab] == Y[lab], axis=1)
        assert v[agree].max() == pytest.approx(best, abs=1e-9)
        if not resolve_weak:
            # Strong persistency: *every* optimum agrees.
            optima = X[v >= best - 1e-9]
            assert np.all(optima[:, lab] == Y[lab])

        n_unl = int((Y == 0.5).sum())
        assert res.info["n_unlabelled_variables"] == n_unl
        assert res.info["n_unlabelled_nodes"] == int((Y == 0.5).any(axis=1).sum())
        assert res.optimal == (n_unl == 0)
        if n_unl == 0:
            assert energy.score(Y) == pytest.approx(best, abs=1e-9)
        else:
            n_partial += 1
    # The random problems must include genuinely frustrated ones.
    assert n_partial > 10


def test_variables_in_no_pairwise_term_are_set_by_their_unary():
    # such variables stay out of the max-flow graph; the result must be
    # that of the whole problem
    n_out = 0
    for energy in tiny_cases(3, 120):
        if not len(energy.edges) or energy.n_classes < 2:
            continue
        p = energy.pairwise.copy()
        p[:, 0, :] = 0.0
        p[:, :, 0] = 0.0
        energy = Energy(energy.unary, energy.edges, p)
        res = solve_qpbo(energy)
        X, v = brute_binary(energy)
        best = v.max()
        assert res.objective >= best - TOL
        assert res.objective == pytest.approx(res.info["flow_bound"], abs=1e-6)
        lab = res.Y != 0.5
        agree = np.all(X[:, lab] == res.Y[lab], axis=1)
        assert v[agree].max() == pytest.approx(best, abs=1e-9)
        u = energy.canonical().unary[:, 0]
        # class 0 is in no pairwise term: 1 exactly where it scores > 0
        np.testing.assert_array_equal(res.Y[u != 0, 0], (u[u != 0] > 0).astype(float))
        n_out += int(np.count_nonzero(u))
    assert n_out > 50


def test_weak_labels_at_least_as_many_as_strong():
    for energy in tiny_cases(1, 150):
        weak = solve_qpbo(energy).Y
        strong = solve_qpbo(energy, resolve_weak=False).Y
        s = strong != 0.5
        assert np.array_equal(weak[s], strong[s])
        assert np.count_nonzero(weak != 0.5) >= np.count_nonzero(s)


def _lp_optimum(energy):
    """The paper's LP relaxation (no sum-to-one) solved by HiGHS."""
    c = energy.canonical()
    n, K = c.unary.shape
    N, E = n * K, len(c.edges)
    kk = np.arange(K)
    a = np.broadcast_to((c.edges[:, 0] * K)[:, None, None] + kk[:, None], (E, K, K))
    b = np.broadcast_to((c.edges[:, 1] * K)[:, None, None] + kk[None, :], (E, K, K))
    a, b = a.ravel(), b.ravel()
    M = a.size
    z = N + np.arange(M)
    r = np.arange(M)
    rows = np.concatenate([r, r, M + r, M + r, 2 * M + r, 2 * M + r, 2 * M + r])
    cols = np.concatenate([z, a, z, b, a, b, z])
    one = np.ones(M)
    vals = np.concatenate([one, -one, one, -one, one, one, -one])
    A = sp.csr_array((vals, (rows, cols)), shape=(3 * M, N + M))
    rhs = np.concatenate([np.zeros(2 * M), np.ones(M)])
    cost = -np.concatenate([c.unary.ravel(), c.pairwise.ravel()])
    out = linprog(cost, A_ub=A, b_ub=rhs, bounds=(0, 1), method="highs")
    assert out.status == 0
    return -out.fun


def test_objective_is_the_lp_optimum():
    rng = np.random.default_rng(2)
    for t in range(40):
        n, K = int(rng.integers(2, 7)), int(rng.integers(1, 5))
        energy = random_energy(rng, n, K, ["mixed", "frustrated"][t % 2])
        for resolve_weak in (True, False):
            res = solve_qpbo(energy, resolve_weak=resolve_weak)
            assert res.objective == pytest.approx(_lp_optimum(energy), abs=1e-6)


def test_roof_dual_after_fixing_dominated_indicators_is_the_lp_optimum():
    # the learner's oracle for train_inference="qpbo": the same relaxed
    # optimum as solve_qpbo, with the dominated indicators at 0
    rng = np.random.default_rng(5)
    n_fixed = 0
    for t in range(60):
        n, K = int(rng.integers(2, 7)), int(rng.integers(1, 5))
        energy = random_energy(rng, n, K, ["mixed", "frustrated", "submodular"][t % 3])
        # negative unaries, as in loss-augmented energies, leave indicators to fix
        energy = Energy(energy.unary - rng.uniform(0, 3) * np.abs(energy.unary).mean(),
                        energy.edges, energy.pairwise)
        reduced, fixed = qpbo.fix_dominated(energy)
        n_fixed += int(fixed.sum())
        res = qpbo.solve_roof_dual(energy)
        assert res.objective == pytest.approx(_lp_optimum(energy), abs=1e-6)
        assert res.objective == pytest.approx(solve_qpbo(energy).objective, abs=1e-6)
        assert np.isin(res.Y, [0.0, 0.5, 1.0]).all() and not res.Y[fixed].any()
        assert res.info["n_fixed_dominated"] == fixed.sum()
        # the objective is that of the energy as given: Z fits its pairwise scores
        c = energy.canonical()
        assert res.objective == pytest.approx(
            float(np.sum(c.unary * res.Y) + np.sum(c.pairwise * res.Z)))
        # a fixed indicator has no pairwise score left
        e = reduced.edges
        assert not reduced.pairwise[fixed[e[:, 0]]].any()
        assert not reduced.pairwise.transpose(0, 2, 1)[fixed[e[:, 1]]].any()
    assert n_fixed > 20  # the test exercised the fixing


def test_submodular_energies_are_solved_exactly():
    rng = np.random.default_rng(3)
    for t in range(150):
        n, K = int(rng.integers(1, 5)), int(rng.integers(1, 4))
        if n * K > 12:
            continue
        energy = random_energy(rng, n, K, "submodular", integer=bool(t % 2))
        res = solve_qpbo(energy)
        _, v = brute_binary(energy)
        assert res.optimal
        assert res.info["n_unlabelled_variables"] == 0
        assert res.objective == pytest.approx(v.max(), abs=1e-9)
        assert energy.score(res.Y) == pytest.approx(v.max(), abs=1e-9)


def test_strongly_frustrated_problem_is_left_unlabelled():
    # Three nodes that like class 0 but repel each other pairwise (an odd
    # frustrated cycle): the roof dual is loose and nothing is persistent.
    energy = Energy(np.ones((3, 1)), [[0, 1], [1, 2], [0, 2]], -3 * np.ones((3, 1, 1)))
    res = solve_qpbo(energy)
    assert np.array_equal(res.Y, np.full((3, 1), 0.5))
    assert not res.optimal
    assert res.objective == pytest.approx(1.5)  # LP: 3 * 0.5 - 3 * 3 * 0
    assert np.max(scores(energy, all_binary(3, 1))) == pytest.approx(1.0)
    assert np.array_equal(res.labels, [-1, -1, -1])
    assert res.info["n_unlabelled_nodes"] == 3
    # Two such nodes are not frustrated: the bound is tight and weak
    # persistency picks one of the two optima.
    res = solve_qpbo(Energy([[1.0], [1.0]], [[0, 1]], [[[-3.0]]]))
    assert res.optimal and sorted(res.Y.ravel()) == [0.0, 1.0]
    assert res.objective == pytest.approx(1.0)


# --------------------------------------------------------------------------
# result bookkeeping
# --------------------------------------------------------------------------


def test_labels_and_multilabel():
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(60):
        energy = random_energy(rng, 5, 3, "mixed")
        res = solve_qpbo(energy)
        Y = res.Y
        for i, row in enumerate(Y):
            onehot = np.count_nonzero(row) == 1 and row.max() == 1.0
            assert res.labels[i] == (int(np.argmax(row)) if onehot else -1)
            seen.add(onehot)
        multi = solve_qpbo(energy, multilabel=True)
        assert np.array_equal(multi.Y, Y)
        assert np.all(multi.labels == -1)
    assert seen == {True, False}


def test_noncanonical_edges_map_to_canonical():
    rng = np.random.default_rng(5)
    U = rng.normal(size=(4, 3))
    edges = np.array([[2, 0], [0, 2], [1, 3], [3, 1], [1, 2], [0, 0]])
    P = rng.normal(size=(len(edges), 3, 3))
    off = P[5] * ~np.eye(3, dtype=bool)  # the loop's off-diagonal: Y[0, l] * Y[0, k]
    with pytest.raises(ValueError, match="self loops with off-diagonal scores"):
        solve_qpbo(Energy(U, edges, P))  # canonical() would drop them: another problem
    P[5] -= off
    energy = Energy(U, edges, P)
    res = solve_qpbo(energy)
    c = energy.canonical()
    assert np.array_equal(res.info["edges"], c.edges)
    assert res.Z.shape == (len(c.edges), 3, 3)
    ref = solve_qpbo(c)
    assert np.array_equal(res.Y, ref.Y)
    assert res.objective == pytest.approx(ref.objective)
    _, v = brute_binary(energy)
    assert res.objective >= v.max() - TOL


def test_canonical_merges_like_a_dictionary_of_pairs():
    # Energy.canonical has three paths (already canonical, reorder only, merge);
    # each must give the tables a plain dict of (i, j) pairs sums to
    rng = np.random.default_rng(6)
    for _ in range(300):
        n, K = int(rng.integers(1, 7)), int(rng.integers(1, 4))
        m = int(rng.integers(0, 10))
        edges = rng.integers(0, n, size=(m, 2))
        if rng.random() < 0.3:  # some already canonical
            edges = np.unique(np.sort(edges, axis=1), axis=0)
            edges = edges[edges[:, 0] < edges[:, 1]]
            m = len(edges)
        energy = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(m, K, K)))
        unary, tables = energy.unary.copy(), {}
        for (i, j), P in zip(edges, energy.pairwise):
            if i == j:
                unary[i] += np.diag(P)
            else:
                key, T = ((i, j), P) if i < j else ((j, i), P.T)
                tables[key] = tables.get(key, 0) + T
        canon = energy.canonical()
        keys = sorted(tables)
        assert canon.edges.tolist() == [list(k) for k in keys]
        assert np.allclose(canon.pairwise, [tables[k] for k in keys] or np.zeros((0, K, K)))
        assert np.allclose(canon.unary, unary)
        assert canon.canonical() is canon


def test_empty_and_degenerate_problems():
    res = solve_qpbo(Energy(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3, 3))))
    assert res.Y.shape == (0, 3) and res.optimal
    # No edges: each variable is on iff its unary is positive.
    U = np.array([[1.0, -2.0, 0.5], [-1.0, 3.0, -0.1]])
    res = solve_qpbo(Energy(U, np.zeros((0, 2)), np.zeros((0, 3, 3))))
    assert np.array_equal(res.Y, (U > 0).astype(float))
    assert res.optimal
    assert res.objective == pytest.approx(U[U > 0].sum())
    # All-zero energy: any labelling is optimal, bound is 0.
    res = solve_qpbo(Energy(np.zeros((3, 2)), [[0, 1], [1, 2]], np.zeros((2, 2, 2))))
    assert res.objective == 0.0


# --------------------------------------------------------------------------
# integer scaling and graph construction
# --------------------------------------------------------------------------


def test_scaling():
    rng = np.random.default_rng(7)
    energy = random_energy(rng, 4, 3, "mixed", integer=True)
    default = solve_qpbo(energy)
    # Integer energies are exact at scale 1 and with the power-of-two default.
    one = solve_qpbo(energy, scale=1)
    assert np.array_equal(default.Y, one.Y)
    assert default.objective == one.objective
    assert default.objective == pytest.approx(default.info["flow_bound"])
    s = default.info["scale"]
    assert s == 2.0 ** np.round(np.log2(s))
    with pytest.raises(ValueError, match="int32"):
        solve_qpbo(energy, scale=s * 4)
    with pytest.raises(ValueError):
        solve_qpbo(energy, scale=0)
    nan_unary = np.where(np.arange(3) == 0, np.nan, energy.unary)
    with pytest.raises(ValueError, match="unary holds NaN or inf"):
        Energy(nan_unary, energy.edges, energy.pairwise)
    bad = Energy(energy.unary.copy(), energy.edges, energy.pairwise)
    bad.unary[0, 0] = np.nan  # changed in place after the check
    with pytest.raises(ValueError, match="non-finite"):
        solve_qpbo(bad)
    # Huge magnitudes get a scale below 1 and still give a valid bound.
    big = Energy(energy.unary * 1e12, energy.edges, energy.pairwise * 1e12)
    res = solve_qpbo(big)
    assert res.info["scale"] < 1
    _, v = brute_binary(big)
    assert res.objective >= v.max() * (1 - 1e-9) - 1e-9 * abs(v.max())
    assert np.array_equal(res.Y, default.Y)


def _dense_graph(energy, scale=2.0**10):
    c = energy.canonical()
    w, cvec = qpbo._posiform(c)
    G, var = qpbo._build_graph(c, w, cvec, scale)
    return G, var, w, cvec, c


def test_graph_is_mirror_symmetric_and_encodes_twice_the_energy():
    rng = np.random.default_rng(8)
    n_left_out = 0
    for t in range(30):
        n, K = int(rng.integers(2, 5)), int(rng.integers(1, 4))
        energy = random_energy(rng, n, K, "mixed", integer=True)
        if t % 3 == 0:
            # some variables in no pairwise term: left out of the graph
            p = energy.pairwise.copy()
            p[:, 0, :] = 0.0
            p[:, :, 0] = 0.0
            energy = Energy(energy.unary, energy.edges, p)
        G, var, w, cvec, c = _dense_graph(energy, scale=1.0)
        N = len(var)
        out = np.setdiff1d(np.arange(n * K), var)
        n_left_out += len(out)
        assert np.all(cvec[out] != 0)  # only decided variables are left out
        A = G.toarray().astype(np.int64)
        mirror = np.concatenate([np.arange(N, 2 * N), np.arange(N), [2 * N + 1, 2 * N]])
        # u -> v has the capacity of not(v) -> not(u).
        assert np.array_equal(A, A[np.ix_(mirror, mirror)].T)
        # No node pair has arcs both ways (needed for the int32 bound).
        assert not np.any((A > 0) & (A.T > 0))
        assert G.has_sorted_indices
        # Consistent cuts cost 2 * (-score - constant), less the terms of the
        # variables left out (2 |c| when they take their worse value).
        const = cvec[cvec < 0].sum()
        for x in all_binary(n, K)[:: max(1, 2 ** (n * K - 6))]:
            xs = x.ravel()
            xv = xs[var]
            sink_side = np.concatenate([xv, 1 - xv, [0, 1]]).astype(bool)
            cut = A[np.ix_(~sink_side, sink_side)].sum()
            rest = 2 * np.sum(cvec[out] * xs[out] - np.minimum(cvec[out], 0))
            assert cut + rest == pytest.approx(2 * (-c.score(x) - const))
    assert n_left_out > 0


def test_packed_and_coo_graph_builders_agree(monkeypatch):
    rng = np.random.default_rng(9)
    energy = random_energy(rng, 6, 4, "mixed", n_edges=12)
    G1 = _dense_graph(energy)[0]
    ref = solve_qpbo(energy)
    monkeypatch.setattr(qpbo, "_PACKED_SORT_MAX_NODES", 0)
    G2 = _dense_graph(energy)[0]
    assert (G1 != G2).nnz == 0
    res = solve_qpbo(energy)
    assert np.array_equal(res.Y, ref.Y)


def test_reverse_topological_rank_fallback():
    rng = np.random.default_rng(10)
    from scipy.sparse.csgraph import connected_components

    for _ in range(30):
        m = int(rng.integers(2, 40))
        t, h = rng.integers(0, m, size=(2, 3 * m))
        G = sp.csr_array((np.ones(len(t)), (t, h)), shape=(m, m))
        nc, comp = connected_components(G, directed=True, connection="strong")
        shuffled = rng.permutation(nc)[comp]  # destroy scipy's order
        rank = qpbo._reverse_topological_rank(shuffled, nc, t, h)
        d = shuffled[t] != shuffled[h]
        assert np.all(rank[shuffled[t[d]]] > rank[shuffled[h[d]]])
        assert sorted(rank) == list(range(nc))


def test_home_sized_scene_is_consistent():
    rng = np.random.default_rng(11)
    n, K, m = 30, 17, 150
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    edges = pairs[rng.choice(len(pairs), m, replace=False)]
    # Dense random pairwise terms outweigh the unary here, as in a hard scene.
    energy = Energy(rng.normal(size=(n, K)), edges, 0.5 * rng.normal(size=(m, K, K)))
    res = solve_qpbo(energy)
    assert res.objective == pytest.approx(res.info["flow_bound"], rel=1e-7)
    assert res.objective == pytest.approx(lp_value(energy, res.Y, res.Z), rel=1e-12)
    # A peaked unary with weak pairwise terms: everything is persistent, one
    # class per node, so the completion is QPBO's answer and provably optimal.
    U = -2 + 0.5 * rng.normal(size=(n, K))
    U[np.arange(n), rng.integers(0, K, n)] += 4
    easy = Energy(U, edges, 0.05 * rng.normal(size=(m, K, K)))
    eres = solve_qpbo(easy)
    assert eres.optimal and np.all(eres.labels >= 0)
    ecomp = solve_qpbo_complete(easy)
    assert ecomp.optimal and ecomp.info["n_fixed_by_qpbo"] == n
    assert np.array_equal(ecomp.labels, eres.labels)
    assert ecomp.objective == pytest.approx(eres.objective)
    full = solve_qpbo_complete(energy)
    assert full.objective <= res.objective + 1e-9  # roof dual bounds everything
    assert np.all(full.Y.sum(axis=1) == 1)


# --------------------------------------------------------------------------
# conditioning, ICM and the complete single-label solver
# --------------------------------------------------------------------------


def test_condition_preserves_scores():
    rng = np.random.default_rng(12)
    for _ in range(100):
        n, K = int(rng.integers(1, 7)), int(rng.integers(1, 4))
        edges = rng.integers(0, n, size=(int(rng.integers(0, 10)), 2))  # loops too
        P = rng.normal(size=(len(edges), K, K))
        energy = Energy(rng.normal(size=(n, K)), edges, P)
        labels = rng.integers(0, K, size=n)
        fixed = np.where(rng.random(n) < 0.5, labels, -1)
        reduced, free, const = condition(energy, fixed)
        assert np.array_equal(free, np.flatnonzero(fixed < 0))
        assert reduced.unary.shape == (len(free), K)
        expected = const + reduced.score(labels[free])
        assert energy.score(labels) == pytest.approx(expected)
    with pytest.raises(ValueError):
        condition(energy, np.full(n, K))


def test_icm_is_monotone_and_locally_optimal():
    rng = np.random.default_rng(13)
    for _ in range(40):
        n, K = int(rng.integers(1, 8)), int(rng.integers(1, 5))
        energy = random_energy(rng, n, K, "mixed")
        start = rng.integers(0, K, size=n)
        out = icm(energy, start, max_sweeps=100)
        assert energy.score(out) >= energy.score(start) - 1e-12
        base = energy.score(out)
        for i in range(n):
            for k in range(K):
                alt = out.copy()
                alt[i] = k
                assert energy.score(alt) <= base + 1e-9
    # -1 entries start from the unary argmax.
    e = Energy([[0.0, 2.0], [1.0, 0.0]], np.zeros((0, 2)), np.zeros((0, 2, 2)))
    assert np.array_equal(icm(e, [-1, -1]), [1, 0])


def test_complete_matches_single_label_brute_force():
    rng = np.random.default_rng(14)
    n_below_qpbo = 0
    for t in range(120):
        n, K = int(rng.integers(1, 6)), int(rng.integers(1, 4))
        kind = ["mixed", "nonsubmodular", "submodular", "frustrated"][t % 4]
        energy = random_energy(rng, n, K, kind)
        res = solve_qpbo_complete(energy)
        L, v = brute_single_label(energy)
        assert res.labels.shape == (n,)
        assert np.all((res.labels >= 0) & (res.labels < K))
        assert np.array_equal(res.Y, energy.as_indicator(res.labels))
        assert np.all(res.Y.sum(axis=1) == 1)
        assert res.objective == pytest.approx(energy.score(res.labels))
        # K**n <= 243 <= max_enumeration: the free part is solved exactly.
        assert res.info["n_icm"] == 0
        assert res.objective <= v.max() + 1e-9
        if res.optimal:
            assert res.objective == pytest.approx(v.max(), abs=1e-9)
        if res.info["n_fixed_by_qpbo"] == 0:
            assert res.optimal
        n_below_qpbo += res.objective < solve_qpbo(energy).objective - 1e-9
        assert (
            res.info["n_fixed_by_qpbo"] + res.info["n_enumerated"] == n
        )
    assert n_below_qpbo > 0


def test_complete_equals_optimum_when_everything_is_enumerated():
    rng = np.random.default_rng(15)
    for _ in range(60):
        n, K = int(rng.integers(1, 5)), int(rng.integers(2, 4))
        # Frustrated problem: QPBO labels nothing, so the enumeration covers
        # the whole single-label problem.
        U = rng.normal(size=(n, K))
        pairs = np.array(list(itertools.combinations(range(n), 2))).reshape(-1, 2)
        P = -np.abs(rng.normal(size=(len(pairs), K, K))) - 1
        energy = Energy(U, pairs, P)
        res = solve_qpbo_complete(energy)
        _, v = brute_single_label(energy)
        if res.info["n_fixed_by_qpbo"] == 0:
            assert res.objective == pytest.approx(v.max(), abs=1e-9)
            assert res.optimal
        assert res.objective <= v.max() + 1e-9


def test_complete_with_exact_solver_and_icm_fallback():
    rng = np.random.default_rng(16)
    calls = []

    def exact(sub):
        calls.append(sub.n_nodes)
        L, v = brute_single_label(sub)
        best = L[int(np.argmax(v))]
        return InferenceResult(Y=sub.as_indicator(best), labels=best, objective=v.max())

    for _ in range(30):
        n, K = 5, 3
        pairs = np.array(list(itertools.combinations(range(n), 2)))
        energy = Energy(
            rng.normal(size=(n, K)), pairs, -np.abs(rng.normal(size=(len(pairs), K, K)))
        )
        _, v = brute_single_label(energy)
        res = solve_qpbo_complete(energy, exact_solver=exact, max_enumeration=1)
        if res.info["n_fixed_by_qpbo"] == 0:
            assert res.info["n_exact_solver"] == n
            assert res.objective == pytest.approx(v.max(), abs=1e-9)
        assert res.objective <= v.max() + 1e-9
        heur = solve_qpbo_complete(energy, max_enumeration=1)
        assert heur.info["n_enumerated"] == 0
        assert heur.info["n_icm"] + heur.info["n_fixed_by_qpbo"] == n
        assert not heur.optimal or heur.info["n_fixed_by_qpbo"] == n
        assert np.all(heur.Y.sum(axis=1) == 1)
        assert heur.objective <= v.max() + 1e-9
    assert calls

    def bad(sub):
        return InferenceResult(Y=None, labels=-np.ones(sub.n_nodes, int), objective=0.0)

    energy = Energy(
        rng.normal(size=(3, 2)), [[0, 1], [1, 2], [0, 2]], -np.ones((3, 2, 2)) * 5
    )
    with pytest.raises(ValueError, match="label every node"):
        solve_qpbo_complete(energy, exact_solver=bad, max_enumeration=1)


# --------------------------------------------------------------------------
# cross-check against thinqpbo (Kolmogorov's QPBO), in a subprocess
# --------------------------------------------------------------------------

_THIN_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import thinqpbo

    out = []
    for prob in json.load(sys.stdin):
        U = np.array(prob["U"])
        P = np.array(prob["P"]).reshape(-1, U.shape[1], U.shape[1])
        E = np.array(prob["E"], dtype=int).reshape(-1, 2)
        n, K = U.shape
        q = thinqpbo.QPBOInt(n * K, max(1, len(E) * K * K))
        q.add_node(n * K)
        for a, u in enumerate(U.ravel()):
            q.add_unary_term(a, 0, int(-u))
        for e, (i, j) in enumerate(E):
            for l in range(K):
                for k in range(K):
                    q.add_pairwise_term(int(i * K + l), int(j * K + k), 0, 0, 0,
                                        int(-P[e, l, k]))
        q.solve()  # never improve(): it does not return
        strong = [q.get_label(a) for a in range(n * K)]
        twice_lb = q.compute_twice_lower_bound()
        q.compute_weak_persistencies()
        weak = [q.get_label(a) for a in range(n * K)]
        out.append({"strong": strong, "weak": weak, "twice_lb": twice_lb})
    json.dump(out, sys.stdout)
    """
)


def test_cross_check_with_thinqpbo():
    pytest.importorskip("thinqpbo")
    import json

    rng = np.random.default_rng(17)
    probs = []
    for t in range(40):
        energy = random_energy(
            rng, int(rng.integers(2, 7)), int(rng.integers(1, 5)),
            ["mixed", "nonsubmodular", "submodular", "frustrated"][t % 4], integer=True,
        ).canonical()
        probs.append(energy)
    payload = json.dumps(
        [
            {"U": e.unary.tolist(), "E": e.edges.tolist(), "P": e.pairwise.tolist()}
            for e in probs
        ]
    )
    try:
        run = subprocess.run(
            [sys.executable, "-c", _THIN_SCRIPT], input=payload,
            capture_output=True, text=True, timeout=60,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("thinqpbo did not finish in time")
    assert run.returncode == 0, run.stderr
    n_partial = 0
    for energy, ref in zip(probs, json.loads(run.stdout)):
        weak = solve_qpbo(energy).Y.ravel()
        strong = solve_qpbo(energy, resolve_weak=False).Y.ravel()
        ref_weak = np.array(ref["weak"])
        ref_strong = np.array(ref["strong"])
        # Same roof-dual bound (thinqpbo minimises -score, twice).
        assert -ref["twice_lb"] / 2 == pytest.approx(solve_qpbo(energy).objective)
        # The weakly persistent set is unique: same labelled variables.
        assert np.array_equal(ref_weak < 0, weak == 0.5)
        # Our strong persistencies are shared by all optima; thinqpbo's
        # Solve() also fixes variables not reached by either side of the
        # cut, so it labels a superset, agreeing on ours.
        mine = strong != 0.5
        assert np.all(ref_strong[mine] == strong[mine])
        n_partial += bool(np.any(weak == 0.5))
    assert n_partial >= 3  # the comparison covered unlabelled variables


@pytest.mark.parametrize("kind", ["mixed", "submodular", "nonsubmodular"])
def test_expansion_never_lowers_the_score_and_escapes_icm(kind):
    rng = np.random.default_rng(11)
    n_better = 0
    for _ in range(30):
        energy = random_energy(rng, 6, 3, kind)
        start = rng.integers(0, 3, size=6)
        local = icm(energy, start)
        out = qpbo.expansion(energy, local)
        assert out.shape == (6,) and out.min() >= 0 and out.max() < 3
        assert energy.score(out) >= energy.score(local) - 1e-9
        L, v = brute_single_label(energy)
        assert energy.score(out) <= v.max() + 1e-9
        n_better += energy.score(out) > energy.score(local) + 1e-9
    if kind == "submodular":
        # attractive terms: joint moves find what single-node moves cannot
        assert n_better > 0
    with pytest.raises(ValueError, match="labels"):
        qpbo.expansion(energy, np.full(6, 3))


def best_expansion_move(energy, labels, a):
    """The best score of any set of nodes switched to ``a``, by enumeration."""
    n = len(labels)
    best = -np.inf
    for x in itertools.product([False, True], repeat=n):
        best = max(best, energy.score(np.where(x, a, labels)))
    return best


def random_pairs(rng, n, density=0.5):
    """Each unordered pair of ``n`` nodes an edge with probability ``density``."""
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    keep = rng.random(len(i)) < density
    return np.column_stack([i[keep], j[keep]])


def reference_icm(energy, labels, max_sweeps=20):
    """ICM as defined: every node in index order, a move only on a strict gain."""
    c = energy.canonical()
    U, e, P = c.unary, c.edges, c.pairwise
    lab = np.array(labels).copy()
    lab[lab < 0] = np.argmax(U[lab < 0], axis=1)
    for _ in range(max_sweeps):
        changed = False
        for i in range(len(lab)):
            local = U[i].copy()
            for (a, b), p in zip(e, P):
                if a == i:
                    local += p[:, lab[b]]
                elif b == i:
                    local += p[lab[a], :]
            k = int(np.argmax(local))
            if local[k] > local[lab[i]] + 1e-12 * max(1.0, abs(local[lab[i]])):
                lab[i], changed = k, True
        if not changed:
            break
    return lab


@pytest.mark.parametrize("seed", range(20))
def test_icm_visits_the_nodes_as_the_plain_sweeps_do(seed):
    # icm jumps from one node that can improve to the next: the same labels as
    # visiting every node, whatever the start, the ties (integer scores) or sweeps
    rng = np.random.default_rng(700 + seed)
    n, K = int(rng.integers(1, 10)), int(rng.integers(1, 5))
    e = random_energy(rng, n, K, integer=bool(seed % 2))
    start = rng.integers(-1, K, size=n)
    for sweeps in (0, 1, 2, 20):
        np.testing.assert_array_equal(icm(e, start, max_sweeps=sweeps),
                                      reference_icm(e, start, max_sweeps=sweeps))


@pytest.mark.parametrize("max_enumeration", [0, 2**10])  # moves by roof duality, enumerated
@pytest.mark.parametrize("seed", range(8))
def test_expansion_ends_where_no_expansion_move_helps_on_potts_energies(seed, max_enumeration):
    # rewards for equal labels make every move submodular, so each is solved
    # exactly: at the end no set of nodes switched to any one class does better
    rng = np.random.default_rng(500 + seed)
    n, K = 7, 3
    edges = random_pairs(rng, n)
    P = np.abs(rng.normal(size=(len(edges), 1, 1))) * np.eye(K)
    e = Energy(rng.normal(size=(n, K)), edges, P)
    out = qpbo.expansion(e, rng.integers(0, K, size=n), max_sweeps=50,
                         max_enumeration=max_enumeration)
    for a in range(K):
        assert best_expansion_move(e, out, a) <= e.score(out) + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_mplp_start_never_makes_qpbo_complete_worse(seed):
    from sklearn_scenecrf.inference import solve_qpbo_complete

    rng = np.random.default_rng(300 + seed)
    n, K = 9, 4
    edges = random_pairs(rng, n)
    e = Energy(rng.normal(size=(n, K)), edges, 2.0 * rng.normal(size=(len(edges), K, K)))
    base = solve_qpbo_complete(e, max_enumeration=1)
    both = solve_qpbo_complete(e, max_enumeration=1, mplp_iter=30)
    assert both.objective >= base.objective - 1e-12
    assert np.all(both.labels >= 0)
