"""Training time against pystruct's 1-slack structural SVM, on the same scene graphs.

    python benchmarks/pystruct_comparison.py [--pystruct-python PATH]
        [--bench PATH | --data ../shared/data/cornell [--folds 1,2,3,4] | --synthetic]
        [--pystruct-C 0.1] [--pystruct-tol 0.01] | [--C C_OURS] [--tol TOL_OURS]
        [--pystruct-inference qpbo[,ad3]] [--inference-cache 0] [--pystruct-time-limit SECONDS]
        [--train-inference ...] [--learner ...] [--stabilization ...] [--max-iter N]
        [--n-jobs N] [--json out.json]

**The graphs.**  ``--bench PATH``: the frozen benchmark graphs (``ssvm_graphs.npz``, see
``shared/bench/README.md``: 40 scenes, its ``train_idx`` / ``test_idx`` split, 56 node and 11
edge features whose last columns are the constant); this is the default whenever
``../shared/bench/ssvm_graphs.npz`` (beside the repository) exists.  ``--data``: the Cornell
home scenes (the paper's edge features, the authors' folds: train on a fold's 21 training
scenes, score on its 7 test scenes).  ``--synthetic`` (and the default when there is no
benchmark file): synthetic scene graphs (``make_scene_graphs``, 40 scenes, the first 30 for
training).

**The model** is the same on both sides: pystruct's ``EdgeFeatureGraphCRF`` with its plain
defaults (no symmetric or antisymmetric edge features), whose weights are one vector per class
for the node features and one per ordered class pair for the edge features, is
``potentials="non_associative", edge_scale=1.0`` here (all edge features on all pairs; a
constant feature appended to node and edge features on both sides, as this package does).

**How C and tol translate.**  pystruct minimises ``1/2 |w|^2 + C_p n xi`` with the slack over
the *mean Hamming loss* (wrong segments per scene); this package minimises
``1/2 |w|^2 + C xi`` over the mean *share* of wrong segments.  With ``n`` training scenes of
``N`` segments on average the two are the same problem (exactly so where the scenes are of one
size) when::

    C_ours = C_pystruct * n / N        tol_ours = tol_pystruct / N

(the weights then differ by the factor N, the labellings not); equivalently pystruct gets
``C_pystruct = C_ours * N / n`` and ``tol_pystruct = tol_ours * N`` (``pystruct_to_ours`` and
``ours_to_pystruct`` below).  The problem is given in pystruct's units, ``--pystruct-C`` and
``--pystruct-tol`` (default 0.1 and 0.01, the settings of the reference figures), or in ours,
``--C`` and ``--tol``; the other side gets the converted values.  On the frozen graphs
(n = 30, N = 47.9): ``C_ours = 0.0626``, ``tol_ours = 2.09e-4``.

**The learners.**  Ours: ``ParsimoniousMRFClassifier`` with every other parameter at *its
defaults* (the learner, its loss-augmented inference, stabilization, iteration cap, ...), so
the script measures whatever the package does out of the box; ``--train-inference``
(comma-separated: one fit each), ``--learner``, ``--stabilization``, ``--max-iter`` and
``--n-jobs`` pass a value only when given.  Reported: fit seconds, ``n_iter_``,
``converged_``, ``duality_gap_`` (where the estimator has it) and the accuracy on the training
and test segments (its own prediction).  pystruct: ``OneSlackSSVM(model, C, tol)`` with
pystruct's defaults otherwise (``inference_cache=0``, ``max_iter=10000`` unless
``--inference-cache`` / ``--max-iter`` are given) and ``--pystruct-inference`` (default
``qpbo``, its fastest: pyqpbo's QPBO alpha-expansion; ``ad3`` is selectable, about 25 times
slower here; comma-separated for several arms).  The node-only baseline
``sklearn.svm.LinearSVC(C=0.1, dual=True)`` on the stacked node features (with the constant)
of the training scenes is timed in the same run (median of 3 fits), and every learner's fit
time is also given as a multiple of it: a yardstick that travels between machines (and loads)
better than seconds, the honest comparison where pystruct cannot be installed.  ``dual=True``
(the default of scikit-learn before 1.5, and so of the reference figures) runs liblinear's
dual solver to its cap of 1000 iterations here, a fixed amount of work; the primal solver
that newer scikit-learn picks by default finishes in 0.1 s, too short to be a yardstick.

**pystruct** (0.3.2, its last release) does not build on the Python versions this package
supports, so it runs in a separate interpreter, ``--pystruct-python``.  Python 3.6 is the
newest it builds on.  pyqpbo's ``setup.py`` downloads Kolmogorov's QPBO sources at build time;
offline, put QPBO v1.3/v1.4's original sources into the sdist's empty ``QPBO-v1.3.src/`` and
drop that download (not the "large graph" QPBO variant bundled by thinqpbo: alpha-expansion
hangs in it).  For example::

    python3.6 -m venv ps36 && ps36/bin/pip install -U "pip<22" "setuptools<58" "wheel<0.38"
    ps36/bin/pip install "numpy<1.20" "scipy<1.6" "scikit-learn<0.23" "cvxopt<1.3" "cython<3"
    ps36/bin/pip install --no-build-isolation ./pyqpbo-0.1.2   # with the QPBO sources put in
    ps36/bin/pip install --no-build-isolation pystruct         # pulls ad3 2.2.1 (a wheel)

Without ``--pystruct-python`` the script reports our side and LinearSVC, measured, and
pystruct's reference figures on the frozen graphs (``REFERENCE``), with their own LinearSVC
ratio, for comparison.  ``--pystruct-time-limit`` stops a pystruct fit that runs longer
(pystruct keeps the weights found so far): its time then only bounds the ratio from below, and
the table says so.  Both fits run in one process each, one after the other.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from sklearn_scenecrf import ParsimoniousMRFClassifier, SceneGraph, make_scene_graphs
from sklearn_scenecrf.crf._potentials import _edge_block
from sklearn_scenecrf.utils._atomic import atomic_open

DEFAULT_BENCH = Path(__file__).resolve().parents[2] / "shared" / "bench" / "ssvm_graphs.npz"
DEFAULT_PYSTRUCT_C = 0.1
DEFAULT_PYSTRUCT_TOL = 0.01
LINEARSVC_C = 0.1

# pystruct 0.3.2 on the frozen graphs, OneSlackSSVM(C=0.1, tol=0.01), plain defaults
# otherwise.  "x LinearSVC": fit seconds over LinearSVC(C=0.1, dual=True)'s in the same
# setting.  Two sources: shared/bench/README.md (2 cores), and a re-run with this script's
# measurements (pyqpbo 0.1.2 built on QPBO 1.4, 2 shared cores at a load average of 4 to 5,
# LinearSVC timed just before and after each fit: 1.17 - 1.26 s).
REFERENCE = [
    {"learner": "pystruct, qpbo (README)", "fit_seconds": "15.2 - 19.8", "iterations": "68 - 93",
     "test_acc": "0.892 - 0.898", "oracle_ms": "7.2", "x_linearsvc": "11.6 - 15.2"},
    {"learner": "pystruct, qpbo (re-run, 3 fits)", "fit_seconds": "49.1 - 53.7",
     "iterations": "93", "test_acc": "0.898", "oracle_ms": "16.8 - 18.1",
     "x_linearsvc": "41.6 - 43.9"},
    {"learner": "pystruct, ad3 (README)", "fit_seconds": "403", "iterations": "128",
     "test_acc": "0.892", "oracle_ms": "-", "x_linearsvc": "310"},
    {"learner": "LinearSVC(C=0.1, dual=True), node features only (README)",
     "fit_seconds": "1.3", "iterations": "1000 (its cap)", "test_acc": "0.659",
     "oracle_ms": "-", "x_linearsvc": "1"},
]

# Run by the pystruct interpreter: argv = npz of the graphs, JSON settings.
PYSTRUCT_RUNNER = r'''
import json, signal, sys, time, warnings
warnings.simplefilter("ignore")
import numpy as np
from pystruct.learners import OneSlackSSVM
from pystruct.models import EdgeFeatureGraphCRF

d = np.load(sys.argv[1])
cfg = json.loads(sys.argv[2])


def graphs(prefix):
    n = int(d[prefix + "_n"])
    X = [(d["%s_x%d" % (prefix, i)], d["%s_e%d" % (prefix, i)], d["%s_f%d" % (prefix, i)])
         for i in range(n)]
    return X, [d["%s_y%d" % (prefix, i)] for i in range(n)]


Xtr, Ytr = graphs("train")
Xte, Yte = graphs("test")
model = EdgeFeatureGraphCRF(n_states=int(d["K"]), n_features=Xtr[0][0].shape[1],
                            n_edge_features=Xtr[0][2].shape[1],
                            inference_method=cfg["inference"])
kw = {k: cfg[k] for k in ("max_iter", "inference_cache") if cfg[k] is not None}
ssvm = OneSlackSSVM(model, C=cfg["C"], tol=cfg["tol"], **kw)
calls = []
oracle = model.loss_augmented_inference


def timed(*a, **k):
    t0 = time.perf_counter()
    out = oracle(*a, **k)
    calls.append(time.perf_counter() - t0)
    return out


model.loss_augmented_inference = timed
stopped = []


def stop(signum, frame):
    # pystruct's learners end a fit on KeyboardInterrupt and keep the weights so far
    stopped.append(True)
    raise KeyboardInterrupt


if cfg["time_limit"]:
    signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, cfg["time_limit"])
t = time.perf_counter()
ssvm.fit(Xtr, Ytr)
fit_seconds = time.perf_counter() - t
signal.setitimer(signal.ITIMER_REAL, 0)
model.loss_augmented_inference = oracle


def micro(X, Y):
    P = ssvm.predict(X)
    return 100.0 * float(np.mean(np.concatenate([np.asarray(p) == y for p, y in zip(P, Y)])))


iterations = len(ssvm.objective_curve_)
print(json.dumps({"fit_seconds": fit_seconds, "iterations": iterations,
                  "converged": not stopped and iterations < ssvm.max_iter,
                  "oracle_ms": 1000.0 * float(np.mean(calls)) if calls else None,
                  "train_micro": micro(Xtr, Ytr), "test_micro": micro(Xte, Yte)}))
'''


def pystruct_to_ours(C_pystruct, tol_pystruct, n_scenes, mean_segments):
    """pystruct's ``(C, tol)`` as this package's: ``(C * n / N, tol / N)``.

    pystruct: ``1/2 |w|^2 + C n xi``, xi over the mean Hamming loss (wrong segments per
    scene); ours: ``1/2 |w|^2 + C xi``, xi over the mean share of wrong segments; ``n``
    training scenes of ``N`` segments on average.
    """
    return C_pystruct * n_scenes / mean_segments, tol_pystruct / mean_segments


def ours_to_pystruct(C_ours, tol_ours, n_scenes, mean_segments):
    """The inverse of ``pystruct_to_ours``: ``(C * N / n, tol * N)``."""
    return C_ours * mean_segments / n_scenes, tol_ours * mean_segments


def _load_bench(path):
    """The frozen graphs of ``ssvm_graphs.npz`` as SceneGraphs: (train, test, class names)."""
    d = np.load(path)
    graphs = []
    for k in range(int(d["n"])):
        nf, ef = d[f"nf_{k}"], d[f"ef_{k}"]
        if not (np.all(nf[:, -1] == 1) and np.all(ef[:, -1] == 1)):
            raise SystemExit(f"{path}: scene {k}'s last node or edge feature is not the constant")
        # the constant is left off: this package (and the export to pystruct) appends it
        graphs.append(SceneGraph(nf[:, :-1], edges=d[f"e_{k}"],
                                 edge_features={"edge": ef[:, :-1]}, labels=d[f"y_{k}"],
                                 scene_id=f"scene {k}"))
    names = sorted({int(c) for g in graphs for c in g.labels})
    return ([graphs[i] for i in d["train_idx"]], [graphs[i] for i in d["test_idx"]],
            [str(c) for c in names])


def _splits(args, folds):
    """``(name, train graphs, test graphs, class names)`` per split."""
    if args.data is None and args.bench is not None:
        train, test, names = _load_bench(args.bench)
        yield "bench", train, test, names
        return
    if args.data is None:
        graphs = make_scene_graphs(n_scenes=40, random_state=0)
        names = sorted({str(c) for g in graphs for c in g.labels})
        yield "synthetic", graphs[:30], graphs[30:], names
        return
    from sklearn_scenecrf.datasets import load_cornell

    b = load_cornell(args.data, "home", edge_features="paper")
    if not b.graphs or not b.folds:
        raise SystemExit(f"{args.data} holds no Cornell home scenes with fold files")
    bad = [f for f in folds if not 1 <= f <= len(b.folds)]
    if bad:
        raise SystemExit(f"--folds {bad}: the data has folds 1 to {len(b.folds)}")
    for f in folds:
        tr, te = b.folds[f - 1]
        yield (f"fold {f}", [b.graphs[i] for i in tr], [b.graphs[i] for i in te],
               [str(c) for c in b.class_names])


def _export(path, train, test, names):
    """The graphs as pystruct's ``(nodes, edges, edge features)`` triples in one npz."""
    index = {c: k for k, c in enumerate(names)}
    out = {"K": len(names)}
    for prefix, graphs in (("train", train), ("test", test)):
        out[prefix + "_n"] = len(graphs)
        for q, g in enumerate(graphs):
            out[f"{prefix}_x{q}"] = np.hstack([g.node_features, np.ones((g.n_nodes, 1))])
            out[f"{prefix}_e{q}"] = np.asarray(g.edges, dtype=np.int64)
            # the block our non-associative potentials weigh: every type, sorted, and the constant
            out[f"{prefix}_f{q}"] = _edge_block(g, sorted(g.edge_features))
            out[f"{prefix}_y{q}"] = np.array([index[str(c)] for c in g.labels])
    np.savez(path, **out)


