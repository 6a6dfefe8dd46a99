import itertools
import warnings

import numpy as np
import pytest

from sklearn_scenecrf import Energy, get_inference
from sklearn_scenecrf.inference import (
    InferenceTimeLimitWarning,
    WarmStartLP,
    solve_lp,
    solve_mip,
    solve_pulp,
)


def random_energy(rng, n=4, K=3, density=0.7, scale=1.0):
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    keep = rng.random(len(i)) < density
    edges = np.column_stack([i[keep], j[keep]])
    return Energy(rng.normal(size=(n, K)), edges,
                  scale * rng.normal(size=(len(edges), K, K)))


def brute_single(e):
    n, K = e.unary.shape
    return max(e.score(np.array(y)) for y in itertools.product(range(K), repeat=n))


def brute_multi(e):
    n, K = e.unary.shape
    best = -np.inf
    for bits in itertools.product([0, 1], repeat=n * K):
        best = max(best, e.score(np.array(bits, float).reshape(n, K)))
    return best


@pytest.mark.parametrize("seed", range(12))
def test_mip_is_exact_against_enumeration(seed):
    rng = np.random.default_rng(seed)
    e = random_energy(rng, n=4, K=3, scale=2.0)
    res = solve_mip(e)
    opt = brute_single(e)
    assert np.isclose(res.objective, opt, atol=1e-6)
    assert np.isclose(e.score(res.labels), opt, atol=1e-6)
    assert res.optimal and np.all(res.Y.sum(axis=1) == 1)
    # the LP relaxation bounds the optimum from above
    lp = solve_lp(e)
    assert lp.objective >= opt - 1e-6
    assert np.allclose(lp.Y.sum(axis=1), 1)


@pytest.mark.parametrize("seed", range(6))
def test_multilabel_mip_is_exact_against_enumeration(seed):
    rng = np.random.default_rng(100 + seed)
    e = random_energy(rng, n=3, K=2, scale=2.0)
    res = solve_mip(e, multilabel=True)
    assert np.isclose(e.score(res.Y), brute_multi(e), atol=1e-6)


def test_reversed_and_duplicate_edges_are_merged(rng):
    e = random_energy(rng)
    rev = Energy(e.unary, np.vstack([e.edges, e.edges[:, ::-1]]),
                 np.concatenate([e.pairwise / 2, e.pairwise.transpose(0, 2, 1) / 2]))
    assert np.isclose(solve_mip(rev).objective, solve_mip(e).objective)


def test_warm_start_lp_matches_cold_lp(rng):
    e = random_energy(rng, n=5, K=3)
    warm = WarmStartLP(e.edges, 5, 3)
    for s in range(3):
        e2 = Energy(e.unary * (1 + s), e.edges, e.pairwise * (1 - 0.3 * s))
        assert np.isclose(warm.solve(e2).objective, solve_lp(e2).objective, atol=1e-6)
    other = random_energy(np.random.default_rng(9), n=5, K=3, density=0.2)
    with pytest.raises(ValueError, match="another graph"):
        warm.solve(other)


def test_warm_start_lp_restarts_a_stalled_solve_by_iterations(rng):
    e = random_energy(rng, n=8, K=4, scale=2.0)
    warm = WarmStartLP(e.edges, 8, 4)
    warm.solve(e)
    assert warm._cold_iterations > 1
    warm._min_warm_iterations = 1
    warm._cold_iterations = 0  # every warm solve now stops after one iteration
    e2 = Energy(-e.unary, e.edges, -e.pairwise)
    res = warm.solve(e2)
    assert warm.n_restarts == 1 and res.optimal
    assert np.isclose(res.objective, solve_lp(e2).objective, atol=1e-6)


def test_pulp_route_matches_highs(rng):
    pytest.importorskip("pulp")
    e = random_energy(rng, n=4, K=3, scale=2.0)
    try:
        res = solve_pulp(e)
    except Exception as exc:  # CBC binary missing on an exotic platform
        pytest.skip(f"PuLP's CBC is not usable here: {exc}")
    assert np.isclose(res.objective, brute_single(e), atol=1e-5)


