"""The compiled graph-cut kernels (sklearn_scenecrf._graphcut) against the Python reference."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, maximum_flow
from test_qpbo import brute_binary, random_energy

from sklearn_scenecrf import Energy, get_inference
from sklearn_scenecrf.inference import _graphcut
from sklearn_scenecrf.inference import _qpbo as qpbo
from sklearn_scenecrf.inference import solve_expansion as _expansion

pytestmark = pytest.mark.skipif(not _graphcut.NUMBA_AVAILABLE, reason="numba not installed")

KINDS = ["mixed", "submodular", "nonsubmodular", "frustrated"]


@pytest.fixture
def reference(monkeypatch):
    """Run ``f`` on the Python reference: ``reference(f, *args)``."""
    def run(f, *args, **kwargs):
        with monkeypatch.context() as m:
            m.setattr(qpbo, "USE_COMPILED", False)
            return f(*args, **kwargs)
    return run


def cases(seed, count, max_n=9, max_K=5):
    rng = np.random.default_rng(seed)
    for t in range(count):
        n, K = int(rng.integers(1, max_n)), int(rng.integers(1, max_K))
        yield rng, random_energy(rng, n, K, KINDS[t % 4], integer=bool(t % 2)).canonical()


@pytest.mark.parametrize("resolve_weak", [True, False])
def test_roof_duality_matches_the_reference(reference, resolve_weak):
    n_unl = 0
    for _, e in cases(0, 300):
        Yc, ic, _ = qpbo._roof_duality(e, resolve_weak)
        Yp, ip, _ = reference(qpbo._roof_duality, e, resolve_weak)
        # unique for the rounded energy: bound, strong persistencies, unlabelled set
        assert ic["flow_bound"] == ip["flow_bound"]
        assert ic["n_strong"] == ip["n_strong"] and ic["scale"] == ip["scale"]
        assert np.array_equal(Yc == 0.5, Yp == 0.5)
        if not resolve_weak:
            assert np.array_equal(Yc, Yp)
        # the labelled values are a roof-dual optimum: their LP value is the bound
        _, value = qpbo._lp_value(e, Yc)
        assert value == pytest.approx(ic["flow_bound"], abs=1e-6)
        n_unl += bool(np.any(Yc == 0.5))
    assert n_unl > 10  # frustrated problems were among them


def test_solve_qpbo_and_roof_dual_match_the_reference(reference):
    for _rng, e in cases(1, 120):
        for solve in (qpbo.solve_qpbo, qpbo.solve_roof_dual):
            c, p = solve(e, multilabel=True), reference(solve, e, multilabel=True)
            assert c.objective == pytest.approx(p.objective, abs=1e-9)
            assert c.info["flow_bound"] == p.info["flow_bound"]
            assert np.array_equal(c.Y == 0.5, p.Y == 0.5)
        if e.n_nodes * e.n_classes <= 10:
            # the persistencies agree with a global optimum of the binary problem
            res = qpbo.solve_qpbo(e)
            X, v = brute_binary(e)
            lab = res.Y != 0.5
            agree = np.all(X[:, lab] == res.Y[lab], axis=1)
            assert v[agree].max() == pytest.approx(v.max(), abs=1e-9)


def test_roof_duality_of_home_sized_scenes(reference):
    rng = np.random.default_rng(2)
    n, K, m = 30, 17, 150
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    for t in range(3):
        edges = pairs[rng.choice(len(pairs), m, replace=False)]
        e = Energy(rng.normal(size=(n, K)) - t, edges,
                   0.5 * rng.normal(size=(m, K, K))).canonical()
        Yc, ic, _ = qpbo._roof_duality(e)
        Yp, ip, _ = reference(qpbo._roof_duality, e)
        assert ic["flow_bound"] == ip["flow_bound"] and ic["n_strong"] == ip["n_strong"]
        assert np.array_equal(Yc == 0.5, Yp == 0.5)
        assert qpbo._lp_value(e, Yc)[1] == pytest.approx(ic["flow_bound"], rel=1e-9)


def _forced_weak(e):
    """Weak persistencies every roof-dual read-out must share, from the reference's graph.

    For a variable whose literal nodes ``x`` and ``not(x)`` are neither
    reachable from the source nor joined in one strongly connected
    component, a residual path ``x ~> not(x)`` forces ``x = 1`` (``x``
    comes later in every reverse topological order) and ``not(x) ~> x``
    forces 0; with neither, the sweep of the components may pick either.
    Returns ``(variables, values)`` over the energy's ``n*K`` variables.
    """
    reduced, fixed = qpbo.fix_dominated(e)
    w, c, scale, _ = qpbo._scaled_posiform(reduced, None)
    graph, var = qpbo._build_graph(reduced, w, c, scale)
    N = len(var)
    if not N:
        return np.zeros(0, int), np.zeros(0)
    R = qpbo._residual(graph, maximum_flow(graph, 2 * N, 2 * N + 1, method="dinic"))
    reach = np.zeros(2 * N + 2, bool)
    reach[breadth_first_order(R, 2 * N, return_predecessors=False)] = True
    _, comp = connected_components(R, directed=True, connection="strong")
    out_v, out_y = [], []
    for a in range(N):
        if reach[a] or reach[N + a] or comp[a] == comp[N + a] or fixed.ravel()[var[a]]:
            continue
        from_x = np.zeros(2 * N + 2, bool)
        from_x[breadth_first_order(R, a, return_predecessors=False)] = True
        from_nx = np.zeros(2 * N + 2, bool)
        from_nx[breadth_first_order(R, N + a, return_predecessors=False)] = True
        if from_x[N + a]:
            out_v.append(var[a])
            out_y.append(1.0)
        elif from_nx[a]:
            out_v.append(var[a])
            out_y.append(0.0)
    return np.array(out_v, int), np.array(out_y)


def _assert_same_roof_dual(c, p, e):
    """The compiled solve_roof_dual ``c`` against the reference's ``p`` on ``e``."""
    assert c.info["flow_bound"] == p.info["flow_bound"]
    assert c.info["scale"] == p.info["scale"]
    for key in ("n_strong", "n_weak", "n_fixed_dominated", "n_unlabelled_variables",
                "n_unlabelled_nodes"):
        assert c.info[key] == p.info[key], key
    assert np.array_equal(c.Y == 0.5, p.Y == 0.5)
    if np.array_equal(c.Y, p.Y):
        assert np.array_equal(c.labels, p.labels)
    assert c.objective == pytest.approx(p.objective, abs=1e-9 * max(1.0, abs(p.objective)))
    # the labelled values are a roof-dual optimum: their LP value is the bound
    assert c.objective == pytest.approx(c.info["flow_bound"], rel=1e-9, abs=1e-6)
    Z, value = qpbo._lp_value(e, c.Y)
    assert np.array_equal(c.Z, Z)
    assert c.objective == pytest.approx(value, rel=1e-12, abs=1e-12)
    # strong persistencies (of the reduced problem) and the forced weak ones agree
    v, y = _forced_weak(e)
    assert np.array_equal(c.Y.ravel()[v], y) and np.array_equal(p.Y.ravel()[v], y)
    assert c.Y.shape == p.Y.shape and c.Z.shape == p.Z.shape