def _problem(train, args):
    """``(C_ours, tol_ours, C_pystruct, tol_pystruct)`` for these training scenes."""
    n, N = len(train), float(np.mean([g.n_nodes for g in train]))
    if args.C is not None:
        C, C_p = args.C, ours_to_pystruct(args.C, 0.0, n, N)[0]
    else:
        C_p = DEFAULT_PYSTRUCT_C if args.pystruct_C is None else args.pystruct_C
        C = pystruct_to_ours(C_p, 0.0, n, N)[0]
    if args.tol is not None:
        tol, tol_p = args.tol, ours_to_pystruct(1.0, args.tol, n, N)[1]
    else:
        tol_p = DEFAULT_PYSTRUCT_TOL if args.pystruct_tol is None else args.pystruct_tol
        tol = pystruct_to_ours(1.0, tol_p, n, N)[1]
    return C, tol, C_p, tol_p


def _ours(train, test, args, C, tol, train_inference):
    given = {"train_inference": train_inference, "learner": args.learner,
             "stabilization": args.stabilization, "max_iter": args.max_iter,
             "n_jobs": args.n_jobs}
    # the package's defaults for everything not given on the command line
    clf = ParsimoniousMRFClassifier(
        C=C, tol=tol, potentials="non_associative", edge_scale=1.0,
        **{k: v for k, v in given.items() if v is not None})
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clf.fit(train)
        fit_seconds = time.perf_counter() - t
        gap = getattr(clf, "duality_gap_", None)
        # score: the share of all segments labelled correctly (unseen classes count as errors)
        return {"fit_seconds": fit_seconds, "iterations": int(clf.n_iter_),
                "converged": bool(clf.converged_),
                "duality_gap": None if gap is None else float(gap),
                "train_micro": 100.0 * clf.score(train), "test_micro": 100.0 * clf.score(test)}