def test_time_limit_returns_a_labelling_with_a_warning():
    rng = np.random.default_rng(3)
    e = random_energy(rng, n=40, K=8, density=0.5, scale=3.0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = solve_mip(e, time_limit=0.05)
    if res.optimal:
        pytest.skip("solved to optimality within the limit on this machine")
    assert any(issubclass(w.category, InferenceTimeLimitWarning) for w in rec)
    assert np.all(res.labels >= 0) and np.all(res.Y.sum(axis=1) == 1)


def test_backend_registry():
    # a name gives its backend: "mip" solves a problem exactly
    e = random_energy(np.random.default_rng(5), n=4, K=3, scale=2.0)
    res = get_inference("mip")(e)
    assert res.optimal and np.isclose(e.score(res.labels), brute_single(e), atol=1e-6)
    with pytest.raises(ValueError, match="unknown inference"):
        get_inference("simulated_annealing")
    with pytest.raises(TypeError):
        get_inference(3)
    f = lambda energy, multilabel=False, time_limit=None: None  # noqa: E731
    assert get_inference(f) is f


@pytest.mark.parametrize("name", ["mip", "lp", "qpbo", "qpbo_complete", "mplp", "expansion"])
def test_every_backend_on_an_easy_problem(name):
    # strong unary, weak pairwise: every backend must find the unary argmax
    rng = np.random.default_rng(1)
    unary = np.full((5, 3), -1.0)
    truth = rng.integers(0, 3, 5)
    unary[np.arange(5), truth] = 2.0
    edges = np.array([[0, 1], [1, 2], [3, 4]])
    e = Energy(unary, edges, 0.01 * rng.normal(size=(3, 3, 3)))
    res = get_inference(name)(e)
    np.testing.assert_array_equal(res.labels, truth)


def test_multilabel_programs_refuse_self_loops_that_couple_classes():
    # Y = [[1, 1]] scores 1 here; the canonical energy drops the coupling term
    e = Energy([[-1.0, -1.0]], [[0, 0]], [[[0.0, 3.0], [0.0, 0.0]]])
    for solve in (solve_mip, solve_lp):
        with pytest.raises(ValueError, match="self loops"):
            solve(e, multilabel=True)
    with pytest.raises(ValueError, match="self loops"):
        get_inference("mip")(e, multilabel=True)  # a bad argument: no fallback
    # a loop's diagonal is a unary term in either mode
    d = Energy([[-1.0, -1.0]], [[0, 0]], [[[3.0, 0.0], [0.0, 0.0]]])
    assert solve_mip(d, multilabel=True).Y.tolist() == [[1.0, 0.0]]


@pytest.mark.parametrize("seed", range(4))
def test_qpbo_objective_bounds_the_single_label_optimum(seed):
    rng = np.random.default_rng(40 + seed)
    e = random_energy(rng, n=4, K=3, scale=2.0)
    assert get_inference("qpbo")(e).objective >= brute_single(e) - 1e-9
    one = Energy([[5.0, 3.0]], np.empty((0, 2), dtype=np.intp), np.zeros((0, 2, 2)))
    assert get_inference("qpbo")(one).objective >= 5.0


def test_pulp_is_exact_on_tiny_scores():
    pytest.importorskip("pulp")
    # CBC's tolerances are absolute: unscaled, scores of size 1e-6 gave a poor
    # labelling flagged optimal (fuzzing found it on this 4-cycle)
    rng = np.random.default_rng(38)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    e = Energy(1e-6 * rng.normal(size=(4, 3)), edges, 1e-6 * rng.normal(size=(4, 3, 3)))
    best = max(e.score(np.array(lab)) for lab in itertools.product(range(3), repeat=4))
    assert e.score(solve_pulp(e).labels) == pytest.approx(best, rel=1e-9, abs=0)
