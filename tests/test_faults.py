"""Solver faults: time limits, failing and unavailable backends, scenes whose inference fails."""

import sys
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from sklearn_scenecrf import (
    Energy,
    InferenceFallbackWarning,
    InferenceTimeLimitWarning,
    ParsimoniousMRFClassifier,
    fallback_chain,
    get_inference,
    make_scene_graphs,
)
from sklearn_scenecrf.inference import _mip as mip_module
from sklearn_scenecrf.inference import _registry as inference_module
from sklearn_scenecrf.learning import solve_dual_qp
from sklearn_scenecrf.model import _training as training_module


def hard_energy(n=20, K=5, seed=3):
    """Dense random scores: HiGHS needs ~25 s to prove the optimum (measured), so any
    limit below a second stops it."""
    rng = np.random.default_rng(seed)
    i, j = np.nonzero(np.triu(np.ones((n, n)), 1))
    keep = rng.random(len(i)) < 0.5
    edges = np.column_stack([i[keep], j[keep]])
    return Energy(rng.normal(size=(n, K)), edges, 3.0 * rng.normal(size=(len(edges), K, K)))


def small_energy(seed=0, n=5, K=3):
    rng = np.random.default_rng(seed)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [0, 4]])[: max(0, n)]
    edges = edges[(edges < n).all(axis=1)]
    return Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))


def brute_force(e):
    import itertools

    n, K = e.unary.shape
    return max(e.score(np.array(y)) for y in itertools.product(range(K), repeat=n))


def seed_score(e):
    return e.score(mip_module._seed_labelling(e))


