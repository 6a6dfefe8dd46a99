"""How fast the structural-SVM learners are, on the frozen benchmark graphs.

    python benchmarks/learning_speed.py [--sections shared,node_only,scaling,plot]
        [--bench ../shared/bench/ssvm_graphs.npz] [--data ../shared/data/cornell]
        [--learners auto,bcfw] [--pystruct-C 0.1] [--pystruct-tol 0.01] [--max-iter N]
        [--node-C 0.01,1,100] [--scaling-sizes 100,1000] [--noise 0.05] [--random-state 0]
        [--fit-timeout SECONDS] [--plot learning_gap.png] [--json out.json]

The graphs are ``ssvm_graphs.npz`` (``shared/bench/README.md``: 40 scenes, 30 for training
and 10 for testing, 56 node and 11 edge features whose last columns are a constant bias,
17 classes).  As in ``pystruct_comparison.py`` the constant columns are dropped when the
graphs are read: this package appends its own constant to the node and to the edge
features, so that the model is pystruct's ``EdgeFeatureGraphCRF`` on the file's features
(``potentials="non_associative", edge_scale=1.0``), not one with two bias columns.

**C and tol.**  pystruct minimises ``1/2 |w|^2 + C_p n xi`` with the slack over the mean
Hamming loss; this package ``1/2 |w|^2 + C xi`` over the mean share of wrong segments: with
``n`` training scenes of ``N`` segments on average, ``C = C_p n / N`` and ``tol = tol_p / N``
(:func:`pystruct_to_ours`; on the frozen graphs ``C = 0.0626``, ``tol = 2.09e-4`` for pystruct's
``C = 0.1, tol = 0.01``).  The node-only model is a Crammer-Singer SVM; for scenes of one size
``N`` it is ``LinearSVC(multi_class="crammer_singer", C=C N / n)`` (:func:`ours_to_liblinear`),
and exactly, for any sizes, the rescaled problem of
:func:`sklearn_scenecrf.learning._crammer_singer.liblinear_problem` (rows ``x_j / m_j``,
``sample_weight = c_j m_j``, ``C=1``), which is what the ``node_only`` section fits.

**Sections** (``--sections``, comma-separated; all by default):

``shared``
    For each ``--learners`` entry, ``ParsimoniousMRFClassifier(potentials="non_associative",
    edge_scale=1.0, C, tol, learner=...)`` with every other parameter at its default, on the
    30 training scenes: fit seconds, ``n_iter_``, ``converged_``, ``duality_gap_``, test
    accuracy (``score`` on the 10 test scenes), milliseconds of loss-augmented inference per
    scene-call (``inference_seconds_`` over the scene-calls the history counts), and the fit
    time as a multiple of ``LinearSVC(C=0.1, dual=True)``'s on the stacked node features
    (median of ``--repeat`` fits in the same run; ``dual=True`` is the setting of the
    reference figures, liblinear's dual running to its 1000-iteration cap, about 1 s).  Then
    the batched expansion oracle alone (``sklearn_scenecrf.learning.ExpansionOracle``) on the
    training scenes at the learned weights: milliseconds per scene, the first call (no warm
    start) and the median over ``--oracle-repeat`` calls; pystruct's qpbo oracle took 7.2 ms.
    pystruct's figures from the README are printed for reference (OneSlackSSVM + qpbo
    15.2 - 19.8 s, 11.6x LinearSVC there), with the target of half of that, 5.8x LinearSVC.
``node_only``
    ``potentials="node_only"`` (the exact Crammer-Singer solver) for every ``--node-C`` on the
    frozen graphs' node features, and on the Cornell home scenes' fold 1 (binned as Table 1
    bins them, ``sklearn_scenecrf.experiments.binned``) when ``--data`` is given, against
    liblinear's Crammer-Singer on the same problem: seconds, ratio, test accuracy, both
    primal objectives, and whether the test predictions change between the C values.
``scaling``
    The default learner on ``--scaling-sizes`` scenes generated from the 30 training scenes
    (drawn with replacement, every node and edge feature perturbed by Gaussian noise of
    ``--noise`` times its column's standard deviation, seeded by ``--random-state``), at the
    same C and tol: both fit times and their ratio (target: at most 12 for 10 times the
    scenes).
``plot``
    The gap (the certified gap where the round certified, otherwise the gap the learner
    reports, or the objective minus the best dual) against seconds for the learners of
    ``shared`` (fitted here if ``shared`` was not asked for), as a PNG at ``--plot``.

``--fit-timeout`` stops any fit that runs longer (SIGALRM; the row then says so).  Tables
go to stdout, progress to stderr; ``--json`` writes every figure.  A missing benchmark
file is an error (exit status 1, one line on stderr).
"""

import argparse
import io
import json
import os
import signal
import sys
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BENCH = ROOT.parent / "shared" / "bench" / "ssvm_graphs.npz"
SECTIONS = ("shared", "node_only", "scaling", "plot")
DEFAULT_PYSTRUCT_C = 0.1
DEFAULT_PYSTRUCT_TOL = 0.01
LINEARSVC_C = 0.1
#: pystruct's figures on the frozen graphs (shared/bench/README.md, 2 cores).
REFERENCE = {"pystruct_qpbo_fit_seconds": (15.2, 19.8), "pystruct_qpbo_iterations": (68, 93),
             "pystruct_qpbo_test_accuracy": (0.892, 0.898), "pystruct_qpbo_x_linearsvc": 11.6,
             "pystruct_qpbo_oracle_ms": 7.2, "linearsvc_fit_seconds": 1.3,
             "linearsvc_test_accuracy": 0.659, "target_x_linearsvc": 5.8,
             "target_scaling_ratio": 12.0}


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def ParsimoniousMRFClassifier(**params):  # noqa: N802 - imported late: --help stays fast
    from sklearn_scenecrf import ParsimoniousMRFClassifier as Estimator

    return Estimator(**params)


