"""Command line: ``python -m sklearn_scenecrf demo`` (also the ``scenecrf`` script).

``demo`` is the README's main job: it simulates office and home scans
(ray-cast RGB-D views of furnished rooms), runs the front end (segmentation,
node features, context edges), 4-fold cross-validates the node-only,
associative, non-associative and parsimonious models, prints the micro/macro
table and writes a labelled ``.ply`` and a PNG of ground truth beside
prediction for one held-out scene per kind.  With ``--data DIR`` it also runs the models on the
real Cornell home features.
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.model_selection import GroupKFold
from sklearn.pipeline import Pipeline

from . import ParsimoniousMRFClassifier, __version__
from .metrics import fold_average, labelling_scores

MODELS = ("node_only", "associative", "non_associative", "parsimonious")


def _cross_validate(graphs, folds, make, log, name):
    """Fold-averaged scores and the model fitted on the first fold."""
    per = []
    first = None
    t0 = time.perf_counter()
    for f, (tr, te) in enumerate(folds):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UserWarning)
            clf = make().fit([graphs[i] for i in tr])
        capped = any("did not reach tol" in str(w.message) for w in caught)
        first = clf if f == 0 else first
        test = [graphs[i] for i in te]
        per.append(labelling_scores([g.labels for g in test], clf.predict(test)))
        log(f"  {name}: fold {f + 1}/{len(folds)} micro {100 * per[-1]['micro_recall']:.1f} "
            f"({time.perf_counter() - t0:.1f}s{', stopped at max_iter' if capped else ''})")
    return fold_average(per), first


def _table(title, rows):
    print(f"\n{title}")
    print(f"{'model':18s} {'micro P':>8s} {'micro R':>8s} {'macro P':>8s} {'macro R':>8s}")
    for name, s in rows:
        print(f"{name:18s} {100 * s['micro_precision']:8.2f} {100 * s['micro_recall']:8.2f} "
              f"{100 * s['macro_precision']:8.2f} {100 * s['macro_recall']:8.2f}")


def _segmenter(n_jobs):
    from .segmentation import SceneSegmenter

    # the simulated views are 160 x 120, so points are sparser than in a
    # full-resolution Kinect scan: a wider neighbourhood keeps surfaces whole;
    # min_size gives about 35 segments a scene, as in the paper's scans
    return SceneSegmenter(radius=0.06, distance_threshold=0.02, angle_threshold=20,
                          voxel_size=0.015, min_size=200, n_jobs=n_jobs)


def _features(context_range, n_jobs):
    from .features import EdgeGraphBuilder, NodeFeaturizer

    return Pipeline([("nodes", NodeFeaturizer(n_jobs=n_jobs)),
                     ("edges", EdgeGraphBuilder(context_range=context_range, n_jobs=n_jobs))])


def _model(potentials, parts, args):
    from .binning import SceneGraphBinner

    return Pipeline([("bins", SceneGraphBinner()),
                     ("mrf", ParsimoniousMRFClassifier(
                         C=args.C, potentials=potentials, object_parts=parts,
                         train_inference=args.train_inference, inference=args.inference,
                         tol=args.tol, max_iter=args.max_iter, n_jobs=args.n_jobs,
                         random_state=args.random_state))])


def demo(args):
    from .io import write_labelled_scene
    from .plotting import plot_labelled_scene, point_labels
    from .simulate import HOME_OBJECT_PARTS, OFFICE_OBJECT_PARTS, make_indoor_scenes

    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    parts_of = {"office": OFFICE_OBJECT_PARTS, "home": HOME_OBJECT_PARTS}
    ranges = {"office": 0.3, "home": 0.6}  # the paper's best context ranges
    for k, kind in enumerate(args.kinds.split(",")):
        t = time.perf_counter()
        scenes = make_indoor_scenes(args.n_scenes, kind=kind,
                                    random_state=args.random_state + k)
        log(f"{kind}: simulated {len(scenes)} scenes, "
            f"{sum(s.n_points for s in scenes)} points ({time.perf_counter() - t:.1f}s)")
        t = time.perf_counter()
        scenes = _segmenter(args.n_jobs).fit_transform(scenes)
        graphs = _features(ranges[kind], args.n_jobs).fit_transform(scenes)
        log(f"{kind}: segmented and featurised: {sum(g.n_nodes for g in graphs)} segments, "
            f"{sum(g.n_edges for g in graphs)} directed edges ({time.perf_counter() - t:.1f}s)")
        folds = list(GroupKFold(4).split(graphs, groups=np.arange(len(graphs))))
        rows, first_fold = [], {}
        for pot in MODELS:
            make = lambda pot=pot: _model(pot, parts_of[kind], args)  # noqa: E731
            scores, first_fold[pot] = _cross_validate(graphs, folds, make, log,
                                                      f"{kind} {pot}")
            rows.append((pot, scores))
        _table(f"Simulated {kind} scenes, 4-fold CV ({len(graphs)} scenes):", rows)
        # a picture and a labelled cloud of a scene held out of the first
        # fold, labelled by that fold's parsimonious model
        i = int(folds[0][1][0])
        model = first_fold["parsimonious"]
        pred = point_labels(scenes[i], graphs[i], model.predict([graphs[i]])[0])
        ply = out_dir / f"{kind}_prediction.ply"
        png = out_dir / f"{kind}_prediction.png"
        write_labelled_scene(scenes[i], ply, pred)
        plot_labelled_scene(scenes[i], pred, path=png)
        log(f"{kind}: wrote {ply} and {png}")
    log(f"done in {time.perf_counter() - t_start:.0f}s")
    if args.data:
        from .datasets import load_cornell

        b = load_cornell(args.data, "home")
        parts = [[b.class_names[c] for c in obj] for obj in b.object_parts]
        rows = []
        for pot in args.cornell_models.split(","):
            make = lambda pot=pot: ParsimoniousMRFClassifier(  # noqa: E731
                C=args.cornell_C, potentials=pot, object_parts=parts, n_jobs=args.n_jobs,
                time_limit=30.0)
            rows.append((pot, _cross_validate(b.graphs, b.folds, make, log, pot)[0]))
        _table("Cornell home scenes (authors' 4 folds):", rows)
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog="scenecrf", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"sklearn-scenecrf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="cross-validate the four models on built-in data")
    d.add_argument("--n-scenes", type=int, default=8, help="simulated scenes per kind")
    d.add_argument("--kinds", default="office,home")
    d.add_argument("--C", type=float, default=1.0)
    d.add_argument("--train-inference", default="qpbo_complete")
    d.add_argument("--inference", default="qpbo_complete")
    d.add_argument("--tol", type=float, default=0.08)
    d.add_argument("--max-iter", type=int, default=40)
    d.add_argument("--out", default="scenecrf_demo", help="directory for the .ply and .png")
    d.add_argument("--random-state", type=int, default=0)
    d.add_argument("--n-jobs", type=int, default=2, help="worker processes (default 2)")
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