def caught(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        out = fn(*args, **kwargs)
    return out, rec


def messages(rec, category=UserWarning):
    return [str(w.message) for w in rec if issubclass(w.category, category)]


# -- backends that fail on purpose (module level: they pickle into worker processes) --
class FailOn:
    """A backend that crashes on the scenes with ``n_nodes`` segments, else qpbo_complete."""

    def __init__(self, n_nodes, base="qpbo_complete"):
        self.n_nodes, self.base = n_nodes, base

    def __call__(self, energy, *, multilabel=False, time_limit=None):
        if energy.unary.shape[0] == self.n_nodes:
            raise RuntimeError(f"solver crashed on a {self.n_nodes}-node scene")
        return get_inference(self.base)(energy, multilabel=multilabel, time_limit=time_limit)


class WarnsTimeLimit:
    """qpbo_complete that claims a time limit on every scene (a warning from a worker)."""

    def __call__(self, energy, *, multilabel=False, time_limit=None):
        warnings.warn(f"stopped on a {energy.unary.shape[0]}-node scene",
                      InferenceTimeLimitWarning, stacklevel=2)
        return get_inference("qpbo_complete")(energy, multilabel=multilabel)


class FakeHighs:
    """Stands in for a HiGHS model: reports ``status`` and maybe a solution."""

    def __init__(self, status, x=None):
        self.status, self.x = status, x

    def setOptionValue(self, *args):
        pass

    def setSolution(self, sol):
        pass

    def run(self):
        pass

    def getModelStatus(self):
        return self.status

    def getSolution(self):
        return SimpleNamespace(col_value=[] if self.x is None else list(self.x))

    def getInfo(self):
        return SimpleNamespace(mip_gap=float("inf"),
                               primal_solution_status=0 if self.x is None else 2)


@pytest.fixture(scope="module")
def graphs():
    g, parts = make_scene_graphs(n_scenes=8, random_state=0, return_object_parts=True)
    return g, parts


def unique_size_scene(graphs):
    sizes = [g.n_nodes for g in graphs]
    k = next(i for i, s in enumerate(sizes) if sizes.count(s) == 1)
    return k, sizes[k]


# -- the fallback chains ------------------------------------------------------------
def test_fallback_chains():
    assert fallback_chain("mip") == ["scipy-milp", "qpbo_complete"]
    assert fallback_chain("lp") == ["qpbo", "mip", "scipy-milp", "qpbo_complete"]
    assert fallback_chain("qpbo_complete") == ["mip", "scipy-milp"]
    # the learner's relaxed oracle of train_inference="qpbo": another relaxation first
    assert fallback_chain("qpbo (roof dual)") == ["lp", "qpbo", "mip", "scipy-milp",
                                                  "qpbo_complete"]
    assert fallback_chain("pulp:GUROBI_CMD") == ["mip", "scipy-milp", "qpbo_complete"]
    assert fallback_chain("mip", multilabel=True) == ["qpbo"]
    assert fallback_chain(FailOn(3)) == []


def test_a_raising_backend_falls_back_with_a_warning(monkeypatch):
    def broken(energy, **kwargs):
        raise MemoryError("out of memory in the max-flow")

    monkeypatch.setitem(inference_module._BACKENDS, "qpbo_complete", broken)
    e = small_energy()
    res, rec = caught(get_inference("qpbo_complete"), e)
    msg = messages(rec, InferenceFallbackWarning)
    assert len(msg) == 1 and "'qpbo_complete'" in msg[0] and "MemoryError" in msg[0] \
        and "out of memory" in msg[0] and "falling back to 'mip'" in msg[0]
    assert res.info["backend"] == "mip"
    assert res.info["fallbacks"] == [("qpbo_complete", "MemoryError: out of memory in the "
                                                       "max-flow")]
    assert np.isclose(res.objective, brute_force(e))


def test_every_backend_failing_raises_and_names_them(monkeypatch):
    def broken(energy, **kwargs):
        raise RuntimeError("licence expired")

    for name in ("mip", "qpbo_complete"):
        monkeypatch.setitem(inference_module._BACKENDS, name, broken)
    monkeypatch.setitem(inference_module._FALLBACK_BACKENDS, "scipy-milp", broken)
    with pytest.raises(RuntimeError, match="every backend") as info:
        caught(get_inference("mip"), small_energy())
    for name in ("'mip'", "'scipy-milp'", "'qpbo_complete'", "licence expired"):
        assert name in str(info.value)


def test_a_bad_argument_is_no_fault():
    # a ValueError of the backend asked for is the caller's error: no fallback
    with pytest.raises(ValueError, match="single-label"):
        get_inference("qpbo_complete")(small_energy(), multilabel=True)
    with pytest.raises(ValueError, match="unknown inference method"):
        get_inference("pulp:")
    pytest.importorskip("pulp")  # without it: tests/inference/test_pulp_optional.py
    with pytest.raises(ValueError, match="unknown PuLP solver 'NOSUCH'"):
        get_inference("pulp:NOSUCH")


@pytest.mark.parametrize("solver", ["GUROBI_CMD", "CPLEX_CMD"])
def test_an_unavailable_pulp_solver_falls_back_to_mip(solver):
    pulp = pytest.importorskip("pulp")
    if getattr(pulp, solver)(msg=False).available():
        pytest.skip(f"{solver} is installed here")
    e = small_energy(1)
    res, rec = caught(get_inference(f"pulp:{solver}"), e)
    msg = messages(rec, InferenceFallbackWarning)
    assert len(msg) == 1
    assert f"'pulp:{solver}'" in msg[0] and "not available" in msg[0] and "'mip'" in msg[0]
    assert res.info["backend"] == "mip" and res.optimal
    assert np.isclose(res.objective, brute_force(e))


def test_without_highspy_the_package_falls_back_to_scipy(monkeypatch):
    e = small_energy(2)
    G = np.array([[2.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 0.5]])
    b = np.array([1.0, 0.3, 0.4])
    with_highs = solve_dual_qp(G, b, 1.0)
    monkeypatch.setitem(sys.modules, "highspy", None)  # `import highspy` now fails
    monkeypatch.delitem(sys.modules, "sklearn_scenecrf.utils._highs")
    res, rec = caught(get_inference("mip"), e)
    msg = messages(rec, InferenceFallbackWarning)
    assert len(msg) == 1 and "'mip'" in msg[0] and "highspy" in msg[0] \
        and "'scipy-milp'" in msg[0]
    assert res.info["backend"] == "scipy-milp" and res.optimal
    assert np.isclose(res.objective, brute_force(e))
    lp, rec = caught(get_inference("lp"), e)  # SciPy's HiGHS: needs no highspy
    assert lp.info["backend"] == "lp" and not messages(rec, InferenceFallbackWarning)
    with pytest.raises(ImportError):
        mip_module.WarmStartLP(e.edges, 5, 3)
    # the cutting plane's dual QP: projected gradient instead of HiGHS' QP solver
    np.testing.assert_allclose(solve_dual_qp(G, b, 1.0), with_highs, atol=1e-6)


# -- time limits ----------------------------------------------------------------------
def test_mip_time_limit_returns_the_best_labelling_with_a_warning():
    e = hard_energy()
    res, rec = caught(mip_module.solve_mip, e, time_limit=0.3)
    msg = messages(rec, InferenceTimeLimitWarning)
    assert not res.optimal and len(msg) == 1 and "time limit of 0.3 s" in msg[0]
    assert res.info["returned"] in ("incumbent", "seed")
    assert np.all(res.Y.sum(axis=1) == 1) and np.array_equal(res.labels, res.Y.argmax(1))
    # never worse than the graph-cut labelling it started from
    assert res.objective >= seed_score(e) - 1e-9
    assert np.isclose(res.objective, e.score(res.labels))


@pytest.mark.parametrize("incumbent", [None, "worse", "better"])
def test_mip_time_limit_with_or_without_an_incumbent(monkeypatch, incumbent):
    highspy = pytest.importorskip("highspy")

    e = small_energy(4, n=5, K=3)
    every = [np.array(y) for y in np.ndindex(*(3,) * 5)]
    best = max(every, key=e.score)
    worst = min(every, key=e.score)
    if incumbent == "better":
        # a poor starting labelling, which HiGHS' incumbent beats
        monkeypatch.setattr(mip_module, "_seed_labelling", lambda *a, **k: worst.copy())
    seed = mip_module._seed_labelling(e)
    labels = {None: None, "worse": worst, "better": best}[incumbent]

    def fake_model(c, A, lo, hi, integrality=None):
        x = None
        if labels is not None:  # the program's variables for these labels (no pruning)
            canon = e.canonical()
            (yi, yk), (ze, zl, zk) = mip_module.build_program(canon)[5]
            x = np.concatenate([labels[yi] == yk, (labels[canon.edges[ze, 0]] == zl)
                                & (labels[canon.edges[ze, 1]] == zk)]).astype(float)
        return FakeHighs(highspy.HighsModelStatus.kTimeLimit, x)

    monkeypatch.setattr(mip_module, "_highs_model", fake_model)
    res, rec = caught(mip_module.solve_mip, e, time_limit=5.0, prune=False)
    msg = messages(rec, InferenceTimeLimitWarning)
    assert not res.optimal and len(msg) == 1
    if incumbent == "better":
        assert res.info["returned"] == "incumbent" and np.array_equal(res.labels, best)
        assert "best incumbent" in msg[0]
    else:
        assert res.info["returned"] == "seed" and np.array_equal(res.labels, seed)
        assert ("no incumbent" if incumbent is None else "nothing better") in msg[0]


def test_a_highs_failure_falls_back_to_scipy(monkeypatch):
    highspy = pytest.importorskip("highspy")
    monkeypatch.setattr(mip_module, "_highs_model", lambda *a, **k: FakeHighs(
        highspy.HighsModelStatus.kSolveError))
    e = hard_energy(n=8, K=3, seed=2)  # the dual bound alone does not settle this one
    with pytest.raises(RuntimeError, match="HiGHS failed"):
        mip_module.solve_mip(e)
    res, rec = caught(get_inference("mip"), e)
    assert res.info["backend"] == "scipy-milp" and np.isclose(res.objective, brute_force(e))
    assert "kSolveError" in messages(rec, InferenceFallbackWarning)[0]


def test_pulp_time_limit_is_not_reported_as_optimal():
    pulp = pytest.importorskip("pulp")
    e = hard_energy()
    try:
        res, rec = caught(mip_module.solve_pulp, e, time_limit=0.3)
    except RuntimeError as exc:
        pytest.skip(f"PuLP's CBC is not usable here: {exc}")
    # CBC stopped by its limit is 'Optimal' to PuLP; the solution status tells
    assert not res.optimal
    assert len(messages(rec, InferenceTimeLimitWarning)) == 1
    assert res.info["returned"] in ("incumbent", "seed")
    assert res.objective >= seed_score(e) - 1e-9
    assert np.array_equal(res.labels, res.Y.argmax(1)) and np.all(res.Y.sum(axis=1) == 1)
    del pulp


def test_pulp_without_a_solution_returns_the_seed(monkeypatch):
    pulp = pytest.importorskip("pulp")

    def no_solution(self, solver=None, **kwargs):
        self.status, self.sol_status = pulp.LpStatusNotSolved, pulp.LpSolutionNoSolutionFound
        return self.status

    monkeypatch.setattr(pulp.LpProblem, "solve", no_solution)
    e = small_energy(6)
    res, rec = caught(mip_module.solve_pulp, e, time_limit=1.0)
    assert not res.optimal and res.info["returned"] == "seed"
    np.testing.assert_array_equal(res.labels, mip_module._seed_labelling(e))
    assert "no solution" in messages(rec, InferenceTimeLimitWarning)[0]
    # without a time limit it is a failure: the chain solves the scene instead
    with pytest.raises(RuntimeError, match="no solution"):
        mip_module.solve_pulp(e)
    res, rec = caught(get_inference("pulp"), e)
    assert res.info["backend"] == "mip" and np.isclose(res.objective, brute_force(e))


# -- the classifier -------------------------------------------------------------------
def fit(graphs, parts, backend, **kw):
    kw.setdefault("tol", 0.02)  # a few rounds fewer; still converged
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, train_inference=backend,
                                    inference="qpbo_complete", **kw)
    return caught(clf.fit, graphs)