def SceneGraph(*args, **kwargs):  # noqa: N802
    from sklearn_scenecrf import SceneGraph as Graph

    return Graph(*args, **kwargs)


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def pystruct_to_ours(C_pystruct, tol_pystruct, n_scenes, mean_segments):
    """pystruct's ``(C, tol)`` as this package's: ``(C n / N, tol / N)``."""
    return C_pystruct * n_scenes / mean_segments, tol_pystruct / mean_segments


def ours_to_liblinear(C_ours, n_scenes, mean_segments):
    """``LinearSVC(multi_class="crammer_singer")``'s C for the node-only model: ``C N / n``.

    Exact for scenes of one size ``N``: our slack of a segment of a scene of ``N_i`` segments
    weighs ``C / (n N_i)``, liblinear's ``C_liblinear`` per row, and our weights are
    liblinear's divided by ``N``.  For scenes of different sizes use
    :func:`sklearn_scenecrf.learning._crammer_singer.liblinear_problem`.
    """
    return C_ours * mean_segments / n_scenes


class FitTimeout(BaseException):
    """Not an Exception: the classifier's inference fallbacks catch every Exception of a
    backend (and would carry on with the next one), as they let KeyboardInterrupt through."""


@contextmanager
def time_limit(seconds):
    """Raise :class:`FitTimeout` after ``seconds`` (main thread on Unix only; else no limit)."""
    usable = (seconds and hasattr(signal, "SIGALRM")
              and __import__("threading").current_thread()
              is __import__("threading").main_thread())
    if not usable:
        yield
        return

    def stop(signum, frame):
        raise FitTimeout(f"stopped after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _constant(a):
    return a.shape[1] > 0 and len(a) > 0 and np.all(a[:, -1] == a[0, -1])


def load_bench(path):
    """The frozen graphs as SceneGraphs (constant columns dropped): ``(train, test)``."""
    d = np.load(path)
    graphs = []
    for k in range(int(d["n"])):
        nf, e, ef, y = d[f"nf_{k}"], d[f"e_{k}"], d[f"ef_{k}"], d[f"y_{k}"]
        # the package appends its own constant to node and edge features
        nf = nf[:, :-1] if _constant(nf) else nf
        ef = ef[:, :-1] if _constant(ef) else ef
        graphs.append(SceneGraph(nf, edges=e, edge_features={"f": ef}, labels=y,
                                 scene_id=f"scene {k}"))
    return ([graphs[i] for i in d["train_idx"]], [graphs[i] for i in d["test_idx"]])


def problem(train, C_pystruct=DEFAULT_PYSTRUCT_C, tol_pystruct=DEFAULT_PYSTRUCT_TOL):
    n, N = len(train), float(np.mean([g.n_nodes for g in train]))
    C, tol = pystruct_to_ours(C_pystruct, tol_pystruct, n, N)
    return {"n_scenes": n, "mean_segments": N, "C_pystruct": C_pystruct,
            "tol_pystruct": tol_pystruct, "C": C, "tol": tol}


def _load():
    """The 1-minute load average (None where the system has none): timings need it."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def _fmt(v, spec=".3g", none="-"):
    if v is None:
        return none
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, float) and not np.isfinite(v):
        return "nan" if np.isnan(v) else str(v)
    return format(v, spec)


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (float, np.floating)):
        o = float(o)
        return o if np.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if o is None or isinstance(o, (str, int)):
        return o
    return repr(o)


def _atomic_write(path, write):
    from sklearn_scenecrf.utils._atomic import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        write(tmp)


def _history(clf):
    """The training history, trimmed to the figures worth keeping (JSON and plot)."""
    keep = ("iter", "oracle", "objective", "gap", "certified_gap", "certified", "dual",
            "seconds", "n_calls", "violation")
    return [{k: h[k] for k in keep if k in h} for h in getattr(clf, "training_history_", None)
            or []]


def scene_calls(clf, n_scenes):
    """Scenes the oracles were asked about during the fit, as far as the history tells."""
    hist = getattr(clf, "training_history_", None) or []
    if not hist:
        return None
    if "n_calls" in hist[-1]:  # BCFW: cumulative count
        return int(hist[-1]["n_calls"])
    if "oracle" in hist[0]:  # 1-slack: every round asks all the scenes
        return len(hist) * n_scenes
    return None


# ----------------------------------------------------------------------------------------
# LinearSVC yardstick
# ----------------------------------------------------------------------------------------
def _stack(graphs):
    return (np.vstack([np.hstack([g.node_features, np.ones((g.n_nodes, 1))]) for g in graphs]),
            np.concatenate([np.asarray(g.labels) for g in graphs]))


def linearsvc_yardstick(train, test, repeat=3):
    """``LinearSVC(C=0.1, dual=True)`` on the stacked node features (constant included)."""
    from sklearn.svm import LinearSVC

    A, b = _stack(train)
    At, bt = _stack(test)
    times, cpu = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # liblinear's convergence warning (it hits its cap)
        for _ in range(max(1, int(repeat))):
            t, c = time.perf_counter(), time.process_time()
            svc = LinearSVC(C=LINEARSVC_C, dual=True).fit(A, b)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    return {"fit_seconds": float(np.median(times)), "fit_seconds_each": times,
            "fit_cpu_seconds": float(np.median(cpu)),
            "n_iter": int(np.max(svc.n_iter_)),
            "test_accuracy": float(np.mean(svc.predict(At) == bt))}


# ----------------------------------------------------------------------------------------
# the batched expansion oracle alone
# ----------------------------------------------------------------------------------------
def expansion_oracle_ms(clf, train, repeat=5, kind="expansion"):
    """Milliseconds per scene of a batched oracle at ``coef_``.

    ``kind``: ``"expansion"`` (:class:`~sklearn_scenecrf.learning.ExpansionOracle`) or
    ``"mplp"`` (:class:`~sklearn_scenecrf.learning.MPLPOracle`, the default's cheap oracle,
    at the classifier's ``tol``).  ``first_ms``: the first call of a fresh oracle (no last
    answer or messages to start from); ``median_ms``: the median of ``repeat`` calls (later
    calls start from the last answer, as in learning); ``max_ms``: the slowest call.  A
    throw-away call compiles the kernels first.
    """
    from sklearn_scenecrf.learning import ExpansionOracle, MPLPOracle

    def make(jfm, preps, lu, lc):
        if kind == "mplp":
            return MPLPOracle(jfm, preps, lu, lc, atol=0.25 * clf.tol)
        return ExpansionOracle(jfm, preps, lu, lc)

    jfm = getattr(clf, "feature_map_", None)
    if jfm is None or not getattr(jfm, "blocks", None):
        return {"error": "no pairwise feature map (node-only model?)"}
    try:
        preps = [jfm.prepare(g) for g in train]
        Ys = clf._encode([np.asarray(g.labels) for g in train])
        lu, lc = clf._loss_terms(Ys)
        w = np.asarray(clf.coef_, dtype=float)
        make(jfm, preps[:1], lu[:1], lc[:1])(w)  # compile / warm up
        oracle = make(jfm, preps, lu, lc)
        n = len(preps)
        times, losses = [], []
        for _ in range(max(1, int(repeat))):
            t = time.perf_counter()
            ans = oracle(w)
            times.append(time.perf_counter() - t)
            losses.append(float(np.mean(ans.loss)))
        return {"first_ms": 1000.0 * times[0] / n,
                "median_ms": 1000.0 * float(np.median(times)) / n,
                "max_ms": 1000.0 * float(np.max(times)) / n,
                "calls": len(times), "scenes": n, "mean_loss": losses[-1]}
    except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not crash
        return {"error": f"{type(exc).__name__}: {exc}"}


# ----------------------------------------------------------------------------------------
# section 1: the shared problem
# ----------------------------------------------------------------------------------------
def captured_log(stream):
    """Copy the package's INFO log records to ``stream`` (nothing when None)."""
    from contextlib import nullcontext

    from sklearn_scenecrf.utils._progress import log_records_to

    return nullcontext() if stream is None else log_records_to(stream)


def fit_structured(train, test, C, tol, learner, max_iter=None, fit_timeout=None,
                   score=True):
    """One ``non_associative`` fit: its figures and the fitted classifier (None on error).

    With ``fit_timeout`` the learner's per-round log records (``verbose=2``, which changes
    nothing else) are captured, so that a stopped fit still shows how far it got
    (``progress``).
    """
    kw = {} if max_iter is None else {"max_iter": int(max_iter)}
    if fit_timeout:
        kw["verbose"] = 2
    clf = ParsimoniousMRFClassifier(potentials="non_associative", edge_scale=1.0, C=C,
                                    tol=tol, learner=learner, **kw)
    row = {"learner": learner}
    progress = io.StringIO()
    t, c = time.perf_counter(), time.process_time()
    try:
        with warnings.catch_warnings(), time_limit(fit_timeout), \
                captured_log(progress if fit_timeout else None):
            warnings.simplefilter("ignore")
            clf.fit(train)
    except FitTimeout as exc:
        row.update(fit_seconds=time.perf_counter() - t, fit_cpu_seconds=time.process_time() - c,
                   timed_out=True, error=str(exc),
                   progress=progress.getvalue().strip().splitlines()[-5:])
        return row, None
    except Exception as exc:  # noqa: BLE001
        row.update(fit_seconds=time.perf_counter() - t, error=f"{type(exc).__name__}: {exc}",
                   progress=progress.getvalue().strip().splitlines()[-5:])
        return row, None
    wall = time.perf_counter() - t
    cpu = time.process_time() - c
    calls = scene_calls(clf, len(train))
    inf_s = getattr(clf, "inference_seconds_", None)
    gap = getattr(clf, "duality_gap_", None)
    missing = [a for a in ("converged_", "duality_gap_", "n_iter_", "training_history_",
                           "fit_seconds_", "inference_seconds_", "oracles_", "learner_")
               if not hasattr(clf, a)]
    row.update(
        fit_seconds=wall, fit_cpu_seconds=cpu,
        fit_seconds_attr=getattr(clf, "fit_seconds_", None),
        n_iter=getattr(clf, "n_iter_", None), converged=getattr(clf, "converged_", None),
        duality_gap=None if gap is None else float(gap), C_tol=C * tol,
        inference_seconds=inf_s, scene_calls=calls,
        oracle_ms=(1000.0 * inf_s / calls if inf_s is not None and calls else None),
        oracles=list(getattr(clf, "oracles_", None) or []),
        learner_used=type(getattr(clf, "learner_", None)).__name__
        if not isinstance(getattr(clf, "learner_", None), str) else clf.learner_,
        rounds_per_oracle=_rounds_per_oracle(clf), history=_history(clf),
        missing_attributes=missing, timed_out=False)
    if score:
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            row["test_accuracy"] = float(clf.score(test))
        row["predict_ms_per_scene"] = 1000.0 * (time.perf_counter() - t) / max(1, len(test))
    return row, clf


def _rounds_per_oracle(clf):
    hist = getattr(clf, "training_history_", None) or []
    names = list(getattr(clf, "oracles_", None) or [])
    out = {}
    for h in hist:
        k = h.get("oracle")
        if k is None:
            continue
        name = names[k] if isinstance(k, (int, np.integer)) and k < len(names) else str(k)
        out[name] = out.get(name, 0) + 1
    return out


def warm_up(train, test, learners, C, tol):
    """A few rounds of every learner on three scenes: numba compiles (or loads) its kernels
    here, not inside the timed fits."""
    t = time.perf_counter()
    for learner in learners:
        fit_structured(train[:3], test[:1], C, tol, learner, max_iter=3, score=False)
    return time.perf_counter() - t


def run_shared(train, test, learners=("auto", "bcfw"), C_pystruct=DEFAULT_PYSTRUCT_C,
               tol_pystruct=DEFAULT_PYSTRUCT_TOL, max_iter=None, repeat=3, oracle_repeat=5,
               fit_timeout=None, warmup=True):
    prob = problem(train, C_pystruct, tol_pystruct)
    if warmup:
        secs = warm_up(train, test, learners, prob["C"], prob["tol"])
        log(f"[shared] warm-up (compiling) took {secs:.1f} s")
    log(f"[shared] {prob['n_scenes']} training scenes, {prob['mean_segments']:.1f} segments on "
        f"average: C = {prob['C']:.4g}, tol = {prob['tol']:.3g} (pystruct C = {C_pystruct}, "
        f"tol = {tol_pystruct})")
    log("[shared] LinearSVC yardstick ...")
    svc = linearsvc_yardstick(train, test, repeat)
    log(f"[shared] LinearSVC(C={LINEARSVC_C}, dual=True): {svc['fit_seconds']:.3f} s")
    rows = []
    for learner in learners:
        log(f"[shared] fitting learner={learner!r} ...")
        row, clf = fit_structured(train, test, prob["C"], prob["tol"], learner, max_iter,
                                  fit_timeout)
        row["x_linearsvc"] = row["fit_seconds"] / svc["fit_seconds"]
        if clf is not None:
            log(f"[shared]   {row['fit_seconds']:.1f} s, {row['n_iter']} rounds, converged "
                f"{row['converged']}; timing the expansion oracle ...")
            row["expansion_oracle"] = expansion_oracle_ms(clf, train, oracle_repeat)
            row["mplp_oracle"] = expansion_oracle_ms(clf, train, oracle_repeat, "mplp")
        else:
            log(f"[shared]   no model: {row.get('error')}")
        row["load_average"] = _load()
        rows.append(row)
    # the second yardstick after the fits: the load may have changed meanwhile
    svc_after = linearsvc_yardstick(train, test, repeat)
    return {"problem": prob, "linearsvc": svc, "linearsvc_after": svc_after, "rows": rows,
            "reference": REFERENCE}


def format_shared(res):
    p, svc = res["problem"], res["linearsvc"]
    base = svc["fit_seconds"]
    out = [f"\n## shared: frozen graphs, potentials=non_associative, edge_scale=1, "
           f"C={p['C']:.4g}, tol={p['tol']:.3g} (pystruct C={p['C_pystruct']}, "
           f"tol={p['tol_pystruct']}; n={p['n_scenes']}, N={p['mean_segments']:.1f})"]
    rows = []
    for r in res["rows"]:
        exp = r.get("expansion_oracle") or {}
        rows.append([
            r["learner"] + (f" ({r['learner_used']})" if r.get("learner_used") else ""),
            (">" if r.get("timed_out") else "") + _fmt(r["fit_seconds"], ".1f"),
            _fmt(r.get("fit_cpu_seconds"), ".1f"),
            (">" if r.get("timed_out") else "") + _fmt(r.get("x_linearsvc"), ".1f"),
            _fmt(r.get("n_iter"), "d"), _fmt(r.get("converged")),
            _fmt(r.get("duality_gap"), ".3g") + f" (C*tol {p['C'] * p['tol']:.3g})",
            _fmt(r.get("test_accuracy"), ".3f"), _fmt(r.get("oracle_ms"), ".2f"),
            _fmt(exp.get("first_ms"), ".2f") + " / " + _fmt(exp.get("median_ms"), ".2f"),
            _fmt((r.get("mplp_oracle") or {}).get("first_ms"), ".2f") + " / "
            + _fmt((r.get("mplp_oracle") or {}).get("median_ms"), ".2f"),
            ", ".join(f"{k}: {v}" for k, v in (r.get("rounds_per_oracle") or {}).items())
            or r.get("error", "-")])
    rows.append([f"LinearSVC(C={LINEARSVC_C}, dual=True), node only", _fmt(base, ".3f"),
                 _fmt(svc.get("fit_cpu_seconds"), ".3f"), "1",
                 _fmt(svc["n_iter"], "d"), "-", "-", _fmt(svc["test_accuracy"], ".3f"), "-",
                 "-", "-", f"median of {len(svc['fit_seconds_each'])}; after the fits: "
                 f"{res['linearsvc_after']['fit_seconds']:.3f} s"])
    ref = res["reference"]
    lo, hi = ref["pystruct_qpbo_fit_seconds"]
    rows.append(["pystruct OneSlackSSVM + qpbo (README)", f"{lo} - {hi}", "-",
                 f"{ref['pystruct_qpbo_x_linearsvc']}", "68 - 93", "-", "-", "0.892 - 0.898",
                 f"{ref['pystruct_qpbo_oracle_ms']}", "-", "-",
                 f"its LinearSVC: {ref['linearsvc_fit_seconds']} s, "
                 f"{ref['linearsvc_test_accuracy']}"])
    rows.append(["target: half of pystruct", f"{ref['target_x_linearsvc'] * base:.1f} here", "-",
                 f"{ref['target_x_linearsvc']}", "-", "-", "-", "-", "-", "-", "-", "-"])
    out.append(_table(["learner", "fit s", "cpu s", "x LinearSVC", "n_iter", "certified",
                       "duality gap", "test acc", "oracle ms/scene-call",
                       "expansion oracle ms/scene (first / median)",
                       "MPLP oracle ms/scene (first / median)", "rounds per oracle"],
                      rows))
    for r in res["rows"]:
        if r.get("progress"):
            out.append(f"({r['learner']}: {r.get('error')}; its last progress lines:)")
            out += [f"    {line}" for line in r["progress"]]
    missing = sorted({a for r in res["rows"] for a in r.get("missing_attributes", [])})
    if missing:
        out.append(f"(attributes missing from the fitted classifier: {', '.join(missing)})")
    loads = [r.get("load_average") for r in res["rows"] if r.get("load_average") is not None]
    out.append("(oracle ms/scene-call: inference_seconds_ over the scene-calls the history "
               "counts, all oracles together; x LinearSVC: fit seconds over LinearSVC's in "
               "this run; cpu s: process CPU time of the fit"
               + (f"; 1-min load average after the fits: "
                  f"{', '.join(f'{v:.1f}' for v in loads)} on {os.cpu_count()} CPUs"
                  if loads else "") + ")")
    return "\n".join(out)


# ----------------------------------------------------------------------------------------
# section 2: node only
# ----------------------------------------------------------------------------------------
def node_problem(graphs, classes, C):
    """The classifier's node-only problem: rows (constant appended), classes, margins, weights."""
    X = np.vstack([np.hstack([g.node_features, np.ones((g.n_nodes, 1))]) for g in graphs])
    y = np.concatenate([np.searchsorted(classes, np.asarray(g.labels)) for g in graphs])
    margin = np.concatenate([np.full(g.n_nodes, 1.0 / g.n_nodes) for g in graphs])
    weight = np.full(len(y), C / len(graphs))
    return X, y, margin, weight


def _node_graphs(graphs):
    return [SceneGraph(g.node_features, labels=g.labels, scene_id=g.scene_id) for g in graphs]


def node_only_on(name, train, test, C_grid, max_iter=None, fit_timeout=None):
    """Our exact node-only solver against liblinear's Crammer-Singer on the same problem."""
    from sklearn.svm import LinearSVC

    from sklearn_scenecrf.learning._crammer_singer import liblinear_problem, objectives

    train, test = _node_graphs(train), _node_graphs(test)
    classes = np.unique(np.concatenate([np.asarray(g.labels) for g in train]))
    K = len(classes)
    Xt, yt_lab = _stack(test)
    n, N = len(train), float(np.mean([g.n_nodes for g in train]))
    rows, preds = [], {"ours": [], "liblinear": []}
    with warnings.catch_warnings():  # numba compiles (or loads) the solver here, untimed
        warnings.simplefilter("ignore")
        ParsimoniousMRFClassifier(potentials="node_only", C=1.0, max_iter=2).fit(train[:2])
    for C in C_grid:
        log(f"[node_only] {name}: C = {C:g} ...")
        kw = {} if max_iter is None else {"max_iter": int(max_iter)}
        clf = ParsimoniousMRFClassifier(potentials="node_only", C=C, **kw)
        row = {"data": name, "C": C, "C_liblinear_equal_sizes": ours_to_liblinear(C, n, N)}
        t = time.perf_counter()
        try:
            with warnings.catch_warnings(), time_limit(fit_timeout):
                warnings.simplefilter("ignore")
                clf.fit(train)
        except (FitTimeout, Exception) as exc:  # noqa: BLE001 - reported in the table
            row.update(ours_seconds=time.perf_counter() - t,
                       error=f"{type(exc).__name__}: {exc}")
            rows.append(row)
            continue
        row["ours_seconds"] = time.perf_counter() - t
        X, y, margin, weight = node_problem(train, clf.classes_, C)
        W = np.asarray(clf.coef_, dtype=float).reshape(K, -1)
        p_ours = clf.classes_[np.argmax(Xt @ W.T, axis=1)]
        gap = getattr(clf, "duality_gap_", None)
        row.update(
            ours_converged=getattr(clf, "converged_", None),
            ours_n_iter=getattr(clf, "n_iter_", None),
            ours_gap=None if gap is None else float(gap),
            ours_learner=getattr(clf, "learner_", None) if isinstance(
                getattr(clf, "learner_", None), str) else type(getattr(clf, "learner_",
                                                                       None)).__name__,
            ours_objective=float(objectives(X, y, margin, weight, W=W)[0]),
            ours_test_accuracy=float(np.mean(p_ours == yt_lab)))
        # liblinear on the rescaled rows: the same optimum
        Xs, ys, sw = liblinear_problem(X, y, margin, weight)
        svc = LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=1.0)
        t = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            svc.fit(Xs, ys, sample_weight=sw)
        row["liblinear_seconds"] = time.perf_counter() - t
        Wl = np.zeros_like(W)
        present = svc.classes_.astype(int)
        if len(present) == 2:
            Wl[present[1]], Wl[present[0]] = svc.coef_[0] / 2, -svc.coef_[0] / 2
        else:
            Wl[present] = svc.coef_
        p_lib = clf.classes_[np.argmax(Xt @ Wl.T, axis=1)]
        row.update(
            liblinear_n_iter=int(np.max(svc.n_iter_)),
            liblinear_warned=any("converge" in str(w.message).lower() for w in caught),
            liblinear_objective=float(objectives(X, y, margin, weight, W=Wl)[0]),
            liblinear_test_accuracy=float(np.mean(p_lib == yt_lab)),
            ratio=row["ours_seconds"] / row["liblinear_seconds"],
            predictions_agree=float(np.mean(p_ours == p_lib)))
        preds["ours"].append(p_ours)
        preds["liblinear"].append(p_lib)
        rows.append(row)
    differ = {k: (None if len(v) < 2 else
                  bool(any(np.any(v[0] != q) for q in v[1:]))) for k, v in preds.items()}
    changed = {k: (None if len(v) < 2 else
                   [float(np.mean(v[0] != q)) for q in v[1:]]) for k, v in preds.items()}
    return {"data": name, "n_scenes": n, "mean_segments": N, "n_classes": K, "rows": rows,
            "predictions_differ_across_C": differ,
            "share_changed_vs_first_C": changed}