@pytest.mark.parametrize("multilabel", [True, False])
def test_compiled_solve_roof_dual_matches_the_reference(reference, multilabel):
    n_open = 0
    for _, e in cases(7, 400):
        c = qpbo.solve_roof_dual(e, multilabel=multilabel)
        p = reference(qpbo.solve_roof_dual, e, multilabel=multilabel)
        _assert_same_roof_dual(c, p, e)
        assert set(c.info) == set(p.info)
        n_open += c.info["n_unlabelled_variables"] > 0
    assert n_open > 20


def test_compiled_solve_roof_dual_keeps_the_forced_weak_persistencies(reference):
    # the random cases above leave _assert_same_roof_dual no forced weak persistency to
    # check (none of cases(7, 400) has one); integer frustrated triangles, whose ties
    # leave residual paths x ~> not(x) that no terminal reaches, force every variable
    tri = [[0, 1], [0, 2], [1, 2]]
    energies = [
        Energy([[2.0], [4.0], [2.0]], tri, [[[-20.0]], [[-12.0]], [[-10.0]]]),
        Energy([[4.0], [2.0], [2.0]], tri, [[[-9.0]], [[-7.0]], [[-11.0]]]),
        Energy([[2.0, 2.0], [4.0, 4.0], [5.0, 7.0]], tri,
               -np.array([13.0, 8, 10, 12, 10, 11, 6, 12, 16, 7, 10, 17]).reshape(3, 2, 2)),
    ]
    for e in energies:
        e = e.canonical()
        v, _ = _forced_weak(e)
        assert np.array_equal(np.sort(v), np.arange(e.unary.size))
        for multilabel in (True, False):
            c = qpbo.solve_roof_dual(e, multilabel=multilabel)
            p = reference(qpbo.solve_roof_dual, e, multilabel=multilabel)
            assert c.info["n_weak"] == e.unary.size  # read out by the sweep, not left open
            _assert_same_roof_dual(c, p, e)