def _linearsvc(train, test, repeat=3):
    """Node-only ``LinearSVC(C=0.1, dual=True)`` on the stacked node features (constant too).

    ``dual=True``, scikit-learn's default before 1.5 and the setting of the reference
    figures: liblinear's dual coordinate descent, which on these features stops at its
    ``max_iter=1000`` (a fixed amount of work, about 1 s).  The primal solver that
    ``dual="auto"`` picks here takes ten iterations and about 0.1 s: too short to time well.
    """
    from sklearn.svm import LinearSVC

    def stack(graphs):
        return (np.vstack([np.hstack([g.node_features, np.ones((g.n_nodes, 1))])
                           for g in graphs]),
                np.concatenate([[str(c) for c in g.labels] for g in graphs]))

    A, b = stack(train)
    times = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # liblinear's convergence warning
        for _ in range(repeat):
            t = time.perf_counter()
            clf = LinearSVC(C=LINEARSVC_C, dual=True).fit(A, b)
            times.append(time.perf_counter() - t)
    At, bt = stack(test)
    return {"fit_seconds": float(np.median(times)), "fit_seconds_each": times,
            "iterations": None, "converged": True,
            "train_micro": 100.0 * float(np.mean(clf.predict(A) == b)),
            "test_micro": 100.0 * float(np.mean(clf.predict(At) == bt))}