def cornell_fold1(data):
    """The Cornell home scenes' fold 1, node features binned as Table 1 bins them."""
    from sklearn_scenecrf.datasets import load_cornell
    from sklearn_scenecrf.experiments import binned, feature_columns, raw_graphs

    bunch = load_cornell(data, "home", edge_features="file")
    if bunch.raw is None or not bunch.folds:
        raise ValueError(f"{data}: no raw home node features or no fold files")
    graphs = raw_graphs(bunch)
    cols = feature_columns(bunch.raw.feature_names, "image+shape")
    tr, te = bunch.folds[0]
    gb, _ = binned(graphs, cols, tr)
    return [gb[i] for i in tr], [gb[i] for i in te]


def run_node_only(train, test, C_grid=(0.01, 1.0, 100.0), data=None, max_iter=None,
                  fit_timeout=None):
    out = [node_only_on("frozen graphs", train, test, C_grid, max_iter, fit_timeout)]
    if data is not None:
        try:
            ctr, cte = cornell_fold1(data)
        except Exception as exc:  # noqa: BLE001
            log(f"[node_only] Cornell skipped: {type(exc).__name__}: {exc}")
            out.append({"data": "Cornell home fold 1", "error": f"{type(exc).__name__}: {exc}",
                        "rows": []})
        else:
            out.append(node_only_on("Cornell home fold 1", ctr, cte, C_grid, max_iter,
                                    fit_timeout))
    return {"datasets": out}