def test_compiled_solve_roof_dual_on_home_sized_scenes(reference):
    # n=30, K=17 as the Cornell home scenes, scores of the size of their
    # loss-augmented energies (mostly negative unary and pairwise scores, a
    # few positive pairs): fix_dominated leaves from a sixth to all of the
    # indicators, the max flow leaves some unlabelled
    rng = np.random.default_rng(8)
    n, K = 30, 17
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    n_fixed, n_open = [], []
    for t in range(4):
        edges = pairs[rng.choice(len(pairs), 60 + 30 * t, replace=False)]
        y = rng.integers(0, K, size=n)
        loss = (1 - 2 * np.eye(K)[y]) / (2 * n)
        shape = (len(edges), K, K)
        P = (-0.003 * np.abs(rng.normal(size=shape))
             + 0.01 * (rng.random(shape) < 0.03 * (t + 1)) * np.abs(rng.normal(size=shape)))
        e = Energy(0.02 * rng.normal(size=(n, K)) - 0.03 + 0.5 * loss, edges, P).canonical()
        c, p = qpbo.solve_roof_dual(e), reference(qpbo.solve_roof_dual, e)
        _assert_same_roof_dual(c, p, e)
        n_fixed.append(c.info["n_fixed_dominated"])
        n_open.append(c.info["n_unlabelled_variables"])
    assert min(n_fixed) > 0 and max(n_fixed) > n * K // 2 and min(n_open) > 0


def test_compiled_solve_roof_dual_ties_and_degenerate_inputs(reference):
    # exact ties of fix_dominated's test (integer scores): the kernel cannot be
    # sure of the reference's sign from its own sums and takes numpy's mask
    e = Energy([[-1.0, 0.0], [-1.0, 2.0]], [[0, 1]], [[[1.0, 0.0], [0.0, -3.0]]])
    assert _graphcut.solve_roof_dual(e.unary, e.edges, e.pairwise) is None
    _assert_same_roof_dual(qpbo.solve_roof_dual(e), reference(qpbo.solve_roof_dual, e), e)
    for e in (Energy(np.zeros((3, 2)), np.zeros((0, 2), int), np.zeros((0, 2, 2))),
              Energy([[1.0, -1.0, 0.0]], np.zeros((0, 2), int), np.zeros((0, 3, 3))),
              Energy(np.zeros((2, 2)), [[0, 1]], np.zeros((1, 2, 2))),
              Energy(np.zeros((0, 3)), np.zeros((0, 2), int), np.zeros((0, 3, 3)))):
        c, p = qpbo.solve_roof_dual(e), reference(qpbo.solve_roof_dual, e)
        assert np.array_equal(c.Y, p.Y) and c.Z.shape == p.Z.shape
        assert c.objective == p.objective and c.info["flow_bound"] == p.info["flow_bound"]
    # Energy refuses non-finite scores; the kernel does too
    for U, P in (([[np.nan, 0.0], [0.0, 1.0]], np.ones((1, 2, 2))),
                 ([[0.0, 0.0], [0.0, 1.0]], np.full((1, 2, 2), np.inf))):
        with pytest.raises(ValueError, match="non-finite"):
            _graphcut.solve_roof_dual(np.array(U), np.array([[0, 1]]), P)
    # the given mask path gives the same result as the kernel's own test
    rng = np.random.default_rng(9)
    e = random_energy(rng, 8, 4, "mixed").canonical()
    own = _graphcut.solve_roof_dual(e.unary, e.edges, e.pairwise)
    given = _graphcut.solve_roof_dual(e.unary, e.edges, e.pairwise,
                                      fixed=qpbo.fix_dominated(e)[1])
    for a, b in zip(own, given):
        assert np.array_equal(a, b)


