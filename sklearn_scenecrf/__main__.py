"""Command line: ``python -m sklearn_scenecrf demo`` (also the ``scenecrf`` script).

``demo`` is the README's main job: it makes synthetic scene graphs whose
classes can only be told apart with context, 4-fold cross-validates the
node-only, associative, non-associative and parsimonious models, and prints
the micro/macro table.  With ``--data DIR`` it also runs the models on the
real Cornell home features.
"""

import argparse
import sys
import time

import numpy as np
from sklearn.model_selection import GroupKFold

from . import ParsimoniousMRFClassifier, __version__, make_scene_graphs
from .metrics import fold_average, labelling_scores

MODELS = ("node_only", "associative", "non_associative", "parsimonious")


def _cross_validate(graphs, folds, make, log, name):
    per = []
    t0 = time.perf_counter()
    for f, (tr, te) in enumerate(folds):
        clf = make().fit([graphs[i] for i in tr])
        test = [graphs[i] for i in te]
        per.append(labelling_scores([g.labels for g in test], clf.predict(test)))
        log(f"  {name}: fold {f + 1}/{len(folds)} micro {100 * per[-1]['micro_recall']:.1f} "
            f"({time.perf_counter() - t0:.1f}s)")
    return fold_average(per)


def _table(title, rows):
    print(f"\n{title}")
    print(f"{'model':18s} {'micro P':>8s} {'micro R':>8s} {'macro P':>8s} {'macro R':>8s}")
    for name, s in rows:
        print(f"{name:18s} {100 * s['micro_precision']:8.2f} {100 * s['micro_recall']:8.2f} "
              f"{100 * s['macro_precision']:8.2f} {100 * s['macro_recall']:8.2f}")


def demo(args):
    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    graphs, parts = make_scene_graphs(args.n_scenes, n_object_types=3, noise=0.8,
                                      random_state=args.random_state,
                                      return_object_parts=True)
    folds = list(GroupKFold(4).split(graphs, groups=np.arange(len(graphs))))
    log(f"synthetic scene graphs: {len(graphs)} scenes, "
        f"{sum(g.n_nodes for g in graphs)} segments, 4-fold CV")
    rows = []
    for pot in MODELS:
        make = lambda pot=pot: ParsimoniousMRFClassifier(  # noqa: E731
            C=args.C, potentials=pot, object_parts=parts, n_jobs=args.n_jobs)
        rows.append((pot, _cross_validate(graphs, folds, make, log, pot)))
    _table("Synthetic scenes (top parts look alike; only context tells them apart):", rows)
    if args.data:
        from .datasets import load_cornell

        b = load_cornell(args.data, "home")
        parts = [[b.class_names[c] for c in obj] for obj in b.object_parts]
        rows = []
        for pot in args.cornell_models.split(","):
            make = lambda pot=pot: ParsimoniousMRFClassifier(  # noqa: E731
                C=args.cornell_C, potentials=pot, object_parts=parts, n_jobs=args.n_jobs,
                time_limit=30.0)
            rows.append((pot, _cross_validate(b.graphs, b.folds, make, log, pot)))
        _table("Cornell home scenes (authors' 4 folds):", rows)
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog="scenecrf", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"sklearn-scenecrf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="cross-validate the four models on built-in data")
    d.add_argument("--n-scenes", type=int, default=40)
    d.add_argument("--C", type=float, default=10.0)
    d.add_argument("--random-state", type=int, default=0)
    d.add_argument("--n-jobs", type=int, default=None)
    d.add_argument("--data", default=None, help="Cornell data directory (optional)")
    d.add_argument("--cornell-models", default="node_only",
                   help="comma-separated models to run on the Cornell data")
    d.add_argument("--cornell-C", type=float, default=100.0)
    d.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.command == "demo":
        if args.n_scenes < 4:
            p.error("--n-scenes must be at least 4 (4-fold cross-validation)")
        return demo(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