def format_node_only(res):
    out = ["\n## node_only: exact Crammer-Singer (ours) against LinearSVC(crammer_singer) on "
           "the same problem"]
    for d in res["datasets"]:
        if "error" in d:
            out.append(f"\n{d['data']}: {d['error']}")
            continue
        out.append(f"\n{d['data']}: n={d['n_scenes']} training scenes, "
                   f"N={d['mean_segments']:.1f}, K={d['n_classes']}")
        rows = []
        for r in d["rows"]:
            if "error" in r:
                rows.append([_fmt(r["C"], "g"), r["error"]] + ["-"] * 11)
                continue
            rows.append([
                _fmt(r["C"], "g"), _fmt(r["C_liblinear_equal_sizes"], ".3g"),
                _fmt(r["ours_seconds"], ".3f"), _fmt(r["ours_converged"]),
                _fmt(r["ours_n_iter"], "d"), _fmt(r["ours_gap"], ".3g"),
                _fmt(r["ours_test_accuracy"], ".3f"),
                _fmt(r["liblinear_seconds"], ".3f")
                + (" (max_iter hit)" if r["liblinear_warned"] else ""),
                _fmt(r["liblinear_test_accuracy"], ".3f"), _fmt(r["ratio"], ".2f"),
                _fmt(r["ours_objective"], ".6g"), _fmt(r["liblinear_objective"], ".6g"),
                _fmt(r["predictions_agree"], ".3f")])
        out.append(_table(["C", "C liblinear (equal sizes)", "ours s", "certified", "epochs",
                           "gap", "ours acc", "liblinear s", "liblinear acc",
                           "ours / liblinear", "ours objective", "liblinear objective",
                           "same predictions"], rows))
        diff = d["predictions_differ_across_C"]
        ch = d["share_changed_vs_first_C"]
        out.append(f"test predictions differ between the C values: ours {_fmt(diff['ours'])} "
                   f"(share changed against C={d['rows'][0]['C']:g}: {ch['ours']}), "
                   f"liblinear {_fmt(diff['liblinear'])} ({ch['liblinear']})")
    return "\n".join(out)


