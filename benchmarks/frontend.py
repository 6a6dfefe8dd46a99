"""Seconds and peak memory of the point-cloud front end against scene size.

    python benchmarks/frontend.py [--sizes 100000,300000,1000000] [--n-jobs 2] [--json out.json]

One simulated office scene is captured at Kinect resolution and randomly
thinned to each size; every size runs segmentation, node features and the
edge graph (context range 0.6 m) and prints a table.  Peak memory is
tracemalloc's peak of Python/numpy allocations during the stage (Open3D's
own C++ buffers are not counted) and the process's maximum resident set.
"""

import argparse
import json
import resource
import sys
import time
import tracemalloc

import numpy as np

from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline
from sklearn_scenecrf.utils._atomic import atomic_open


def stage(fn, *args):
    tracemalloc.start()
    t = time.perf_counter()
    out = fn(*args)
    sec = time.perf_counter() - t
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, sec, peak / 2 ** 20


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
    rows = []
    for n in sizes:
        if n > big.n_points:
            print(f"skipping {n}: the simulated scene has {big.n_points} points", file=sys.stderr)
            continue
        scene = big.subset(np.sort(rng.choice(big.n_points, n, replace=False)))
        (s,), t_seg, m_seg = stage(lambda x: seg.fit_transform([x]), scene)
        (g,), t_node, m_node = stage(lambda x: nodes.fit_transform([x]), s)
        (e,), t_edge, m_edge = stage(lambda x: edges.fit_transform([x]), g)
        rows.append({"points": n, "segments": int(g.n_nodes), "edges": int(e.n_edges),
                     "segment_s": t_seg, "node_features_s": t_node, "edge_graph_s": t_edge,
                     "total_s": t_seg + t_node + t_edge,
                     "segment_peak_mb": m_seg, "node_features_peak_mb": m_node,
                     "edge_graph_peak_mb": m_edge,
                     "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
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
