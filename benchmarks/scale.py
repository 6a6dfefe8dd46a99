"""Time and peak memory of the pipeline against points and against scenes.

    python benchmarks/scale.py [--quick] [--points 250000,1000000,2500000,5000000]
        [--scenes 1,4,16] [--scene-points 250000] [--settings demo|voxel-free]
        [--chunk-size 100000] [--n-jobs 2] [--no-fit] [--json out.json]

Against points: one scan of N points goes through the front end
(``SceneSegmenter`` -> ``NodeFeaturizer`` -> ``EdgeGraphBuilder`` ->
``SceneGraphBinner``).  The scan is built from the simulator: rooms of at
most ``--room-points`` points (Kinect resolution, 5 views, thinned to the
size) placed side by side along x, 0.5 m apart, in one ``Scene``; cameras,
camera indices, pixels, images and labels stay consistent (the camera poses
move with their room).  So 250k and 1M points are one room at two densities,
2.5M and 5M two and four rooms at 1.25M points each: a bigger scan is a
bigger floor at the same density, as a real sensor gives it.

Against scenes: K simulated office scenes of ``--scene-points`` points each
through the front end with ``n_jobs`` (scenes in parallel) and then the
classifier's training (``ParsimoniousMRFClassifier``, graph-cut oracle,
loss-augmented inference in parallel), unless ``--no-fit``.

Memory: every measurement runs in a fresh Python subprocess, which loads
the pickled scenes (simulated beforehand, outside the measurement) and runs
the stages.  ``peak_gb`` is the peak resident set of that process
(``VmHWM``, reset before each stage through ``/proc/self/clear_refs``, so
each stage's figure is its own peak, the input scenes included);
``tree_peak_gb`` is the peak of the summed RSS of the process and its joblib
workers, sampled every 20 ms (it catches the memory of parallel workers,
which ``peak_gb`` does not see); ``base_gb`` is the RSS after loading the
input.  Times are wall-clock seconds.  ``--settings demo`` (default) is the package's recipe
(:func:`~sklearn_scenecrf.make_scene_pipeline`, as ``scenecrf demo`` and the
README use it) with the colour test; ``voxel-free`` is the same without its
voxel grid, every point segmented.
"""

import argparse
import json
import math
import os
import pickle
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from sklearn_scenecrf import Scene, make_indoor_scenes

_STAGES = ("segment", "nodes", "edges", "bins", "fit")


# ----------------------------------------------------------------------------
# scans
# ----------------------------------------------------------------------------
def tile_rooms(rooms, gap=0.5, name="tiled"):
    """One scene of several simulated rooms side by side along x.

    Every room is shifted so that it starts ``gap`` metres after the end of
    the previous one; its camera poses move with it, its camera indices are
    offset by the views before it, and pixels, images and labels are kept,
    so the scan is as consistent as one captured with all the views.
    """
    fields = {k: [] for k in ("points", "colors", "camera_index", "pixels", "labels")}
    cameras, images = [], []
    x, n_views = 0.0, 0
    for room in rooms:
        shift = x - room.points[:, 0].min()
        points = room.points.copy()
        points[:, 0] += shift
        poses = room.cameras.copy()
        poses[:, 0, 3] += shift
        fields["points"].append(points)
        fields["colors"].append(room.colors)
        fields["camera_index"].append(np.where(room.camera_index >= 0,
                                               room.camera_index + n_views, -1))
        fields["pixels"].append(room.pixels)
        fields["labels"].append(room.labels)
        cameras.append(poses)
        images.append(room.images)
        x = points[:, 0].max() + gap
        n_views += len(poses)
    return Scene(**{k: np.concatenate(v) for k, v in fields.items()},
                 cameras=np.concatenate(cameras), images=np.concatenate(images),
                 intrinsics=rooms[0].intrinsics, name=name,
                 metadata={"kind": "office", "rooms": len(rooms)})


