"""Milliseconds per scene of every inference backend, on the same energies.

    python benchmarks/inference_speed.py [--data ../shared/data/cornell] [--C 1]
        [--edge-features paper] [--methods mip,lp,qpbo,qpbo_complete,mplp,expansion]
        [--repeat 3] [--time-limit 10] [--pairwise-scale 1] [--n-jobs 2] [--json out.json]

With ``--data``: the parsimonious model of Table 1 (``run_table1``'s settings,
the paper's edge features unless ``--edge-features`` names others) is
trained on each of the authors' four training folds of the home scenes, and
every backend labels the energies of that fold's seven test scenes.
Without it: synthetic scene graphs (``make_scene_graphs``, 40 scenes of 2-5
two-part objects), a model trained on the first half, the second half
labelled.

A scene's time is the best of ``--repeat`` runs of the backend on the
canonical energy, as ``predict`` hands it over (energy construction is not
counted).  Per backend the table gives the median, 90th percentile and
maximum over all scenes, the medians per fold, the segments labelled and
labelled correctly, and on how many scenes the score reaches the best any
backend found (for ``"qpbo"``, which may leave segments unlabelled, no
score), and on how many the backend proved its labelling optimal (its
``optimal``; none for the relaxations ``"lp"`` and ``"qpbo"``, whose
``optimal`` is about the relaxation).  Warnings, such as a
MIP stopped by its time limit, are shown once.  The DEVELOPERS targets:
exact MIP under 0.5 s a scene, graph cut that labels every segment under
5 ms.
"""

import argparse
import json
import sys
import time
import warnings

import numpy as np

from sklearn_scenecrf import get_inference, make_scene_graphs
from sklearn_scenecrf.experiments import COMPARED_INFERENCE, mrf_model
from sklearn_scenecrf.utils._atomic import atomic_open

# their ``optimal`` says the relaxation was solved, not that the labelling is best
RELAXATIONS = ("lp", "qpbo")


def _or_dash(v, suffix=""):
    return "-" if v is None else f"{v}{suffix}"


def cornell_folds(data, C, time_limit, n_jobs, log, edge_features="paper", pairwise_scale=1.0):
    from sklearn_scenecrf.datasets import load_cornell

    b = load_cornell(data, "home", edge_features=edge_features)
    if not b.graphs or not b.folds:
        raise SystemExit(f"{data} holds no Cornell home scenes with fold files")
    parts = [[b.class_names[c] for c in obj] for obj in b.object_parts]
    for f, (tr, te) in enumerate(b.folds):
        t = time.perf_counter()
        clf = mrf_model(C, "parsimonious", parts, time_limit=time_limit,
                        pairwise_scale=pairwise_scale, n_jobs=n_jobs)
        clf.fit([b.graphs[i] for i in tr])
        log(f"fold {f + 1}: trained in {time.perf_counter() - t:.1f} s")
        yield clf, [b.graphs[i] for i in te]


def synthetic_folds(C, time_limit, n_jobs, log, pairwise_scale=1.0):
    graphs, parts = make_scene_graphs(40, n_object_types=3, random_state=0,
                                      return_object_parts=True)
    clf = mrf_model(C, "parsimonious", parts, time_limit=time_limit,
                    pairwise_scale=pairwise_scale, n_jobs=n_jobs)
    clf.fit(graphs[:20])
    log("synthetic scene graphs: trained on 20, labelling 20")
    yield clf, graphs[20:]


