"""Does context help on simulated scans?  Node-only against the parsimonious MRF.

    python benchmarks/simulated_context.py [--kind office] [--n-scenes 16] [--C 1] [--tol 0.003]
        [--random-state 100] [--color-threshold 0.15] [--json out.json]

Simulates scenes, runs the demo's front end (segmentation, node features,
context edges), then 4-fold ``GroupKFold`` by scene with the binning fitted
inside every fold, and prints micro and macro precision/recall per model,
averaged over folds as in the paper.
"""

import argparse
import json
import sys
import time
import warnings

import numpy as np
from sklearn.base import clone
from sklearn.model_selection import GroupKFold

from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline
from sklearn_scenecrf.metrics import fold_average, labelling_scores
from sklearn_scenecrf.pointcloud import HOME_OBJECT_PARTS, OFFICE_OBJECT_PARTS
from sklearn_scenecrf.utils._atomic import atomic_open


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kind", default="office", choices=["office", "home"])
    p.add_argument("--n-scenes", type=int, default=16)
    p.add_argument("--models", default="node_only,parsimonious")
    p.add_argument("--C", type=float, default=1.0)
    p.add_argument("--tol", type=float, default=0.003)
    p.add_argument("--max-iter", type=int, default=300)
    p.add_argument("--train-inference", default="qpbo_complete")
    p.add_argument("--inference", default="qpbo_complete")
    p.add_argument("--n-jobs", type=int, default=2)
    p.add_argument("--random-state", type=int, default=100)
    p.add_argument("--color-threshold", type=float, default=0.15,
                   help="SceneSegmenter's colour test (0 for geometry only, as the demo)")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    t = time.perf_counter()
    scenes = make_indoor_scenes(args.n_scenes, kind=args.kind, random_state=args.random_state)
    parts = OFFICE_OBJECT_PARTS if args.kind == "office" else HOME_OBJECT_PARTS
    recipe = make_scene_pipeline(
        n_jobs=args.n_jobs, segment__color_threshold=args.color_threshold or None,
        edges__context_range=0.3 if args.kind == "office" else 0.6, mrf__C=args.C,
        mrf__object_parts=parts, mrf__train_inference=args.train_inference,
        mrf__inference=args.inference, mrf__tol=args.tol, mrf__max_iter=args.max_iter,
        mrf__random_state=args.random_state)
    graphs = recipe[:3].fit_transform(scenes)
    print(f"{args.kind}: {len(graphs)} scenes, {sum(g.n_nodes for g in graphs)} segments "
          f"({time.perf_counter() - t:.0f}s)", file=sys.stderr)
    folds = list(GroupKFold(4).split(graphs, groups=np.arange(len(graphs))))
    rows = []
    for pot in args.models.split(","):
        per, t = [], time.perf_counter()
        for tr, te in folds:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                m = clone(recipe[3:]).set_params(mrf__potentials=pot)
                m.fit([graphs[i] for i in tr])
            per.append(labelling_scores([graphs[i].labels for i in te],
                                        m.predict([graphs[i] for i in te])))
        avg = fold_average(per)
        rows.append({"model": pot, **{k: 100 * float(v) for k, v in avg.items()},
                     "per_fold_micro": [100 * float(s["micro_recall"]) for s in per],
                     "seconds": time.perf_counter() - t})
    print(f"{'model':14s} {'micro P':>8s} {'micro R':>8s} {'macro P':>8s} {'macro R':>8s}  folds")
    for r in rows:
        print(f"{r['model']:14s} {r['micro_precision']:8.2f} {r['micro_recall']:8.2f} "
              f"{r['macro_precision']:8.2f} {r['macro_recall']:8.2f}  "
              + " ".join(f"{v:.1f}" for v in r["per_fold_micro"]))
    if args.json:
        with atomic_open(args.json, "w") as fh:
            json.dump({"args": vars(args), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