@pytest.mark.parametrize("n_jobs", [None, 2])
def test_training_survives_a_scene_whose_inference_fails(graphs, n_jobs):
    g, parts = graphs
    train = g[:6]
    k, size = unique_size_scene(train)
    ref, _ = fit(train, parts, FailOn(-1), n_jobs=n_jobs)
    clf, rec = fit(train, parts, FailOn(size), n_jobs=n_jobs)
    # FailOn's answers (qpbo_complete's) are seldom proved optimal, so neither
    # fit need be certified; the failure must not change the training
    assert clf.converged_ == ref.converged_ and clf.n_iter_ == ref.n_iter_
    # qpbo_complete, the scene's fallback, is what FailOn runs on the others:
    # the training is the same as without the failure
    np.testing.assert_array_equal(clf.coef_, ref.coef_)
    assert ref.inference_failures_ == []
    fails = clf.inference_failures_
    assert len(fails) == clf.n_iter_  # one per round, none lost in the workers
    assert [f["iteration"] for f in fails] == list(range(1, clf.n_iter_ + 1))
    assert {(f["scene"], f["backend"], f["fallback"]) for f in fails} == \
        {(k, "FailOn", "qpbo_complete")}
    assert fails[0]["error"] == f"RuntimeError: solver crashed on a {size}-node scene"
    msg = messages(rec, InferenceFallbackWarning)
    first = [m for m in msg if "while learning (round 1)" in m]
    assert len(first) == 1 and f"scene {k} " in first[0] and "'FailOn'" in first[0] \
        and "solver crashed" in first[0]
    assert any(f"failed {clf.n_iter_} times" in m and "inference_failures_" in m
               for m in msg)


