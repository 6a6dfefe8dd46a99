"""Segmenting real Kinect tabletop frames on their pixel grid, against SceneSegmenter.

    python benchmarks/real_tabletop.py [--data ../shared/data/mosd] [--frames test55,test56]
        [--no-baseline] [--param window=5 --param core_steps=3,6 ...] [--json out.json]

The ten "complex scene" frames of the modified Object Segmentation Database
(``../shared/data/mosd``, read its README; skipped with a message where
absent): 640 x 480 organised PCD files, compressed, about 40 % NaN, with
per-point labels (1-9 the table, 20-29 the first object, 30-39 the
second, ...).  Two of the ten files are stored unorganised (their NaN points
dropped); they are put back on their grid through PCL's Kinect intrinsics
(fx = fy = 525, cx = 319.5, cy = 239.5), which every point fits to 1e-4 pixel.

Per frame, in one run (so that the ratio is honest):

* ``read_s``: :func:`read_organised` (the LZF decoding included: compiled, or pure
  Python without numba);
* ``grid_s``: :func:`segment_organised` with its defaults (normals included),
  or with the ``--param NAME=VALUE`` settings (a number, ``none``, or
  comma-separated integers for ``core_steps``);
* ``segmenter_s``: ``SceneSegmenter(radius=0.02, distance_threshold=0.01,
  angle_threshold=20, min_size=100, up="auto")`` on the frame as a Scene (its
  grid kept): it segments on the grid, with these settings those of
  :func:`segment_organised`'s defaults, and ``segmenter_same`` says whether
  its segments are ``grid``'s (without ``--param``);
* ``baseline_s``: the same with ``grid=False``, on the frame's valid points
  as a cloud (unless ``--no-baseline``), what issue 34 measured;
* for each: ``purity`` (the share of the segmented valid points that carry
  their segment's majority instance: the point-weighted mean purity),
  ``covered`` (share of the valid points in some segment), ``pure_share``
  (share of the valid points in segments of purity >= 0.9),
  ``per_object`` (segments whose majority is an object, averaged over the
  frame's objects, the table left out) and ``per_instance`` (the same with
  the table counted as one more instance);
* ``up_deg``: the angle between :func:`estimate_up` (no prior, no
  viewpoint: geometry alone; ``up_s`` its time with its normals) and the
  normal of the plane fitted by least squares (SVD) to the frame's
  table-labelled points, oriented towards the camera (the camera is above
  the table); ``up_camera_deg`` the same with the camera's knowledge
  (``prior=(0, -1, 0)``, ``viewpoint=(0, 0, 0)``).

With ``--labelling`` (or ``--labelling-only``), table against object is then
learned with leave-one-frame-out training: each frame's segments (the grid
segmentation's), in a gravity frame (the points rotated so that
:func:`estimate_up` with the camera's knowledge is +z), are labelled by
``make_scene_pipeline(segment="passthrough", ...)`` fitted on the nine other
frames, node-only and the MRF (the recipe's default potentials); the segment
predictions go to every valid point (a point in no segment takes its
nearest segmented point's label) and are scored per point over the labelled
points: point accuracy and mIoU (:func:`sklearn_scenecrf.metrics.point_scores`).

Instances: labels 1-9 are the table (one instance); an object's label
``L >= 20`` is instance ``L // 10`` (its disjoint visible pieces, ``L`` within
one decade, are one object).  The targets of issue 34 are checked on the
summary (median times, their ratio, means over frames, the up angle on every
frame) and printed with the table.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from sklearn_scenecrf.pointcloud import SceneSegmenter, align_to_gravity, estimate_up
from sklearn_scenecrf.pointcloud._organised import (
    OrganisedFrame,
    read_organised,
    segment_organised,
)
from sklearn_scenecrf.utils._atomic import atomic_open

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "mosd"

#: PCL's default Kinect intrinsics (fx, fy, cx, cy), for the files stored unorganised.
KINECT_INTRINSICS = (525.0, 525.0, 319.5, 239.5)

#: The SceneSegmenter settings of issue 34's measurement.
BASELINE = {"radius": 0.02, "distance_threshold": 0.01, "angle_threshold": 20,
            "min_size": 100}

TARGETS = {  # name: (summary key, comparison, bound)
    "median grid time <= 3 s": ("grid_s_median", "<=", 3.0),
    "grid / baseline median time <= 1/5": ("time_ratio", "<=", 0.2),
    "mean purity >= 0.985": ("purity_mean", ">=", 0.985),
    "valid points in a segment >= 98 %": ("covered_mean", ">=", 0.98),
    "valid points in segments of purity >= 0.9: >= 97 %": ("pure_share_mean", ">=", 0.97),
    "segments per object <= 3": ("per_object_mean", "<=", 3.0),
    "segments per instance (table too) <= 3": ("per_instance_mean", "<=", 3.0),
    "up within 2 degrees on every frame": ("up_deg_max", "<=", 2.0),
}

#: The two models of the labelling section: pipeline overrides.
LABEL_MODELS = {"node_only": {"mrf__potentials": "node_only"}, "mrf": {}}
LABEL_TARGETS = {"point accuracy >= 0.97": ("accuracy", 0.97), "mIoU >= 0.94": ("mIoU", 0.94)}


def instances(labels):
    """Instance ids from mOSD labels: 1 the table (1-9), ``L // 10`` an object, -1 none."""
    labels = np.asarray(labels, dtype=np.int64)
    return np.where(labels <= 0, -1, np.where(labels < 10, 1, labels // 10))


def frame_metrics(segments, truth, table=1):
    """Agreement of segments with ground-truth instances on a frame's valid points.

    Parameters
    ----------
    segments : array-like of int, shape (n,)
        Segment ids of the valid points, ``-1`` for a point in no segment.
    truth : array-like of int, shape (n,)
        Ground-truth instance of each valid point (``-1``: unlabelled, left out
        of every figure).
    table : int, default=1
        The instance that is the table, not an object.

    Returns
    -------
    metrics : dict
        ``purity``: majority points over segmented labelled points (the
        point-weighted mean purity of the segments); ``covered``: segmented
        over labelled points; ``pure_share``: points in segments of purity
        >= 0.9 over labelled points; ``per_object``: segments whose majority
        instance is an object, averaged over the objects present (a
        segment's majority: the most frequent instance, ties to the
        smaller id); ``per_instance``: the same over every instance, the
        table included; ``segments``: segments with a labelled point.
    """
    seg = np.asarray(segments, dtype=np.int64).reshape(-1)
    gt = np.asarray(truth, dtype=np.int64).reshape(-1)
    if seg.shape != gt.shape:
        raise ValueError(f"segments and truth must have one entry per point, got "
                         f"{seg.shape} and {gt.shape}")
    labelled = gt >= 0
    if not labelled.any():
        raise ValueError("no labelled point")
    inside = labelled & (seg >= 0)
    present = np.unique(gt[labelled])
    out = {"covered": float(inside.sum() / labelled.sum())}
    if not inside.any():
        return dict(out, purity=float("nan"), pure_share=0.0, per_object=0.0,
                    per_instance=0.0, segments=0)
    s_ids, s = np.unique(seg[inside], return_inverse=True)
    g_ids, g = np.unique(gt[inside], return_inverse=True)
    table_ = np.zeros((len(s_ids), len(g_ids)), np.int64)
    np.add.at(table_, (s.reshape(-1), g.reshape(-1)), 1)
    size = table_.sum(axis=1)
    top = table_.max(axis=1)
    major = g_ids[table_.argmax(axis=1)]  # argmax: ties to the smaller instance id
    purity = top / size
    count = np.array([np.sum(major == k) for k in present])
    objects = present != table
    out.update(purity=float(top.sum() / size.sum()),
               pure_share=float(size[purity >= 0.9].sum() / labelled.sum()),
               per_object=float(count[objects].mean()) if objects.any() else float("nan"),
               per_instance=float(count.mean()), segments=int(len(s_ids)))
    return out


def table_normal(points, truth, table=1):
    """Unit normal of the least-squares (SVD) plane of the table's points, towards the
    camera at the origin."""
    t = points[truth == table]
    if len(t) < 3:
        raise ValueError("fewer than 3 table points")
    c = t.mean(axis=0)
    n = np.linalg.svd(t - c, full_matrices=False)[2][2]
    return n if n @ -c >= 0 else -n


def angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b),
                                              -1.0, 1.0))))