def test_push_relabel_against_scipy():
    rng = np.random.default_rng(10)
    for t in range(200):
        n = int(rng.integers(2, 40))
        m = int(rng.integers(0, 4 * n))
        tails, heads = rng.integers(0, n, m), rng.integers(0, n, m)
        if t % 4 == 1:  # a chain through every node first: a path of n arcs to the sink
            perm = rng.permutation(n)
            tails, heads = np.concatenate([perm[:-1], tails]), np.concatenate([perm[1:], heads])
        keep = tails != heads
        tails, heads = tails[keep], heads[keep]
        # one arc per node pair, as in the doubled graph
        _, first = np.unique(np.minimum(tails, heads) * n + np.maximum(tails, heads),
                             return_index=True)
        tails, heads = tails[first], heads[first]
        caps = rng.integers(1, 2**31 - 1 if t % 3 == 0 else 20, len(tails))
        src = np.where(rng.random(n) < 0.3, rng.integers(1, 50, n), 0).astype(np.int64)
        rt = np.where((rng.random(n) < 0.3) & (src == 0), rng.integers(1, 50, n), 0)
        rt = rt.astype(np.int64)
        if t % 4 == 1:
            src[:] = rt[:] = 0
            src[perm[0]], rt[perm[-1]] = 5, 3
        # scipy on the graph with the terminals as nodes n (s) and n + 1 (t)
        s_arcs, t_arcs = np.flatnonzero(src), np.flatnonzero(rt)
        T = np.concatenate([tails, np.full(len(s_arcs), n), t_arcs])
        H = np.concatenate([heads, s_arcs, np.full(len(t_arcs), n + 1)])
        C = np.concatenate([caps, src[s_arcs], rt[t_arcs]]).astype(np.int32)
        G = sp.csr_array((C, (T, H)), shape=(n + 2, n + 2))
        ref = maximum_flow(G, n, n + 1, method="dinic")
        R = qpbo._residual(G, ref)
        to_t = np.zeros(n + 2, bool)
        to_t[breadth_first_order(R.T.tocsr(), n + 1, return_predecessors=False)] = True
        # the kernel's arrays: arcs grouped by tail, each with its reverse
        A = len(tails)
        order = np.argsort(np.concatenate([tails, heads]), kind="stable")
        ptr = np.concatenate([[0], np.cumsum(np.bincount(np.concatenate([tails, heads]),
                                                         minlength=n))])
        pos = np.empty(2 * A, int)
        pos[order] = np.arange(2 * A)
        head = np.empty(2 * A, np.int32)
        res = np.zeros(2 * A, np.int32)
        rev = np.empty(2 * A, np.int32)
        head[pos[:A]], head[pos[A:]] = heads, tails
        res[pos[:A]] = caps
        rev[pos[:A]], rev[pos[A:]] = pos[A:], pos[:A]
        rt_res = rt.copy()
        flow, d = _graphcut._push_relabel(n, ptr.astype(np.int64), head, res, rev, src, rt_res)
        assert flow == ref.flow_value
        assert np.array_equal(d <= n, to_t[:n]) and np.all((d <= n) | (d == n + 1))
        assert np.all(res >= 0) and np.all(rt_res >= 0)


def test_pairwise_sum_is_numpys():
    rng = np.random.default_rng(11)
    for n in [0, 1, 3, 7, 8, 9, 15, 16, 17, 31, 128, 129, 300, 1000, 4099]:
        x = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, size=n)
        assert _graphcut._pairwise_sum(x, n) == x.sum()