def test_ground_truth_is_the_last_resort(graphs, monkeypatch):
    g, parts = graphs
    train = g[:6]
    k, size = unique_size_scene(train)
    real = inference_module._BACKENDS["qpbo_complete"]

    def also_fails(energy, **kwargs):
        if energy.unary.shape[0] == size:
            raise RuntimeError("graph cut failed too")
        return real(energy, **kwargs)

    monkeypatch.setitem(inference_module._BACKENDS, "qpbo_complete", also_fails)
    clf, rec = fit(train, parts, FailOn(size))
    # a scene answered by its ground truth is proved nothing about: no certificate
    assert not clf.converged_
    fails = clf.inference_failures_
    assert [f["backend"] for f in fails[:2]] == ["FailOn", "qpbo_complete"]
    assert [f["fallback"] for f in fails[:2]] == ["qpbo_complete", "ground truth"]
    assert all(f["scene"] == k for f in fails)
    assert any("ground-truth labelling" in m for m in messages(rec, InferenceFallbackWarning))
    monkeypatch.undo()
    # the other scenes still teach the model: it labels held-out scenes well
    assert clf.score(g[6:]) > 0.8


def test_training_stops_when_every_scene_fails(graphs, monkeypatch):
    g, parts = graphs

    def broken(energy, **kwargs):
        raise RuntimeError("no solver works")

    monkeypatch.setitem(inference_module._BACKENDS, "qpbo_complete", broken)
    with pytest.raises(RuntimeError, match="failed on every scene in round 1"):
        fit(g[:4], parts, broken)


