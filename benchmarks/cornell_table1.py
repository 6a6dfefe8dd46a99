"""Reproduce Table 1 of Koppula et al. (2011) on the real Cornell features.

    python benchmarks/cornell_table1.py --data ../shared/data/cornell [--json out.json]
        [--kind home|office] [--rows chance,svm_node_only_image,...] [--C 100]
        [--C-grid 0.01,1,100] [--edge-scale auto] [--train-inference lp] [--max-iter 300]
        [--tol 0.001] [--time-limit 10] [--n-jobs 2]

4-fold cross-validation on the authors' split, figures averaged over folds as
in the paper.  C is chosen per outer fold by an inner 3-fold GroupKFold on the
training scenes (as the paper chose it by cross-validation) unless ``--C`` is
given.  The node-only rows on feature subsets use the raw node features,
binned as the authors did (10 quantile stumps fitted on the training folds).
A directory with only raw node features for a kind gets the node-only rows
with a 4-fold GroupKFold by scene; the rows that need edges are skipped.
"""

import argparse
import json
import sys
import time
import warnings

import numpy as np
from sklearn.model_selection import GroupKFold

from sklearn_scenecrf import ParsimoniousMRFClassifier, SceneGraph
from sklearn_scenecrf.binning import QuantileStumpBinner
from sklearn_scenecrf.datasets import load_cornell
from sklearn_scenecrf.metrics import fold_average, labelling_scores

PAPER = {  # (micro P/R, macro P, macro R) for home and office, Table 1
    "home": {"chance": (29.38, 5.88, 5.88), "svm_node_only_image": (38.00, 15.03, 14.50),
             "svm_node_only_shape": (56.25, 35.90, 36.52),
             "svm_node_only": (56.50, 37.18, 34.73), "svm_mrf_assoc": (62.50, 44.65, 38.34),
             "svm_mrf_nonassoc": (72.38, 57.82, 53.62),
             "svm_mrf_parsimon": (73.38, 56.81, 54.80)},
    "office": {"chance": (26.23, 5.88, 5.88), "svm_node_only_image": (46.67, 35.73, 31.67),
               "svm_node_only_shape": (75.36, 64.56, 60.88),
               "svm_node_only": (77.97, 69.44, 66.23), "svm_mrf_assoc": (75.94, 63.89, 61.79),
               "svm_mrf_nonassoc": (81.45, 76.79, 70.07),
               "svm_mrf_parsimon": (84.06, 80.52, 72.64)},
}
NODE_ROWS = {"svm_node_only_image": "image", "svm_node_only_shape": "shape",
             "svm_node_only": "image+shape"}
MRF_ROWS = {"svm_mrf_assoc": "associative", "svm_mrf_nonassoc": "non_associative",
            "svm_mrf_parsimon": "parsimonious"}
ALL_ROWS = ["chance", *NODE_ROWS, *MRF_ROWS, "inference"]
IMAGE_PREFIXES = ("H_hist", "S_hist", "V_hist", "HAvg", "SAvg", "VAvg", "HOG")


def feature_columns(names, subset):
    image = np.array([n.startswith(IMAGE_PREFIXES) for n in names])
    return {"image": image, "shape": ~image, "image+shape": np.ones(len(names), bool)}[subset]


def raw_graphs(bunch):
    """Raw-feature node-only graphs: the svm_struct segments if present, else all mapped ones."""
    raw = bunch.raw
    if bunch.graphs:
        key = {(s, g): r for r, (s, g) in enumerate(zip(raw.scene, raw.segment))}
        out = []
        for g in bunch.graphs:
            rows = [key.get((int(g.scene_id), int(s))) for s in g.segment_ids]
            if any(r is None for r in rows):
                raise ValueError(f"scene {g.scene_id}: segments missing from the raw features")
            out.append(SceneGraph(raw.data[rows], labels=g.labels, scene_id=g.scene_id))
        return out
    ok = np.array([lab is not None for lab in raw.labels])
    out = []
    for s in np.unique(raw.scene[ok]):
        m = ok & (raw.scene == s)
        out.append(SceneGraph(raw.data[m], labels=raw.labels[m].astype(str), scene_id=str(s)))
    return out


def binned(graphs, cols, train_idx):
    binner = QuantileStumpBinner(10).fit(np.vstack([graphs[i].node_features[:, cols]
                                                    for i in train_idx]))
    return [SceneGraph(binner.transform(g.node_features[:, cols]), labels=g.labels,
                       scene_id=g.scene_id) for g in graphs], binner