def test_scc_masked_against_scipy():
    rng = np.random.default_rng(12)
    for _ in range(100):
        n = int(rng.integers(1, 30))
        m = int(rng.integers(0, 3 * n))
        tails, heads = rng.integers(0, n, m), rng.integers(0, n, m)
        res = rng.integers(0, 2, m).astype(np.int32)
        keep = rng.random(n) < 0.7
        order = np.argsort(tails, kind="stable")
        ptr = np.concatenate([[0], np.cumsum(np.bincount(tails, minlength=n))])
        comp = _graphcut._scc_masked(n, ptr, heads[order].astype(np.int32), res[order], keep)
        on = (res == 1) & keep[tails] & keep[heads]
        G = sp.csr_array((np.ones(on.sum()), (tails[on], heads[on])), shape=(n, n))
        _, ref = connected_components(G, directed=True, connection="strong")
        assert np.all(comp[~keep] == -1)
        k = np.flatnonzero(keep)
        assert np.array_equal(comp[k][:, None] == comp[k], ref[k][:, None] == ref[k])
        # reverse topological: every kept arc goes to an equal or lower number
        assert np.all(comp[tails[on]] >= comp[heads[on]])


def test_scale_overflow_and_integer_exactness():
    rng = np.random.default_rng(3)
    e = random_energy(rng, 4, 3, "mixed", integer=True)
    res = qpbo.solve_qpbo(e, scale=1)
    assert res.objective == pytest.approx(res.info["flow_bound"])
    with pytest.raises(ValueError, match="int32"):
        qpbo.solve_qpbo(e, scale=res.info["scale"] * 4 * 2.0**31)


def test_icm_matches_the_reference(reference):
    for rng, e in cases(4, 300):
        n, K = e.unary.shape
        start = rng.integers(-1, K, size=n)
        for sweeps in (1, 3, 20):
            assert np.array_equal(qpbo.icm(e, start, max_sweeps=sweeps),
                                  reference(qpbo.icm, e, start, max_sweeps=sweeps))


@pytest.mark.parametrize("max_enumeration", [0, 2**10])
def test_expansion_matches_the_reference(reference, max_enumeration):
    n_moved = 0
    for rng, e in cases(5, 300):
        n, K = e.unary.shape
        start = rng.integers(0, K, size=n)
        a = qpbo.expansion(e, start, max_enumeration=max_enumeration)
        b = reference(qpbo.expansion, e, start, max_enumeration=max_enumeration)
        assert e.score(a) == pytest.approx(e.score(b), abs=1e-9)
        # the same moves: equal roof-dual labels on these problems, hence equal labels
        assert np.array_equal(a, b)
        assert a.dtype == np.intp
        n_moved += not np.array_equal(a, start)
    assert n_moved > 50


def test_expansion_backend_and_qpbo_complete_match_the_reference(reference):
    rng = np.random.default_rng(6)
    for t in range(40):
        n, K = int(rng.integers(2, 14)), int(rng.integers(2, 6))
        e = random_energy(rng, n, K, KINDS[t % 3], integer=bool(t % 2),
                          n_edges=int(rng.integers(0, 3 * n)))
        a, b = _expansion(e), reference(_expansion, e)
        assert np.array_equal(a.labels, b.labels)
        assert a.objective == pytest.approx(b.objective, abs=1e-9)
        fast = _graphcut.expansion_inference(e.canonical().unary, e.canonical().edges,
                                             e.canonical().pairwise)
        assert np.array_equal(fast, a.labels)
        ga = get_inference("expansion")(e)
        assert ga.objective == pytest.approx(b.objective, abs=1e-9)
        c = qpbo.solve_qpbo_complete(e, max_enumeration=1 + t % 2 * 100)
        p = reference(qpbo.solve_qpbo_complete, e, max_enumeration=1 + t % 2 * 100)
        assert c.objective == pytest.approx(p.objective, abs=1e-9)


def test_expansion_inference_degenerate_inputs():
    U = np.array([[0.0, 2.0], [1.0, 0.0]])
    out = _graphcut.expansion_inference(U, np.zeros((0, 2), int), np.zeros((0, 2, 2)))
    assert out.tolist() == [1, 0] and out.dtype == np.int64
    assert _graphcut.expansion_inference(np.zeros((0, 3)), np.zeros((0, 2), int),
                                         np.zeros((0, 3, 3))).shape == (0,)
    assert _graphcut.expansion_inference(np.zeros((2, 0)), np.zeros((0, 2), int),
                                         np.zeros((0, 0, 0))).tolist() == [-1, -1]


