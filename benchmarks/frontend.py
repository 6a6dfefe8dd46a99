"""Seconds and peak memory of the point-cloud front end against scene size.

    python benchmarks/frontend.py [--sizes 100000,300000,1000000] [--n-jobs 2] [--json out.json]
        [--no-warm-up] [--no-memory] [--stages]

One simulated office scene is captured at Kinect resolution and randomly
thinned to each size; every size runs segmentation, node features and the
edge graph (context range 0.6 m) and prints a table.

Seconds are wall-clock seconds of each stage, timed without tracemalloc
(which slows down allocations, and numba's loading of its cached kernels
several times over).  Peak memory is then measured in a second run of the
stage under tracemalloc: its peak of Python/numpy allocations (numba's
included; Open3D's own C++ buffers are not counted), and the process's
maximum resident set.  ``--no-memory`` skips that second run (the memory
columns are then empty).

Before the sizes, the three stages run once on a 20,000-point subset (the
``set-up`` line: imports, numba loading its kernels from the on-disk cache,
one-time costs of a process); ``--no-warm-up`` leaves that to the first size.
``--stages`` also prints where the segmentation's seconds go: the functions
of ``sklearn_scenecrf.pointcloud._segmentation`` that exist in the version
run, timed around each call (nested calls are counted in both).
"""

import argparse
import collections
import functools
import json
import resource
import sys
import time
import tracemalloc

import numpy as np

from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline
from sklearn_scenecrf.utils._atomic import atomic_open

#: Stages of the segmentation that ``--stages`` times (whichever exist).
STAGES = ("_voxelize", "_view_vectors", "_view_sums", "_per_voxel_sum", "cKDTree", "_grid",
          "_pca_normals", "_grid_normals", "_orient", "_components", "_components_compiled",
          "_relabel", "_compiled")


def stage(fn, x, memory, timed=None):
    """Seconds of ``fn(x)``; then its tracemalloc peak (MiB) in a second run, if ``memory``.

    ``timed()`` is called between the two runs.
    """
    t = time.perf_counter()
    out = fn(x)
    sec = time.perf_counter() - t
    if timed is not None:
        timed()
    peak = float("nan")
    if memory:
        tracemalloc.start()
        fn(x)
        peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
    return out, sec, peak


def time_stages(module, names):
    """Wrap ``module``'s functions ``names`` to add up their seconds (a dict, filled in)."""
    spent = collections.defaultdict(float)

    def wrap(name, f):
        @functools.wraps(f)
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t
        return timed

    for name in names:
        if hasattr(module, name):
            setattr(module, name, wrap(name, getattr(module, name)))
    return spent


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="100000,300000,1000000")
    p.add_argument("--n-jobs", type=int, default=2)
    p.add_argument("--voxel-size", type=float, default=0.01,
                   help="segmenter voxel size in metres (0: none)")
    p.add_argument("--context-range", type=float, default=0.6)
    p.add_argument("--edge-resolution", type=float, default=0.02,
                   help="EdgeGraphBuilder resolution in metres (0: exact)")
    p.add_argument("--random-state", type=int, default=0)
    p.add_argument("--no-warm-up", action="store_true",
                   help="no run on a small subset first (one-time costs go to the first size)")
    p.add_argument("--no-memory", action="store_true",
                   help="no second, traced run of each stage for its peak memory")
    p.add_argument("--stages", action="store_true",
                   help="also print the seconds of the segmentation's stages")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    t = time.perf_counter()
    big = make_indoor_scenes(1, kind="office", n_views=5, image_size=(640, 480),
                             random_state=args.random_state)[0]
    print(f"simulated {big.n_points} points in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    rng = np.random.default_rng(args.random_state)
    pipe = make_scene_pipeline(
        n_jobs=1, segment__voxel_size=args.voxel_size or None, segment__n_jobs=args.n_jobs,
        edges__context_range=args.context_range, edges__resolution=args.edge_resolution or None)
    seg, nodes, edges = (pipe.named_steps[k] for k in ("segment", "nodes", "edges"))

    spent, seconds = {}, {}

    def front_end(scene, memory):
        spent.clear()
        (s,), t_seg, m_seg = stage(lambda x: seg.fit_transform([x]), scene, memory,
                                   lambda: seconds.update(spent))
        (g,), t_node, m_node = stage(lambda x: nodes.fit_transform([x]), s, memory)
        (e,), t_edge, m_edge = stage(lambda x: edges.fit_transform([x]), g, memory)
        return g, e, (t_seg, t_node, t_edge), (m_seg, m_node, m_edge)

    if not args.no_warm_up:
        # (its own random draws: the sizes get the same points as without it)
        warm = np.random.default_rng(args.random_state + 1)
        small = big.subset(np.sort(warm.choice(big.n_points, 20_000, replace=False)))
        t = time.perf_counter()
        front_end(small, False)
        print(f"set-up (the three stages on 20000 points, once): {time.perf_counter() - t:.2f} s",
              file=sys.stderr)
    if args.stages:
        from sklearn_scenecrf.pointcloud import _segmentation

        spent = time_stages(_segmentation, STAGES)
    rows = []
    for n in sizes:
        if n > big.n_points:
            print(f"skipping {n}: the simulated scene has {big.n_points} points", file=sys.stderr)
            continue
        scene = big.subset(np.sort(rng.choice(big.n_points, n, replace=False)))
        seconds.clear()
        g, e, (t_seg, t_node, t_edge), (m_seg, m_node, m_edge) = front_end(
            scene, not args.no_memory)
        rows.append({"points": n, "segments": int(g.n_nodes), "edges": int(e.n_edges),
                     "segment_s": t_seg, "node_features_s": t_node, "edge_graph_s": t_edge,
                     "total_s": t_seg + t_node + t_edge,
                     "segment_peak_mb": m_seg, "node_features_peak_mb": m_node,
                     "edge_graph_peak_mb": m_edge,
                     "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
        if args.stages:
            rows[-1]["segment_stages_s"] = dict(seconds)
            print(f"{n} points, segmentation stages (s): " + ", ".join(
                f"{k} {v:.2f}" for k, v in sorted(seconds.items(), key=lambda kv: -kv[1])),
                file=sys.stderr)
    head = ("points", "segments", "edges", "segment_s", "node_features_s", "edge_graph_s",
            "total_s", "segment_peak_mb", "node_features_peak_mb", "edge_graph_peak_mb",
            "max_rss_mb")
    print(" ".join(f"{h:>14s}" for h in head))
    for r in rows:
        print(" ".join(f"{r[h]:14.2f}" if isinstance(r[h], float) else f"{r[h]:14d}"
                       for h in head))
    if args.json:
        with atomic_open(args.json, "w") as fh:
            json.dump({"rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