def make_scan(n_points, room_points, random_state):
    """A scan of ``n_points`` points: ceil(n / room_points) rooms, tiled."""
    n_rooms = max(1, math.ceil(n_points / room_points))
    rooms = make_indoor_scenes(n_rooms, kind="office", n_views=5, image_size=(640, 480),
                               n_points=n_points // n_rooms, random_state=random_state)
    return tile_rooms(rooms, name=f"scan_{n_points}")


# ----------------------------------------------------------------------------
# measurement (in a fresh subprocess)
# ----------------------------------------------------------------------------
def _rss_gb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 30


def _hwm_gb():
    with open("/proc/self/status") as f:
        return int(re.search(r"VmHWM:\s+(\d+)", f.read()).group(1)) / 2 ** 20


def _reset_hwm():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:  # then each stage reports the peak so far
        return False


class _TreeSampler(threading.Thread):
    """Peak of the summed RSS of this process and its children."""

    def __init__(self):
        super().__init__(daemon=True)
        import psutil

        self.proc, self.peak, self.stop = psutil.Process(), 0.0, False

    def run(self):
        import psutil

        while not self.stop:
            total = 0
            try:
                for p in [self.proc] + self.proc.children(recursive=True):
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
            except psutil.Error:
                pass
            self.peak = max(self.peak, total / 2 ** 30)
            time.sleep(0.02)


def _pipeline(cfg):
    from sklearn_scenecrf import make_scene_pipeline
    from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS

    segment = {"segment__color_threshold": 0.15}  # the README's quick start
    if cfg["settings"] == "voxel-free":
        segment["segment__voxel_size"] = None
    if cfg["chunk_size"] is not None:
        segment["segment__chunk_size"] = cfg["chunk_size"] or None
    pipe = make_scene_pipeline(
        n_jobs=cfg["n_jobs"], **segment, edges__context_range=0.3,
        mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
        mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=100, mrf__random_state=0)
    steps = [("fit" if name == "mrf" else name, est) for name, est in pipe.steps]
    return steps if cfg["fit"] else steps[:-1]


def child(path, cfg):
    """Run the stages on the pickled scenes; one JSON line on stdout."""
    import warnings

    sampler = _TreeSampler()
    sampler.start()
    with open(path, "rb") as f:
        X = pickle.load(f)
    row = {"points": int(sum(s.n_points for s in X)), "scenes": len(X),
           "base_gb": _rss_gb(), "load_before": os.getloadavg()[0]}
    exact = True
    for name, est in _pipeline(cfg):
        exact &= _reset_hwm()
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a cut-short training run is still timed
            out = est.fit(X) if name == "fit" else est.fit_transform(X)
        row[f"{name}_s"] = time.perf_counter() - t
        row[f"{name}_peak_gb"] = _hwm_gb()
        if name == "nodes":
            row["segments"] = int(sum(g.n_nodes for g in out))
        if name == "edges":
            row["edges"] = int(sum(g.n_edges for g in out))
        if name != "fit":
            X = out
    time.sleep(0.05)
    sampler.stop = True
    row["front_end_s"] = sum(row[f"{s}_s"] for s in ("segment", "nodes", "edges", "bins"))
    row["peak_gb"] = max(row[f"{s}_peak_gb"] for s in _STAGES if f"{s}_peak_gb" in row)
    row["tree_peak_gb"] = sampler.peak
    row["per_stage_peak"] = exact
    row["load_after"] = os.getloadavg()[0]
    print(json.dumps(row))


def measure(scenes, cfg, tmp):
    path = Path(tmp) / "scenes.pkl"
    with open(path, "wb") as f:
        pickle.dump(scenes, f, protocol=pickle.HIGHEST_PROTOCOL)
    res = subprocess.run([sys.executable, __file__, "--child", str(path), json.dumps(cfg)],
                         capture_output=True, text=True)
    path.unlink()
    if res.returncode:
        sys.stderr.write(res.stderr)
        raise RuntimeError(f"measurement failed (exit {res.returncode})")
    return json.loads(res.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------
# tables
# ----------------------------------------------------------------------------
def _print_table(title, rows, head):
    print(f"\n{title}")
    width = [max(len(h), 7) for h in head]
    print(" ".join(f"{h:>{w}s}" for h, w in zip(head, width)))
    for r in rows:
        print(" ".join(f"{r[h]:{w}.2f}" if isinstance(r.get(h), float) else
                       f"{r.get(h, '-')!s:>{w}s}" for h, w in zip(head, width)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--points", default="250000,1000000,2500000,5000000")
    p.add_argument("--room-points", type=int, default=1_250_000,
                   help="most points of one simulated room of a scan")
    p.add_argument("--scenes", default="1,4,16")
    p.add_argument("--scene-points", type=int, default=250_000)
    p.add_argument("--settings", choices=["demo", "voxel-free"], default="demo")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="SceneSegmenter chunk_size (0: one block; default: its default)")
    p.add_argument("--n-jobs", type=int, default=2)
    p.add_argument("--no-fit", action="store_true", help="front end only for the scenes table")
    p.add_argument("--quick", action="store_true",
                   help="a small run: 50k and 200k points, 1 and 2 scenes of 150k")
    p.add_argument("--random-state", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(args.child[0], json.loads(args.child[1]))
        return 0
    if args.quick:
        args.points, args.scenes, args.scene_points = "50000,200000", "1,2", 150_000
    sizes = [int(s) for s in args.points.split(",") if s]
    counts = [int(s) for s in args.scenes.split(",") if s]
    cfg = {"settings": args.settings, "chunk_size": args.chunk_size, "n_jobs": args.n_jobs,
           "fit": False}
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    out = {"settings": {**cfg, "room_points": args.room_points,
                        "scene_points": args.scene_points, "cpus": os.cpu_count()},
           "points": [], "scenes": []}
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            t = time.perf_counter()
            scan = make_scan(n, args.room_points, args.random_state)
            log(f"simulated {scan.n_points} points ({scan.metadata['rooms']} rooms) "
                f"in {time.perf_counter() - t:.0f} s")
            row = measure([scan], cfg, tmp)
            row["rooms"] = scan.metadata["rooms"]
            out["points"].append(row)
            log(f"  front end {row['front_end_s']:.1f} s, peak {row['peak_gb']:.2f} GB")
        if counts:
            t = time.perf_counter()
            scenes = make_indoor_scenes(max(counts), kind="office", image_size=(320, 240),
                                        n_points=args.scene_points,
                                        random_state=args.random_state + 1)
            log(f"simulated {len(scenes)} scenes in {time.perf_counter() - t:.0f} s")
            for k in counts:
                row = measure(scenes[:k], {**cfg, "fit": not args.no_fit}, tmp)
                out["scenes"].append(row)
                log(f"  {k} scenes: {row['front_end_s']:.1f} s, peak {row['peak_gb']:.2f} GB")
    load = os.getloadavg()[0]
    print(f"settings: {args.settings}, n_jobs={args.n_jobs}, {os.cpu_count()} CPUs, "
          f"load average now {load:.1f} (other work on the machine slows every figure)")
    head = ("points", "rooms", "segments", "edges", "segment_s", "nodes_s", "edges_s", "bins_s",
            "front_end_s", "base_gb", "segment_peak_gb", "nodes_peak_gb", "peak_gb")
    _print_table("Against points (one scan; seconds; peak RSS in GB)", out["points"], head)
    head = ("scenes", "points", "segments", "segment_s", "nodes_s", "edges_s", "bins_s",
            "front_end_s", "fit_s", "peak_gb", "tree_peak_gb")
    _print_table(f"Against scenes ({args.scene_points} points each, n_jobs={args.n_jobs})",
                 out["scenes"], head)
    if args.json:
        from sklearn_scenecrf.utils._atomic import atomic_open

        with atomic_open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