_NO_NUMBA = textwrap.dedent(
    """
    import sys, warnings
    sys.modules["numba"] = None  # import numba now raises ImportError
    import numpy as np
    from sklearn_scenecrf import Energy, get_inference
    from sklearn_scenecrf.inference import _graphcut, _qpbo as qpbo
    assert not _graphcut.NUMBA_AVAILABLE
    rng = np.random.default_rng(0)
    e = Energy(rng.normal(size=(6, 3)), [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]],
               rng.normal(size=(5, 3, 3)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        get_inference("expansion")(e)
        qpbo.solve_roof_dual(e)
        qpbo.solve_qpbo_complete(e)
        qpbo.icm(e, np.zeros(6, int))
    ours = [w for w in caught if issubclass(w.category, _graphcut.CompiledKernelWarning)]
    assert len(ours) == 1, [str(w.message) for w in caught]
    assert issubclass(_graphcut.CompiledKernelWarning, UserWarning)
    assert "numba" in str(ours[0].message) and "slower" in str(ours[0].message)
    print("ok")
    """
)


def test_import_is_lazy():
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        from sklearn_scenecrf import Energy
        from sklearn_scenecrf.inference import _graphcut, _qpbo as qpbo
        assert "numba" not in sys.modules
        e = Energy(np.ones((2, 2)), [[0, 1]], -np.ones((1, 2, 2)))
        qpbo.solve_roof_dual(e)
        assert "numba" in sys.modules and _graphcut.NUMBA_AVAILABLE
        assert type(_graphcut._solve_roof_dual_kernel).__name__ == "CPUDispatcher"
        print("ok")
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"


def test_without_numba_the_reference_runs_with_one_warning():
    run = subprocess.run([sys.executable, "-c", _NO_NUMBA], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"


def _brute_max(e):
    import itertools

    n, K = e.unary.shape
    return max(e.score(np.array(y)) for y in itertools.product(range(K), repeat=n))


def test_mplp_decode_bounds_the_optimum_and_scores_its_labels():
    from sklearn_scenecrf.inference import mplp

    for _rng, e in cases(11, 120, max_n=7, max_K=4):
        if not len(e.edges) or e.unary.shape[1] == 0:
            continue
        lab, score, bound, _ = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise)
        opt = _brute_max(e)
        assert score == pytest.approx(e.score(lab), abs=1e-9)
        assert score <= opt + 1e-9
        assert bound >= opt - 1e-9 * max(1.0, abs(opt))
        # the same dual as the numpy MPLP's: never a weaker bound than its start
        assert bound <= mplp(e, max_iter=0).bound + 1e-9 * max(1.0, abs(bound))


def test_mplp_decode_is_exact_on_trees():
    rng = np.random.default_rng(12)
    for _ in range(40):
        n, K = int(rng.integers(2, 8)), int(rng.integers(2, 4))
        parent = [int(rng.integers(0, j)) for j in range(1, n)]
        edges = np.array([[p, j] for j, p in enumerate(parent, start=1)])
        e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(n - 1, K, K)) * 2).canonical()
        lab, score, bound, _ = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise,
                                                     max_sweeps=2000)
        opt = _brute_max(e)
        # the local polytope is exact on a tree: bound and labels meet the optimum
        assert bound == pytest.approx(opt, abs=1e-6)
        assert score == pytest.approx(opt, abs=1e-6)


def test_mplp_warm_start_keeps_the_bound_valid_and_saves_sweeps():
    rng = np.random.default_rng(13)
    e = random_energy(rng, 6, 3, "mixed").canonical()
    K = e.unary.shape[1]
    msgs = (np.zeros((len(e.edges), K)), np.zeros((len(e.edges), K)))
    _, _, b1, s1 = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise, msgs, atol=0.0,
                                         max_sweeps=500)
    # messages of another energy: still a valid bound on this one
    other = Energy(e.unary + rng.normal(size=e.unary.shape), e.edges,
                   e.pairwise * 1.5).canonical()
    lab, score, bound, _ = _graphcut.mplp_decode(other.unary, other.edges, other.pairwise,
                                                 (msgs[0].copy(), msgs[1].copy()), max_sweeps=0)
    assert bound >= _brute_max(other) - 1e-9
    # the same energy again: the converged messages need (almost) no sweeps
    _, _, b2, s2 = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise, msgs, atol=0.0,
                                         max_sweeps=500)
    assert b2 <= b1 + 1e-9 and s2 <= max(5, s1 // 2)
    with_start = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise, start=lab)[0]
    assert e.score(with_start) >= e.score(_graphcut.icm(e.unary, e.edges, e.pairwise, lab)) - 1e-9