# ----------------------------------------------------------------------------------------
# section 3: scaling
# ----------------------------------------------------------------------------------------
def generate_graphs(train, n_scenes, noise=0.05, random_state=0):
    """``n_scenes`` graphs drawn from ``train`` with replacement, features perturbed.

    Every node and edge feature gets Gaussian noise of ``noise`` times its column's standard
    deviation over ``train`` (constant columns stay constant); edges and labels are kept.
    """
    rng = np.random.default_rng(random_state)
    sn = np.vstack([g.node_features for g in train]).std(axis=0)
    types = sorted(train[0].edge_features)
    se = {t: np.vstack([g.edge_features[t] for g in train]).std(axis=0) for t in types}
    out = []
    for q, i in enumerate(rng.integers(0, len(train), n_scenes)):
        g = train[i]
        nf = g.node_features + noise * sn * rng.standard_normal(g.node_features.shape)
        ef = {t: g.edge_features[t] + noise * se[t] * rng.standard_normal(
            g.edge_features[t].shape) for t in types}
        out.append(SceneGraph(nf, edges=g.edges, edge_features=ef, labels=g.labels,
                              scene_id=f"generated {q} (from {g.scene_id})"))
    return out


def run_scaling(train, test, sizes=(100, 1000), C_pystruct=DEFAULT_PYSTRUCT_C,
                tol_pystruct=DEFAULT_PYSTRUCT_TOL, noise=0.05, random_state=0, max_iter=None,
                fit_timeout=None, warmup=True):
    """The default learner on generated training sets of ``sizes`` scenes, same C and tol.

    C and tol are those of the 30 frozen scenes (``C`` is per mean loss here, so the same
    regularisation whatever the number of scenes).
    """
    prob = problem(train, C_pystruct, tol_pystruct)
    if warmup:
        warm_up(train, test, ["auto"], prob["C"], prob["tol"])
    rows = []
    for size in sizes:
        graphs = generate_graphs(train, int(size), noise, random_state)
        log(f"[scaling] {size} generated scenes: fitting the default learner ...")
        row, clf = fit_structured(graphs, test, prob["C"], prob["tol"], "auto", max_iter,
                                  fit_timeout, score=True)
        row["n_scenes"] = int(size)
        row["load_average"] = _load()
        row.pop("history", None)
        log(f"[scaling]   {size} scenes: {row['fit_seconds']:.1f} s"
            + (" (timed out)" if row.get("timed_out") else "")
            + (f", {row.get('n_iter')} rounds, converged {row.get('converged')}"
               if clf is not None else f" ({row.get('error')})"))
        rows.append(row)
    ratio = None
    if len(rows) >= 2 and rows[0]["fit_seconds"] > 0:
        ratio = rows[-1]["fit_seconds"] / rows[0]["fit_seconds"]
    return {"problem": prob, "noise": noise, "random_state": random_state, "rows": rows,
            "ratio_last_to_first": ratio, "target_ratio": REFERENCE["target_scaling_ratio"]}


