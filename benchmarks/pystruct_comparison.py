"""Training time against pystruct's 1-slack structural SVM, on the same scene graphs.

    python benchmarks/pystruct_comparison.py --pystruct-python PATH
        [--data ../shared/data/cornell] [--folds 1,2,3,4] [--C 1] [--tol 0.005]
        [--train-inference qpbo,lp] [--stabilization 0.1] [--pystruct-inference ad3]
        [--inference-cache 50] [--pystruct-time-limit SECONDS]
        [--max-iter 1000] [--n-jobs 1] [--json out.json]

pystruct (0.3.2, its last release) does not build on the Python versions this
package supports, so it runs in a separate interpreter, ``--pystruct-python``:
one with pystruct and AD3 installed.  Python 3.6 is the newest it builds on
(its shipped C files predate Python 3.7's thread-state layout); for example::

    python3.6 -m venv ps36 && ps36/bin/pip install "pip<22"
    ps36/bin/pip install "numpy<1.20" "scipy<1.6" "scikit-learn<0.23" "cvxopt<1.3" ad3 pystruct

The graphs: with ``--data``, the Cornell home scenes (the paper's edge
features, the authors' folds: train on a fold's 21 training scenes, score on
its 7 test scenes); without it, synthetic scene graphs
(``make_scene_graphs``, 40 scenes, the first 30 for training).

The model is the same on both sides: pystruct's ``EdgeFeatureGraphCRF``,
whose weights are one vector per class for the node features and one per
ordered class pair for the edge features, is ``potentials="non_associative"``
here (all edge features on all pairs; a constant feature appended to node
and edge features on both sides, as this package does).  Both learn by
1-slack cutting planes with a cache of loss-augmented labellings (pystruct's
``OneSlackSSVM(inference_cache=...)``).  pystruct's loss counts the wrong
segments of a scene; ours is their share, so pystruct gets
``C / mean segments`` and ``tol * mean segments``, the same problem where the
scenes are of one size.  pystruct's loss-augmented inference is AD3's LP
relaxation (``inference_method="ad3"``, its fast choice); ours is
``--train-inference`` (``"qpbo"``: the roof dual, as the paper's authors
trained; ``"lp"``: the local-polytope LP in HiGHS), with Table 1's learner
settings (``--stabilization 0.1``, edge scale 1).  Both fits run in one
process each, with ``--n-jobs`` workers for inference, one after the other.

``--pystruct-time-limit`` stops a pystruct fit that runs longer (pystruct
keeps the weights found so far): its time then only bounds the ratio from
below, and the table says so.

The table gives, per fold, the fit seconds, the cutting-plane iterations,
and the micro accuracy on the training and test scenes (each learner's own
prediction: ours exact MIP, pystruct's AD3), and the ratio of pystruct's time to
ours.  The DEVELOPERS target: training at least twice as fast as pystruct.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
from sklearn_scenecrf.potentials import _edge_block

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
ssvm = OneSlackSSVM(model, C=cfg["C"], tol=cfg["tol"], max_iter=cfg["max_iter"],
                    n_jobs=cfg["n_jobs"], inference_cache=cfg["inference_cache"])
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


def micro(X, Y):
    P = ssvm.predict(X)
    return 100.0 * float(np.mean(np.concatenate([np.asarray(p) == y for p, y in zip(P, Y)])))


iterations = len(ssvm.objective_curve_)
print(json.dumps({"fit_seconds": fit_seconds, "iterations": iterations,
                  "converged": not stopped and iterations < cfg["max_iter"],
                  "train_micro": micro(Xtr, Ytr), "test_micro": micro(Xte, Yte)}))
'''


def _splits(data, folds):
    """``(name, train graphs, test graphs, class names)`` per split."""
    if data is None:
        graphs = make_scene_graphs(n_scenes=40, random_state=0)
        names = sorted({str(c) for g in graphs for c in g.labels})
        yield "synthetic", graphs[:30], graphs[30:], names
        return
    from sklearn_scenecrf.datasets import load_cornell

    b = load_cornell(data, "home", edge_features="paper")
    if not b.graphs or not b.folds:
        raise SystemExit(f"{data} holds no Cornell home scenes with fold files")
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


def _ours(train, test, args, train_inference):
    clf = ParsimoniousMRFClassifier(
        C=args.C, potentials="non_associative", edge_scale=1.0, tol=args.tol,
        train_inference=train_inference, max_iter=args.max_iter,
        stabilization=args.stabilization, n_jobs=args.n_jobs)
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clf.fit(train)
        fit_seconds = time.perf_counter() - t
        # score: the share of all segments labelled correctly (unseen classes count as errors)
        return {"fit_seconds": fit_seconds, "iterations": int(clf.n_iter_),
                "converged": bool(clf.converged_),
                "train_micro": 100.0 * clf.score(train), "test_micro": 100.0 * clf.score(test)}


def _pystruct(train, test, names, args):
    mean_nodes = float(np.mean([g.n_nodes for g in train]))
    cfg = {"C": args.C / mean_nodes, "tol": args.tol * mean_nodes,
           "max_iter": args.max_iter, "n_jobs": args.n_jobs,
           "inference_cache": args.inference_cache, "inference": args.pystruct_inference,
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
            raise SystemExit(f"cannot run --pystruct-python {args.pystruct_python}: {exc}")
    if done.returncode:
        raise SystemExit(f"the pystruct run failed:\n{done.stderr.strip()}")
    res = json.loads(done.stdout.strip().splitlines()[-1])
    res.update(C=cfg["C"], tol=cfg["tol"])
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pystruct-python", required=True,
                   help="a Python interpreter with pystruct and ad3 installed")
    p.add_argument("--data", default=None, help="the Cornell data directory")
    p.add_argument("--folds", default="1,2,3,4")
    p.add_argument("--C", type=float, default=1.0)
    p.add_argument("--tol", type=float, default=5e-3)
    p.add_argument("--train-inference", default="qpbo",
                   help="comma-separated loss-augmented inference of ours (default qpbo)")
    p.add_argument("--stabilization", type=float, default=0.1,
                   help="where our learner asks its oracle (default 0.1, Table 1's setting)")
    p.add_argument("--pystruct-inference", default="ad3")
    p.add_argument("--inference-cache", type=int, default=50)
    p.add_argument("--pystruct-time-limit", type=float, default=None,
                   help="seconds after which pystruct's fit is stopped (its weights so "
                        "far are kept and scored; the table marks the time with >=)")
    p.add_argument("--max-iter", type=int, default=1000)
    p.add_argument("--n-jobs", type=int, default=1)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    folds = [int(f) for f in args.folds.split(",")]
    methods = args.train_inference.split(",")
    rows = []
    for name, train, test, names in _splits(args.data, folds):
        ps = _pystruct(train, test, names, args)
        row = {"split": name, "pystruct": ps}
        print(f"{name}: pystruct ({args.pystruct_inference}) {ps['fit_seconds']:.1f} s, "
              f"{ps['iterations']} iterations", flush=True)
        for m in methods:
            row[m] = _ours(train, test, args, m)
            print(f"{name}: ours ({m}) {row[m]['fit_seconds']:.1f} s, "
                  f"{row[m]['iterations']} iterations", flush=True)
        rows.append(row)

    def secs(r):
        return f"{r['fit_seconds']:.1f}" if r["converged"] else f">= {r['fit_seconds']:.1f}"

    print("\n| split | learner | fit s | iterations | train micro | test micro "
          "| pystruct s / ours |\n|" + "---|" * 7)
    for row in rows:
        ps = row["pystruct"]
        for label, r in [(f"pystruct, {args.pystruct_inference}", ps)] + [
                (f"ours, {m}", row[m]) for m in methods]:
            ratio = ""
            if r is not ps:
                # a pystruct fit stopped early only bounds the ratio from below
                more = "" if ps["converged"] else ">= "
                ratio = f"{more}{ps['fit_seconds'] / r['fit_seconds']:.2f}"
            print(f"| {row['split']} | {label} | {secs(r)} | {r['iterations']} | "
                  f"{r['train_micro']:.2f} | {r['test_micro']:.2f} | {ratio} |")
    print("(>= : stopped by --pystruct-time-limit or --max-iter before it converged)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"settings": vars(args), "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    sys.exit(main())