def time_backends(folds, methods, repeat, time_limit):
    rows = {m: {"ms": [], "fold": [], "labelled": 0, "correct": 0, "scores": [], "optimal": 0}
            for m in methods}
    n_segments, best, f = 0, [], -1
    for f, (clf, test) in enumerate(folds):
        for e, g in zip(clf.energies(test), test):
            e = e.canonical()
            n_segments += g.n_nodes
            truth = np.asarray(g.labels)
            scene_best = -np.inf
            for m in methods:
                solve, secs = get_inference(m), []
                for _ in range(repeat):
                    t = time.perf_counter()
                    res = solve(e, time_limit=time_limit)
                    secs.append(time.perf_counter() - t)
                lab = np.asarray(res.labels)
                ok = lab >= 0
                r = rows[m]
                r["ms"].append(1e3 * min(secs))
                r["fold"].append(f)
                r["labelled"] += int(ok.sum())
                r["correct"] += int(np.sum(clf.classes_[lab[ok]] == truth[ok]))
                r["optimal"] += bool(res.optimal)
                score = e.score(lab) if ok.all() else None
                r["scores"].append(score)
                if score is not None:
                    scene_best = max(scene_best, score)
            best.append(scene_best)
    out = []
    for m, r in rows.items():
        ms, fold = np.array(r["ms"]), np.array(r["fold"])
        at_best = [s is not None and s >= b - 1e-9 * max(1.0, abs(b))
                   for s, b in zip(r["scores"], best)]
        out.append({"inference": m, "median_ms": float(np.median(ms)),
                    "p90_ms": float(np.percentile(ms, 90)), "max_ms": float(ms.max()),
                    "fold_median_ms": [float(np.median(ms[fold == k])) for k in range(f + 1)],
                    "segments": n_segments, "labelled": r["labelled"], "correct": r["correct"],
                    "scenes": len(ms),
                    "scenes_optimal": None if m in RELAXATIONS else r["optimal"],
                    "scenes_at_best": (None if m == "qpbo" else int(np.sum(at_best)))})
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None, help="the Cornell data directory (else synthetic)")
    p.add_argument("--C", type=float, default=1.0)
    p.add_argument("--edge-features", default="paper",
                   help="the Cornell edge features (see load_cornell), with --data")
    p.add_argument("--methods", default=",".join(COMPARED_INFERENCE))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--pairwise-scale", type=float, default=1.0,
                   help="factor on the pairwise scores of the trained models (see "
                        "ParsimoniousMRFClassifier)")
    p.add_argument("--n-jobs", type=int, default=2)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    methods = [m for m in a.methods.split(",") if m]
    unknown = set(methods) - set(COMPARED_INFERENCE)
    if unknown:
        p.error(f"unknown methods {sorted(unknown)}; choose from {', '.join(COMPARED_INFERENCE)}")
    if a.repeat < 1:
        p.error("--repeat must be >= 1")

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    if not a.pairwise_scale >= 0 or not np.isfinite(a.pairwise_scale):
        p.error("--pairwise-scale must be a finite number >= 0")
    folds = (cornell_folds(a.data, a.C, a.time_limit, a.n_jobs, log, a.edge_features,
                           a.pairwise_scale) if a.data
             else synthetic_folds(a.C, a.time_limit, a.n_jobs, log, a.pairwise_scale))
    rows = time_backends(folds, methods, a.repeat, a.time_limit)
    source = (f"Cornell home scenes, authors' 4 folds, C={a.C:g}, edge features "
              f"{a.edge_features}") if a.data else \
        f"synthetic scene graphs, C={a.C:g}"
    if a.pairwise_scale != 1:
        source += f", pairwise scale {a.pairwise_scale:g}"
    print(f"Inference on {source} (ms per scene, best of {a.repeat}):")
    print(f"{'inference':15s} {'median':>8s} {'p90':>8s} {'max':>9s}  {'fold medians':28s} "
          f"{'labelled':>9s} {'correct':>8s} {'at best':>8s} {'proved':>7s}")
    for r in rows:
        folds_ms = ", ".join(f"{v:.1f}" for v in r["fold_median_ms"])
        at_best = _or_dash(r["scenes_at_best"], f"/{r['scenes']}")
        print(f"{r['inference']:15s} {r['median_ms']:8.1f} {r['p90_ms']:8.1f} "
              f"{r['max_ms']:9.1f}  {folds_ms:28s} {r['labelled']:>5d}/{r['segments']:<3d} "
              f"{r['correct']:8d} {at_best:>8s} {_or_dash(r['scenes_optimal']):>7s}")
    if a.json:
        with atomic_open(a.json, "w") as fh:
            json.dump({"source": source, "repeat": a.repeat, "rows": rows}, fh, indent=1)
    return rows


if __name__ == "__main__":
    warnings.simplefilter("once")
    main()