def format_scaling(res):
    p = res["problem"]
    out = [f"\n## scaling: default learner on generated scenes (resampled from the 30 training "
           f"scenes, noise {res['noise']} x column std, seed {res['random_state']}), "
           f"C={p['C']:.4g}, tol={p['tol']:.3g}"]
    rows = [[r["n_scenes"], (">" if r.get("timed_out") else "") + _fmt(r["fit_seconds"], ".1f"),
             _fmt(r.get("fit_cpu_seconds"), ".1f"), _fmt(r.get("n_iter"), "d"),
             _fmt(r.get("converged")),
             _fmt(r.get("duality_gap"), ".3g"), _fmt(r.get("oracle_ms"), ".2f"),
             _fmt(r.get("test_accuracy"), ".3f"),
             ", ".join(f"{k}: {v}" for k, v in (r.get("rounds_per_oracle") or {}).items())
             or r.get("error", "-")] for r in res["rows"]]
    out.append(_table(["scenes", "fit s", "cpu s", "n_iter", "certified", "duality gap",
                       "oracle ms/scene-call", "test acc", "rounds per oracle"], rows))
    for r in res["rows"]:
        if r.get("progress"):
            out.append(f"({r['n_scenes']} scenes: {r.get('error')}; its last progress lines:)")
            out += [f"    {line}" for line in r["progress"]]
    if res["ratio_last_to_first"] is not None:
        a, b = res["rows"][0], res["rows"][-1]
        lower = " (a lower bound: the larger fit timed out)" if b.get("timed_out") else ""
        out.append(f"time ratio {b['n_scenes']} / {a['n_scenes']} scenes: "
                   f"{res['ratio_last_to_first']:.2f}{lower} (target <= {res['target_ratio']:g})")
    return "\n".join(out)