def _dense_energy(rng, n, K, scale=2.0):
    """A complete graph on ``n`` nodes with frustrated (non-submodular) potentials."""
    edges = np.array([[i, j] for i in range(n) for j in range(i + 1, n)])
    return Energy(rng.normal(size=(n, K)), edges,
                  rng.normal(size=(len(edges), K, K)) * scale).canonical()


def test_triangles_lists_every_triangle_once():
    rng = np.random.default_rng(21)
    for _ in range(20):
        n = int(rng.integers(1, 9))
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.6]
        edges = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        flip = rng.random(len(edges)) < 0.5  # either orientation
        edges[flip] = edges[flip][:, ::-1]
        st = _graphcut.TriangleMessages(n, edges, 2)
        has = {frozenset(p) for p in pairs}
        want = {(a, b, c) for a in range(n) for b in range(a + 1, n) for c in range(b + 1, n)
                if {frozenset((a, b)), frozenset((a, c)), frozenset((b, c))} <= has}
        got = [tuple(t) for t in st.tri_nodes.tolist()]
        assert len(got) == len(set(got)) and set(got) == want
        for (a, b, c), (e0, e1, e2) in zip(got, st.tri_edges.tolist()):
            assert {frozenset(edges[e0]), frozenset(edges[e1]), frozenset(edges[e2])} == \
                {frozenset((a, b)), frozenset((a, c)), frozenset((b, c))}
            assert frozenset(edges[e0]) == frozenset((a, b))
            assert frozenset(edges[e1]) == frozenset((a, c))


def test_mplp_triangles_bounds_the_optimum_and_tightens_mplp():
    rng = np.random.default_rng(22)
    tighter = exact = 0
    for _t in range(60):
        n, K = int(rng.integers(3, 7)), int(rng.integers(2, 4))
        e = _dense_energy(rng, n, K)
        opt = _brute_max(e)
        lab, score, bound, st = _graphcut.mplp_triangles(e.unary, e.edges, e.pairwise)
        assert score == pytest.approx(e.score(lab), abs=1e-9)
        assert score <= opt + 1e-9
        assert bound >= opt - 1e-9 * max(1.0, abs(opt))
        _, _, plain, _ = _graphcut.mplp_decode(e.unary, e.edges, e.pairwise, max_sweeps=2000)
        tighter += bound < plain - 1e-6
        exact += bound - opt < 1e-6
        assert 0 <= st.n_active <= st.n_triangles
    # frustrated complete graphs: the triangles often close MPLP's gap
    assert tighter >= 10 and exact >= 30


def test_mplp_triangles_is_exact_on_a_triangle():
    rng = np.random.default_rng(23)
    for _ in range(30):
        e = _dense_energy(rng, 3, int(rng.integers(2, 5)), scale=3.0)
        lab, score, bound, _ = _graphcut.mplp_triangles(e.unary, e.edges, e.pairwise,
                                                        max_rounds=200)
        opt = _brute_max(e)
        # one triangle is the whole graph: its consistency is the marginal polytope
        assert bound == pytest.approx(opt, abs=1e-6)
        assert score == pytest.approx(opt, abs=1e-9)


def test_mplp_triangles_warm_state_stays_valid_and_is_checked():
    rng = np.random.default_rng(24)
    e = _dense_energy(rng, 6, 3)
    _, _, _, st = _graphcut.mplp_triangles(e.unary, e.edges, e.pairwise, max_rounds=50)
    assert st.n_active > 0
    other = Energy(e.unary + rng.normal(size=e.unary.shape), e.edges,
                   e.pairwise * 1.5).canonical()
    # another energy on the same graph, from this state: still a valid bound
    _, score, bound, _ = _graphcut.mplp_triangles(other.unary, other.edges, other.pairwise, st,
                                                  max_rounds=0)
    assert bound >= _brute_max(other) - 1e-9
    small = _dense_energy(rng, 5, 3)
    with pytest.raises(ValueError, match="state"):
        _graphcut.mplp_triangles(small.unary, small.edges, small.pairwise, st)