def choose_C(make, graphs, grid, n_inner=3):
    """Inner GroupKFold over the training scenes: the C with the best micro recall."""
    if len(grid) == 1:
        return grid[0], {}
    groups = np.arange(len(graphs))
    scores = {}
    for C in grid:
        s = []
        for tr, te in GroupKFold(n_inner).split(graphs, groups=groups):
            clf = make(C).fit([graphs[i] for i in tr])
            s.append(labelling_scores([graphs[i].labels for i in te],
                                      clf.predict([graphs[i] for i in te]))["micro_recall"])
        scores[C] = float(np.mean(s))
    return max(scores, key=scores.get), scores


def run_row(name, make, graphs, folds, grid, log, inference=None):
    per_fold, secs, chosen = [], [], []
    for f, (tr, te) in enumerate(folds):
        train = [graphs[i] for i in tr]
        test = [graphs[i] for i in te]
        C, inner = choose_C(make, train, grid)
        clf = make(C)
        t = time.perf_counter()
        clf.fit(train)
        fit_s = time.perf_counter() - t
        chosen.append(C)
        for inf in inference or [None]:
            t = time.perf_counter()
            runs = clf._infer(test, inf)
            sec = [r[3] if r[3] is not None else np.nan for r in runs]
            pred = clf._decode(runs)
            s = labelling_scores([g.labels for g in test], pred)
            per_fold.append((inf, s))
            secs.append((inf, np.nanmedian(sec) if np.isfinite(sec).any() else
                         (time.perf_counter() - t) / len(test)))
            log(f"  {name} fold {f + 1} C={C:g} inference={inf or clf.inference}: "
                f"micro P {100 * s['micro_precision']:.2f} R {100 * s['micro_recall']:.2f} "
                f"macro P {100 * s['macro_precision']:.2f} R {100 * s['macro_recall']:.2f} "
                f"median {secs[-1][1]:.3f} s/scene "
                f"(fit {fit_s:.1f}s, {clf.n_iter_} rounds{', inner ' + str(inner) if inner else ''})")
    out = []
    for inf in inference or [None]:
        avg = fold_average([s for i, s in per_fold if i == inf])
        out.append((inf, avg, float(np.median([t for i, t in secs if i == inf])), chosen))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="the Cornell data directory")
    p.add_argument("--kind", default="home", choices=["home", "office"])
    p.add_argument("--rows", default=",".join(ALL_ROWS))
    p.add_argument("--C", type=float, default=None, help="skip the inner search")
    p.add_argument("--C-grid", default="0.01,1,100")
    p.add_argument("--edge-scale", default="auto",
                   help="edge-feature scale of the MRF rows: a number or 'auto'")
    p.add_argument("--train-inference", default="lp")
    p.add_argument("--max-iter", type=int, default=300)
    p.add_argument("--tol", type=float, default=1e-3,
                   help="cutting-plane tolerance of the MRF rows (a share of segments)")
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="seconds per scene for inference in prediction")
    p.add_argument("--n-jobs", type=int, default=None)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    unknown = set(rows) - set(ALL_ROWS)
    if unknown:
        p.error(f"unknown rows {sorted(unknown)}; choose from {ALL_ROWS}")
    grid = [args.C] if args.C is not None else [float(c) for c in args.C_grid.split(",")]
    edge_scale = args.edge_scale if args.edge_scale == "auto" else float(args.edge_scale)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    bunch = load_cornell(args.data, args.kind)
    paper = PAPER[args.kind]
    if bunch.folds:
        folds = bunch.folds
    else:
        log(f"no fold files for {args.kind}: 4-fold GroupKFold by scene")
        folds = None
    results = []

    def add(features, algorithm, inference, s, sec):
        results.append({"features": features, "algorithm": algorithm, "inference": inference,
                        "micro_precision": 100 * s["micro_precision"],
                        "micro_recall": 100 * s["micro_recall"],
                        "macro_precision": 100 * s["macro_precision"],
                        "macro_recall": 100 * s["macro_recall"],
                        "seconds_per_scene": sec})

    graphs_raw = raw_graphs(bunch) if bunch.raw is not None else None
    if folds is None:
        groups = np.arange(len(graphs_raw))
        folds = list(GroupKFold(4).split(graphs_raw, groups=groups))
    base = bunch.graphs or graphs_raw

    if "chance" in rows:
        per = []
        for tr, te in folds:
            lab = np.concatenate([base[i].labels for i in tr])
            vals, cnt = np.unique(lab, return_counts=True)
            top = vals[np.argmax(cnt)]
            per.append(labelling_scores([base[i].labels for i in te],
                                        [np.full(base[i].n_nodes, top) for i in te]))
        add("none", "chance", None, fold_average(per), 0.0)

    for row, subset in NODE_ROWS.items():
        if row not in rows:
            continue
        if graphs_raw is None:
            log(f"skipping {row}: no raw node features")
            continue
        cols = feature_columns(bunch.raw.feature_names, subset)
        per, fits = [], []
        for f, (tr, te) in enumerate(folds):
            gb, _ = binned(graphs_raw, cols, tr)
            make = lambda C: ParsimoniousMRFClassifier(  # noqa: E731
                C=C, potentials="node_only", max_iter=args.max_iter, n_jobs=args.n_jobs)
            res = run_row(f"{row} [fold {f + 1}]", make, gb, [(tr, te)], grid, log)
            per.append(res[0][1])
        add(subset, "svm_node_only", None, fold_average(per), 0.0)

    if bunch.graphs and graphs_raw is not None and "svm_node_only" in rows:
        # how close is our binning to the shipped bits (stumps fitted on all segments)?
        allraw = np.vstack([g.node_features for g in graphs_raw])
        bits = QuantileStumpBinner(10).fit(allraw).transform(allraw)
        shipped = np.vstack([g.node_features for g in bunch.graphs])
        log(f"binning check: {100 * np.mean(bits == shipped):.2f} % of node bits equal the "
            "shipped ones (stumps from all segments)")

    object_parts = [[bunch.class_names[c] for c in obj] for obj in bunch.object_parts]
    need_edges = [r for r in MRF_ROWS if r in rows] + (["inference"] if "inference" in rows else [])
    if need_edges and not bunch.graphs:
        log(f"skipping {need_edges}: no svm_struct scenes with edges for {args.kind}")
    elif need_edges:
        for row, pot in MRF_ROWS.items():
            want_inf = row == "svm_mrf_parsimon" and "inference" in rows
            if row not in rows and not want_inf:
                continue
            make = lambda C, pot=pot: ParsimoniousMRFClassifier(  # noqa: E731
                C=C, potentials=pot, object_parts=object_parts, edge_scale=edge_scale,
                train_inference=args.train_inference, max_iter=args.max_iter,
                tol=args.tol, time_limit=args.time_limit, n_jobs=args.n_jobs)
            infs = ["mip", "lp", "qpbo", "qpbo_complete"] if want_inf else ["mip"]
            for inf, avg, sec, chosen in run_row(row, make, bunch.graphs, folds, grid, log, infs):
                if inf == "mip" and row in rows:
                    add("image+shape & context", row, "mip", avg, sec)
                if want_inf:
                    add("image+shape & context", "svm_mrf_parsimon (inference)", inf, avg, sec)

    # table beside the paper
    print(f"\nTable 1 ({args.kind} scenes, {len(folds)} folds, C grid {grid}):")
    print(f"{'features':24s} {'algorithm':30s} {'inference':14s} {'micro P':>8s} {'micro R':>8s} "
          f"{'macro P':>8s} {'macro R':>8s} {'s/scene':>8s}  paper (micro, macro P, macro R)")
    for r in results:
        key = r["algorithm"] if r["algorithm"] != "svm_node_only" else \
            {"image": "svm_node_only_image", "shape": "svm_node_only_shape"}.get(r["features"], "svm_node_only")
        ref = paper.get(key, None)
        if r["algorithm"].endswith("(inference)"):
            ref = None
        ref_s = "" if ref is None else f"  {ref[0]:.2f} {ref[1]:.2f} {ref[2]:.2f}"
        print(f"{r['features']:24s} {r['algorithm']:30s} {str(r['inference'] or '-'):14s} "
              f"{r['micro_precision']:8.2f} {r['micro_recall']:8.2f} {r['macro_precision']:8.2f} "
              f"{r['macro_recall']:8.2f} {r['seconds_per_scene']:8.4f}{ref_s}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"kind": args.kind, "C_grid": grid, "rows": results}, fh, indent=1)
    return results


if __name__ == "__main__":
    warnings.simplefilter("once")
    main()