def parse_param(text):
    """``NAME=VALUE`` -> (name, value): an int, a float, None, or a tuple of ints."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    value = value.strip()
    if value.lower() == "none":
        return name.strip(), None
    try:
        if "," in value:
            return name.strip(), tuple(int(v) for v in value.split(","))
        return name.strip(), int(value) if value.lstrip("-").isdigit() else float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: not a number: {value!r}") from None


def run_frame(path, baseline=True, params=None, scenes=None):
    t = time.perf_counter()
    frame = read_organised(path, intrinsics=KINECT_INTRINSICS)
    row = {"frame": path.stem, "read_s": time.perf_counter() - t,
           "regridded": bool(frame.metadata["regridded"]), "valid": frame.n_valid}
    valid = frame.valid
    truth = instances(frame.labels)[valid]
    t = time.perf_counter()
    seg = segment_organised(frame, **(params or {}))
    row["grid_s"] = time.perf_counter() - t
    row.update({f"grid_{k}": v for k, v in frame_metrics(seg[valid], truth).items()})
    scene = frame.to_scene()
    t = time.perf_counter()
    (out,) = SceneSegmenter(**BASELINE, up="auto").fit_transform([scene])
    row["segmenter_s"] = time.perf_counter() - t
    row["segmenter_same"] = bool(np.array_equal(out.segments, seg[valid]))
    if baseline:
        t = time.perf_counter()
        (out,) = SceneSegmenter(**BASELINE, up="auto", grid=False).fit_transform([scene])
        row["baseline_s"] = time.perf_counter() - t
        row.update({f"baseline_{k}": v for k, v in frame_metrics(out.segments, truth).items()})
    normal = table_normal(frame.points[valid], truth)
    t = time.perf_counter()
    up = estimate_up(frame.points)
    row["up_s"] = time.perf_counter() - t
    row["up_deg"] = angle_deg(up, normal)
    up_camera = estimate_up(frame.points, prior=(0, -1, 0), viewpoint=(0, 0, 0))
    row["up_camera_deg"] = angle_deg(up_camera, normal)
    if scenes is not None:
        scenes.append(labelled_scene(frame, seg, up_camera, path.stem))
    return row


def labelled_scene(frame, segments, up, name):
    """The segmented valid pixels as a Scene with z up and labels "table"/"object"."""
    scene = frame.to_scene(segments=segments)
    lab = scene.labels
    classes = np.where(lab >= 20, "object", np.where(lab >= 1, "table", ""))
    return align_to_gravity(scene.replace(labels=classes, name=name), up, warn_angle=None)


def fit_model(train, overrides, select_c):
    """The recipe fitted on ``train``; with ``select_c``, C chosen by 3-fold inner CV."""
    from sklearn.model_selection import GridSearchCV

    from sklearn_scenecrf import make_scene_pipeline, scene_scorer

    pipe = make_scene_pipeline(segment="passthrough", **overrides)
    if not select_c:
        return pipe.fit(train)
    search = GridSearchCV(pipe, {"mrf__C": list(select_c)}, cv=3,
                          scoring=scene_scorer("accuracy")).fit(train)
    return search.best_estimator_


def labelling(scenes, select_c=None):
    """Leave-one-frame-out table-against-object scores of both models."""
    from sklearn_scenecrf import predict_points
    from sklearn_scenecrf.metrics import point_scores

    rows, per_model = [], {m: ([], []) for m in LABEL_MODELS}
    for i, test in enumerate(scenes):
        train = scenes[:i] + scenes[i + 1:]
        row = {"frame": test.name}
        for model, overrides in LABEL_MODELS.items():
            t = time.perf_counter()
            pipe = fit_model(train, overrides, select_c)
            (pred,) = predict_points(pipe, [test])  # points in no segment: the nearest's
            row[f"{model}_C"] = float(pipe.named_steps["mrf"].C)
            row[f"{model}_s"] = time.perf_counter() - t
            sc = point_scores(test.labels, pred, labels=["table", "object"])
            row[f"{model}_accuracy"], row[f"{model}_mIoU"] = sc["accuracy"], sc["mIoU"]
            per_model[model][0].append(test.labels)
            per_model[model][1].append(pred)
        rows.append(row)
        print(f"{test.name}: " + ", ".join(f"{m} acc {row[f'{m}_accuracy']:.4f} mIoU "
                                            f"{row[f'{m}_mIoU']:.4f}" for m in LABEL_MODELS),
              file=sys.stderr, flush=True)
    summary = {}
    for model, (yt, yp) in per_model.items():
        sc = point_scores(yt, yp, labels=["table", "object"])  # pooled over the ten frames
        summary[f"{model}_accuracy"], summary[f"{model}_mIoU"] = sc["accuracy"], sc["mIoU"]
        summary[f"{model}_iou"] = dict(zip(["table", "object"], sc["iou"].tolist()))
    targets = {}
    for model in LABEL_MODELS:
        for name, (key, bound) in LABEL_TARGETS.items():
            v = summary[f"{model}_{key}"]
            targets[f"{model}: {name}"] = {"value": v, "bound": bound, "met": bool(v >= bound)}
    for key in ("accuracy", "mIoU"):
        ok = summary[f"mrf_{key}"] >= summary[f"node_only_{key}"]
        targets[f"MRF at least as good as node-only ({key})"] = {
            "value": summary[f"mrf_{key}"] - summary[f"node_only_{key}"], "bound": 0.0,
            "met": bool(ok)}
    return rows, summary, targets


def summarise(rows):
    """Medians of the times, means (and worst frames) of the figures, the targets."""
    s = {}
    for k in ("read_s", "grid_s", "segmenter_s", "baseline_s", "up_s"):
        if all(k in r for r in rows):
            s[f"{k}_median"] = float(np.median([r[k] for r in rows]))
    if "baseline_s_median" in s:
        s["time_ratio"] = s["grid_s_median"] / s["baseline_s_median"]
        s["segmenter_time_ratio"] = s["segmenter_s_median"] / s["baseline_s_median"]
    s["segmenter_same_all"] = all(r["segmenter_same"] for r in rows)
    for who in ("grid", "baseline"):
        for k in ("purity", "covered", "pure_share", "per_object", "per_instance"):
            key = f"{who}_{k}"
            if all(key in r for r in rows):
                vals = [r[key] for r in rows]
                s[f"{key}_mean"] = float(np.mean(vals))
                s[f"{key}_worst"] = float(max(vals) if k.startswith("per_") else min(vals))
    s["up_deg_max"] = float(max(r["up_deg"] for r in rows))
    s["up_camera_deg_max"] = float(max(r["up_camera_deg"] for r in rows))
    targets = {}
    for name, (key, op, bound) in TARGETS.items():
        key = key if key in s else f"grid_{key}"
        if key not in s:
            continue  # the ratio without the baseline
        value = s[key]
        met = value <= bound if op == "<=" else value >= bound
        targets[name] = {"value": value, "bound": bound, "met": bool(met)}
    return s, targets


def print_table(rows, summary, targets):
    cols = [("frame", "frame", "{:>8s}"), ("read_s", "read s", "{:8.2f}"),
            ("grid_s", "grid s", "{:8.2f}"), ("segmenter_s", "segm s", "{:8.2f}"),
            ("baseline_s", "base s", "{:8.2f}"),
            ("grid_purity", "purity", "{:8.4f}"), ("baseline_purity", "b purity", "{:8.4f}"),
            ("grid_covered", "covered", "{:8.4f}"), ("grid_pure_share", "pure>=.9", "{:8.4f}"),
            ("baseline_pure_share", "b pure", "{:8.4f}"), ("grid_per_object", "per obj",
                                                             "{:8.2f}"),
            ("grid_per_instance", "per inst", "{:8.2f}"),
            ("baseline_per_object", "b p.obj", "{:8.2f}"), ("up_deg", "up deg", "{:8.3f}"),
            ("up_camera_deg", "up cam", "{:8.3f}")]
    cols = [c for c in cols if any(c[0] in r for r in rows)]
    print(" ".join(f"{h:>8s}" for _, h, _ in cols))
    for r in rows:
        print(" ".join(f.format(r[k]) if k in r else " " * 8 for k, _, f in cols))
    print()
    for k, v in summary.items():
        print(f"{k:28s} {v:.4f}")
    print()
    for name, t in targets.items():
        print(f"{'met' if t['met'] else 'NOT MET':8s} {name}: {t['value']:.4f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=str(DEFAULT_DATA),
                   help="folder of the mOSD test55-test64 PCD files")
    p.add_argument("--frames", default=None,
                   help="comma-separated frame names (default: every .pcd file)")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip SceneSegmenter (about 15-30 s a frame)")
    p.add_argument("--param", action="append", type=parse_param, default=[],
                   metavar="NAME=VALUE", help="a segment_organised parameter (repeatable)")
    p.add_argument("--labelling", action="store_true",
                   help="also learn table against object, leave one frame out")
    p.add_argument("--labelling-only", action="store_true",
                   help="the labelling section alone (implies --no-baseline)")
    p.add_argument("--select-C", default=None, metavar="C1,C2,...",
                   help="choose each model's C by 3-fold inner cross-validation (segment "
                        "accuracy) on the training frames of every fold, from these values")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.labelling_only:
        args.labelling, args.no_baseline = True, True
    params = dict(args.param)
    try:
        # also compiles (or loads) the kernels, outside the timings
        segment_organised(OrganisedFrame(np.ones((4, 4, 3)), colors=np.zeros((4, 4, 3))),
                          **params)
    except (TypeError, ValueError) as exc:
        p.error(f"--param: {exc}")
    data = Path(args.data)
    if not data.is_dir():
        print(f"skipped: no mOSD data at {data} (put the frames in ../shared/data/mosd "
              "or pass --data)", file=sys.stderr)
        return 0
    if args.frames:
        paths = [data / f"{f.strip()}.pcd" for f in args.frames.split(",") if f.strip()]
        missing = [str(q) for q in paths if not q.is_file()]
        if missing:
            p.error(f"--frames: no such file: {', '.join(missing)}")
    else:
        paths = sorted(data.glob("*.pcd"))
    if not paths:
        print(f"skipped: no .pcd file in {data}", file=sys.stderr)
        return 0
    rows, scenes = [], ([] if args.labelling else None)
    for path in paths:
        rows.append(run_frame(path, baseline=not args.no_baseline, params=params,
                              scenes=scenes))
        print(f"{path.stem}: grid {rows[-1]['grid_s']:.2f} s"
              + (f", baseline {rows[-1]['baseline_s']:.1f} s" if "baseline_s" in rows[-1]
                 else ""), file=sys.stderr, flush=True)
    summary, targets = summarise(rows)
    if not args.labelling_only:
        print_table(rows, summary, targets)
    result = {"frames": rows, "summary": summary, "targets": targets}
    if args.labelling:
        if len(scenes) < 2:
            p.error("--labelling needs at least two frames")
        select_c = [float(c) for c in args.select_C.split(",")] if args.select_C else None
        lrows, lsummary, ltargets = labelling(scenes, select_c)
        print()
        for r in lrows:
            print(" ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{v:>8s}"
                           for k, v in r.items()))
        for k, v in lsummary.items():
            print(f"{k:28s} {v if isinstance(v, dict) else round(v, 4)}")
        for name, t in ltargets.items():
            print(f"{'met' if t['met'] else 'NOT MET':8s} {name}: {t['value']:.4f}")
        result["labelling"] = {"frames": lrows, "summary": lsummary, "targets": ltargets}
    if args.json:
        with atomic_open(args.json, "w") as fh:
            json.dump({"command": " ".join(["python", "benchmarks/real_tabletop.py"]
                                           + (argv if argv is not None else sys.argv[1:])),
                       "grid_settings": params, "baseline_settings": BASELINE,
                       **result}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