# ----------------------------------------------------------------------------------------
# section 4: plot
# ----------------------------------------------------------------------------------------
def gap_curve(history):
    """``(seconds, gap, certified)`` per round, for the plot.

    A certifying round's ``certified_gap``; otherwise the round's ``gap`` where finite (the
    1-slack learner's is infinite until its exact oracle has answered), else its
    ``certified_gap`` (primal minus dual as far as the cheap oracle can tell), else the
    objective minus the best ``dual`` so far.  Non-finite and non-positive gaps are left
    out (the axis is logarithmic).
    """
    t, g, c = [], [], []
    best_dual = -np.inf

    def finite(v):
        return v is not None and np.isfinite(v)

    for h in history:
        if finite(h.get("dual")):
            best_dual = max(best_dual, h["dual"])
        # BCFW marks no round: its certified_gap comes only from the exact pass
        cert = bool(h.get("certified", "certified_gap" in h and "n_calls" in h))
        if cert and finite(h.get("certified_gap")):
            v = h["certified_gap"]
        elif finite(h.get("gap")):
            v = h["gap"]
        elif finite(h.get("certified_gap")):
            v = h["certified_gap"]
        elif finite(h.get("objective")) and np.isfinite(best_dual):
            v = h["objective"] - best_dual
        else:
            continue
        if not finite(v) or v <= 0 or h.get("seconds") is None:
            continue
        t.append(float(h["seconds"]))
        g.append(float(v))
        c.append(cert)
    return t, g, c