def test_a_failing_warm_started_lp_falls_back_to_a_cold_one(graphs, monkeypatch):
    g, parts = graphs
    train = g[:6]
    k, size = unique_size_scene(train)
    real = training_module.WarmStartLP

    class FlakyLP(real):
        def solve(self, energy, **kwargs):
            if energy.unary.shape[0] == size:
                raise RuntimeError("HiGHS crashed")
            return super().solve(energy, **kwargs)

    monkeypatch.setattr(training_module, "WarmStartLP", FlakyLP)
    clf, rec = fit(train, parts, "lp")
    fails = clf.inference_failures_
    assert fails and {(f["scene"], f["backend"], f["fallback"]) for f in fails} == \
        {(k, "lp (warm-started HiGHS)", "lp")}
    assert clf.converged_ and clf.score(g[6:]) > 0.8


@pytest.mark.parametrize("n_jobs", [None, 2])
def test_prediction_falls_back_on_a_failing_scene(graphs, n_jobs):
    g, parts = graphs
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts,
                                    train_inference="qpbo_complete").fit(g[:6])
    test = g[2:]
    _, size = unique_size_scene(test)
    bad = [i for i, s in enumerate(test) if s.n_nodes == size]
    ref = clf.predict(test, inference="qpbo_complete")
    clf.set_params(n_jobs=n_jobs)
    pred, rec = caught(clf.predict, test, inference=FailOn(size))
    for a, b in zip(pred, ref):
        np.testing.assert_array_equal(a, b)
    msg = messages(rec, InferenceFallbackWarning)
    assert len(msg) == 1 and "while predicting" in msg[0] and "'FailOn'" in msg[0]
    assert f"scene {bad[0]} " in msg[0]


def test_prediction_last_resort_is_the_unary_argmax(graphs, monkeypatch):
    g, parts = graphs
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts,
                                    train_inference="qpbo_complete").fit(g[:6])

    def broken(energy, **kwargs):
        raise RuntimeError("nothing works")

    for name in ("mip", "qpbo_complete"):
        monkeypatch.setitem(inference_module._BACKENDS, name, broken)
    monkeypatch.setitem(inference_module._FALLBACK_BACKENDS, "scipy-milp", broken)
    pred, rec = caught(clf.predict, g[6:])
    unary = [clf.classes_[e.unary.argmax(axis=1)] for e in clf.energies(g[6:])]
    for a, b in zip(pred, unary):
        np.testing.assert_array_equal(a, b)
    assert any("unary scores alone" in m for m in messages(rec, InferenceFallbackWarning))


def test_warnings_of_worker_processes_reach_the_caller(graphs):
    g, parts = graphs
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, inference=WarnsTimeLimit(),
                                    train_inference="qpbo_complete", n_jobs=2).fit(g[:4])
    _, rec = caught(clf.predict, g[4:])
    msg = messages(rec, InferenceTimeLimitWarning)
    assert {f"stopped on a {s.n_nodes}-node scene" for s in g[4:]} == set(msg)
