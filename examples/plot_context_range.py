"""
=========================================
Accuracy against the context range
=========================================

Two segments are joined by an edge when their closest points are less than the context
range apart (:ref:`context_range`).  The paper's Fig. 2 plots the parsimonious model's
accuracy against that range: it rises while more of the relevant neighbours come into
view and then falls a little as irrelevant ones add spurious relations; the best range
was about 0.3 m for offices and 0.6 m for homes.

This example redraws the figure on simulated offices and homes.  The segmentation and the
node features do not depend on the range, so they are computed once per kind; only the
edges are rebuilt for every range.  To stay under a minute it trains on four scans and
tests on two per kind, with a learner stopped after a few rounds, and runs the
(kind, range) pairs on two cores; one small split makes the curves rough, and
``benchmarks/simulated_context.py`` runs the comparison at a proper size.
"""

# %%
# Segments and node features, once per kind
# -----------------------------------------
import time
import warnings

import matplotlib.pyplot as plt
import numpy as np
from joblib import Parallel, delayed

from sklearn_scenecrf import (
    labelling_scores,
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.pointcloud import HOME_OBJECT_PARTS, OFFICE_OBJECT_PARTS

t0 = time.perf_counter()
front = make_scene_pipeline()[:2]  # segments and node features: the same for every range
parts = {"office": OFFICE_OBJECT_PARTS, "home": HOME_OBJECT_PARTS}
nodes = {}
for k, kind in enumerate(parts):
    scenes = make_indoor_scenes(6, kind=kind, random_state=10 + k)
    nodes[kind] = front.fit_transform(scenes)
    print(f"{kind}: {sum(g.n_nodes for g in nodes[kind])} segments in {len(scenes)} scans")
print(f"front end: {time.perf_counter() - t0:.0f} s")


# %%
# Accuracy for every range
# ------------------------
# Range 0 stands for the node-only model: no edges at all.  Each (kind, range) pair is
# one task, and two run at a time.
def test_accuracy(graphs, context_range, object_parts):
    """Micro accuracy on the last two scans of a model trained on the first four."""
    edges = {"edges__context_range": context_range} if context_range > 0 else \
        {"edges": "passthrough", "mrf__potentials": "node_only"}  # no edges at all
    recipe = make_scene_pipeline(
        **edges, mrf__object_parts=object_parts, mrf__train_inference="qpbo_complete",
        mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=20)
    graphs = recipe[2:3].fit_transform(graphs)  # the context edges of this range
    model = recipe[3:]  # bins and the MRF
    with warnings.catch_warnings():
        # the short learner may stop at max_iter; that is the point of max_iter here
        warnings.filterwarnings("ignore", message="the cutting plane did not reach tol")
        model.fit(graphs[:4])
    score = labelling_scores([g.labels for g in graphs[4:]], model.predict(graphs[4:]))
    return score["micro_recall"], np.mean([g.n_edges for g in graphs])


ranges = [0.0, 0.15, 0.3, 0.6]
tasks = [(kind, r) for kind in parts for r in ranges]
t0 = time.perf_counter()
results = Parallel(n_jobs=2, max_nbytes=None)(
    delayed(test_accuracy)(nodes[kind], r, parts[kind]) for kind, r in tasks)
curves = {kind: [] for kind in parts}
for (kind, r), (acc, n_edges) in zip(tasks, results):
    curves[kind].append(acc)
    print(f"{kind:6s} {r:.2f} m: {100 * acc:5.1f} % ({n_edges:.0f} directed edges a scan)")
print(f"learning and testing: {time.perf_counter() - t0:.0f} s")

# %%
# The figure
# ----------
fig, ax = plt.subplots(figsize=(5, 3.5))
for kind, acc in curves.items():
    ax.plot(ranges, 100 * np.array(acc), marker="o", label=kind)
ax.set_xlabel("context range (m); 0: node-only")
ax.set_ylabel("micro precision = recall (%)")
ax.set_title("Accuracy against context range (simulated scans)")
ax.legend()
fig.tight_layout()

# %%
# Each point is one model trained on four scans and tested on two, with a learner
# stopped early, so differences of a few points are noise.  The paper's trend needs
# more scenes, cross-validation and a converged learner (``tol=1e-3``) to show reliably.