def run_plot(shared, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    p = shared["problem"]
    curves = {}
    for r in shared["rows"]:
        t, g, c = gap_curve(r.get("history") or [])
        curves[r["learner"]] = len(t)
        if not t:
            continue
        line, = ax.plot(t, g, "-", lw=1.2, label=f"{r['learner']} "
                        f"({r['fit_seconds']:.1f} s, certified: {_fmt(r.get('converged'))})")
        ct = [x for x, k in zip(t, c) if k]
        cg = [y for y, k in zip(g, c) if k]
        if ct:
            ax.plot(ct, cg, "o", ms=4, color=line.get_color())
    ax.axhline(p["C"] * p["tol"], color="grey", ls="--", lw=1, label="C * tol")
    ax.set_yscale("log")
    ax.set_xlabel("seconds")
    ax.set_ylabel("duality gap (dots: certified rounds)")
    ax.set_title(f"Frozen graphs, non_associative, C={p['C']:.4g}, tol={p['tol']:.3g}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)
    return {"path": str(path), "points": curves}


# ----------------------------------------------------------------------------------------
# command line
# ----------------------------------------------------------------------------------------
def _list(kind, name):
    def parse(value):
        try:
            out = [kind(v) for v in value.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: not a comma-separated list of "
                                             f"{kind.__name__}: {value!r}") from None
        if not out:
            raise argparse.ArgumentTypeError(f"{name}: empty list")
        return out

    return parse


def _sections(value):
    out = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in out if v not in SECTIONS]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"unknown sections {bad}; choose from "
                                         f"{', '.join(SECTIONS)}")
    return out


def build_parser():
    ap = argparse.ArgumentParser(
        prog="learning_speed.py",
        description="Speed of the structural-SVM learners on the frozen benchmark graphs "
                    "(see the module docstring).")
    ap.add_argument("--sections", type=_sections, default=list(SECTIONS),
                    help="comma-separated, from shared,node_only,scaling,plot (default all)")
    ap.add_argument("--bench", type=Path, default=DEFAULT_BENCH,
                    help="the frozen graphs (default ../shared/bench/ssvm_graphs.npz beside "
                         "the repository)")
    ap.add_argument("--data", type=Path, default=None,
                    help="Cornell data directory: node_only also runs on home fold 1")
    ap.add_argument("--learners", type=_list(str, "--learners"), default=["auto", "bcfw"],
                    help="learners of the shared section (default auto,bcfw)")
    ap.add_argument("--pystruct-C", type=float, default=DEFAULT_PYSTRUCT_C,
                    help="the problem's C in pystruct's units (default %(default)s)")
    ap.add_argument("--pystruct-tol", type=float, default=DEFAULT_PYSTRUCT_TOL,
                    help="the problem's tol in pystruct's units (default %(default)s)")
    ap.add_argument("--max-iter", type=int, default=None,
                    help="max_iter of every fit (default the classifier's)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="LinearSVC yardstick fits, median taken (default %(default)s)")
    ap.add_argument("--oracle-repeat", type=int, default=5,
                    help="calls of the expansion oracle timed (default %(default)s)")
    ap.add_argument("--node-C", type=_list(float, "--node-C"), default=[0.01, 1.0, 100.0],
                    help="C grid of node_only (default 0.01,1,100)")
    ap.add_argument("--scaling-sizes", type=_list(int, "--scaling-sizes"),
                    default=[100, 1000], help="generated training sets (default 100,1000)")
    ap.add_argument("--noise", type=float, default=0.05,
                    help="noise of the generated scenes, times each column's std "
                         "(default %(default)s)")
    ap.add_argument("--random-state", type=int, default=0, help="seed of the generated scenes")
    ap.add_argument("--fit-timeout", type=float, default=None,
                    help="stop any fit after this many seconds (default: no limit)")
    ap.add_argument("--no-warmup", dest="warmup", action="store_false",
                    help="time the first fits with numba's compilation in them")
    ap.add_argument("--plot", type=Path, default=Path("learning_gap.png"),
                    help="PNG of the plot section (default learning_gap.png here)")
    ap.add_argument("--json", type=Path, default=None, help="write every figure here")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    if not args.bench.is_file():
        print(f"learning_speed.py: benchmark file not found: {args.bench} (give --bench PATH)",
              file=sys.stderr)
        return 1
    try:
        train, test = load_bench(args.bench)
    except Exception as exc:  # noqa: BLE001 - one line, not a traceback
        print(f"learning_speed.py: cannot read {args.bench}: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 1
    out = {"bench": str(args.bench), "sections": args.sections, "cpu_count": os.cpu_count(),
           "load_average_start": _load()}
    t0 = time.perf_counter()
    if "shared" in args.sections or "plot" in args.sections:
        out["shared"] = run_shared(train, test, args.learners, args.pystruct_C,
                                   args.pystruct_tol, args.max_iter, args.repeat,
                                   args.oracle_repeat, args.fit_timeout, args.warmup)
        if "shared" in args.sections:
            print(format_shared(out["shared"]), flush=True)
    if "node_only" in args.sections:
        out["node_only"] = run_node_only(train, test, args.node_C, args.data, args.max_iter,
                                         args.fit_timeout)
        print(format_node_only(out["node_only"]), flush=True)
    if "scaling" in args.sections:
        out["scaling"] = run_scaling(train, test, args.scaling_sizes, args.pystruct_C,
                                     args.pystruct_tol, args.noise, args.random_state,
                                     args.max_iter, args.fit_timeout, args.warmup)
        print(format_scaling(out["scaling"]), flush=True)
    if "plot" in args.sections:
        out["plot"] = run_plot(out["shared"], args.plot)
        print(f"\n## plot: gap against seconds written to {out['plot']['path']} "
              f"(points per learner: {out['plot']['points']})", flush=True)
    out["total_seconds"] = time.perf_counter() - t0
    if args.json is not None:
        text = json.dumps(_jsonable(out), indent=1)
        _atomic_write(args.json, lambda tmp: Path(tmp).write_text(text))
        log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