def _pystruct(train, test, names, args, inference, C_p, tol_p):
    cfg = {"C": C_p, "tol": tol_p, "max_iter": args.max_iter,
           "inference_cache": args.inference_cache, "inference": inference,
           "time_limit": args.pystruct_time_limit}
    with tempfile.TemporaryDirectory() as tmp:
        npz = os.path.join(tmp, "graphs.npz")
        runner = os.path.join(tmp, "runner.py")
        _export(npz, train, test, names)
        with open(runner, "w") as fh:
            fh.write(PYSTRUCT_RUNNER)
        try:
            done = subprocess.run([args.pystruct_python, runner, npz, json.dumps(cfg)],
                                  capture_output=True, text=True)
        except OSError as exc:
            raise SystemExit(
                f"cannot run --pystruct-python {args.pystruct_python}: {exc}") from None
    if done.returncode:
        raise SystemExit(f"the pystruct run failed:\n{done.stderr.strip()}")
    res = json.loads(done.stdout.strip().splitlines()[-1])
    res.update(C=C_p, tol=tol_p)
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pystruct-python", default=None,
                   help="a Python interpreter with pystruct (and pyqpbo / ad3) installed; "
                        "without it pystruct's reference figures are shown")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--bench", default=None,
                     help="the frozen benchmark graphs, ssvm_graphs.npz (the default when "
                          f"{DEFAULT_BENCH} exists)")
    src.add_argument("--data", default=None, help="the Cornell data directory")
    src.add_argument("--synthetic", action="store_true",
                     help="synthetic scene graphs (make_scene_graphs)")
    p.add_argument("--folds", default="1,2,3,4")
    p.add_argument("--pystruct-C", type=float, default=None,
                   help=f"C in pystruct's units (default {DEFAULT_PYSTRUCT_C}); ours gets "
                        "C * n / N")
    p.add_argument("--pystruct-tol", type=float, default=None,
                   help=f"tol in pystruct's units (default {DEFAULT_PYSTRUCT_TOL}); ours gets "
                        "tol / N")
    p.add_argument("--C", type=float, default=None,
                   help="C in this package's units instead (pystruct gets C * N / n)")
    p.add_argument("--tol", type=float, default=None,
                   help="tol in this package's units instead (pystruct gets tol * N)")
    p.add_argument("--train-inference", default=None,
                   help="comma-separated loss-augmented inference of ours, one fit each "
                        "(default: the package's default)")
    p.add_argument("--learner", default=None, help="our learner (default: the package's)")
    p.add_argument("--stabilization", type=float, default=None,
                   help="our learner's stabilization (default: the package's)")
    p.add_argument("--pystruct-inference", default="qpbo",
                   help="comma-separated inference_method of pystruct, one fit each "
                        "(default qpbo, its fastest; ad3 is selectable)")
    p.add_argument("--inference-cache", type=int, default=None,
                   help="pystruct's inference_cache (default: pystruct's, 0)")
    p.add_argument("--pystruct-time-limit", type=float, default=None,
                   help="seconds after which pystruct's fit is stopped (its weights so "
                        "far are kept and scored; the table marks the time with >=)")
    p.add_argument("--max-iter", type=int, default=None,
                   help="iteration cap of both learners (default: each one's own)")
    p.add_argument("--n-jobs", type=int, default=None, help="our n_jobs (default: the package's)")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.C is not None and args.pystruct_C is not None:
        p.error("give C in one side's units: --C or --pystruct-C, not both")
    if args.tol is not None and args.pystruct_tol is not None:
        p.error("give tol in one side's units: --tol or --pystruct-tol, not both")
    if args.data is None and args.bench is None and not args.synthetic and DEFAULT_BENCH.exists():
        args.bench = str(DEFAULT_BENCH)
    folds = [int(f) for f in args.folds.split(",")]
    methods = [None] if args.train_inference is None else args.train_inference.split(",")
    ps_methods = args.pystruct_inference.split(",") if args.pystruct_python else []
    rows = []
    for name, train, test, names in _splits(args, folds):
        C, tol, C_p, tol_p = _problem(train, args)
        mean_nodes = float(np.mean([g.n_nodes for g in train]))
        print(f"{name}: n = {len(train)} training scenes, N = {mean_nodes:.1f} segments: "
              f"pystruct C = {C_p:.4g}, tol = {tol_p:.3g}; ours C = {C:.4g}, tol = {tol:.3g}",
              flush=True)
        row = {"split": name, "C": C, "tol": tol, "pystruct_C": C_p, "pystruct_tol": tol_p,
               "linearsvc": _linearsvc(train, test), "pystruct": {}, "ours": {}}
        print(f"{name}: LinearSVC(C={LINEARSVC_C}, dual=True) "
              f"{row['linearsvc']['fit_seconds']:.3f} s", flush=True)
        for m in ps_methods:
            ps = row["pystruct"][m] = _pystruct(train, test, names, args, m, C_p, tol_p)
            print(f"{name}: pystruct ({m}) {ps['fit_seconds']:.1f} s, "
                  f"{ps['iterations']} iterations", flush=True)
        for m in methods:
            label = m or "defaults"
            r = row["ours"][label] = _ours(train, test, args, C, tol, m)
            print(f"{name}: ours ({label}) {r['fit_seconds']:.1f} s, "
                  f"{r['iterations']} iterations", flush=True)
        rows.append(row)

    def secs(r):
        return f"{r['fit_seconds']:.2f}" if r["converged"] else f">= {r['fit_seconds']:.2f}"

    def opt(v, fmt):
        return "-" if v is None else format(v, fmt)

    def bound(ps, ours):
        # a fit stopped early only bounds the ratio: pystruct's from below, ours from above
        return {(True, True): "", (False, True): ">= ", (True, False): "<= "}.get(
            (ps["converged"], ours["converged"]), "~ ")

    print("\n| split | learner | fit s | x LinearSVC | iterations | converged | duality gap "
          "| oracle ms | train micro | test micro | pystruct s / ours |\n|" + "---|" * 11)
    for row in rows:
        base = row["linearsvc"]["fit_seconds"]
        entries = ([(f"pystruct, {m}", r) for m, r in row["pystruct"].items()]
                   + [(f"ours, {m}", r) for m, r in row["ours"].items()]
                   + [(f"LinearSVC(C={LINEARSVC_C}, dual=True)", row["linearsvc"])])
        for label, r in entries:
            ratio = ""
            if label.startswith("ours"):
                ratio = ", ".join(f"{m}: {bound(ps, r)}{ps['fit_seconds'] / r['fit_seconds']:.2f}"
                                  for m, ps in row["pystruct"].items())
            more = "" if r["converged"] else ">= "
            print(f"| {row['split']} | {label} | {secs(r)} | {more}{r['fit_seconds'] / base:.1f} "
                  f"| {opt(r['iterations'], 'd')} | {r['converged']} "
                  f"| {opt(r.get('duality_gap'), '.3g')} | {opt(r.get('oracle_ms'), '.1f')} "
                  f"| {r['train_micro']:.2f} | {r['test_micro']:.2f} | {ratio} |")
    print("(>= in fit s: stopped by --pystruct-time-limit or the iteration cap before it "
          "converged; x LinearSVC: fit seconds over LinearSVC's in this run)")
    if not ps_methods:
        print("\nno --pystruct-python: pystruct's reference figures on the frozen graphs "
              "(shared/bench/README.md; C = 0.1, tol = 0.01 in pystruct's units)\n"
              "| learner | fit s | iterations | test accuracy | oracle ms | x LinearSVC |\n|"
              + "---|" * 6)
        for r in REFERENCE:
            print(f"| {r['learner']} | {r['fit_seconds']} | {r['iterations']} | "
                  f"{r['test_acc']} | {r['oracle_ms']} | {r['x_linearsvc']} |")
    if args.json:
        with atomic_open(args.json, "w") as fh:
            json.dump({"settings": vars(args), "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    sys.exit(main())
