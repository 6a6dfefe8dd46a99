"""
=====================================
Quick start: from scans to labels
=====================================

A whole labeller is one scikit-learn pipeline: over-segment each scan, compute the
segments' features (N1-N9), join segments within the context range and compute the edge
features (E1-E8), bin every feature as the paper's authors did, and label the segments
with the parsimonious Markov random field.

The scans here are simulated offices (:func:`~sklearn_scenecrf.make_indoor_scenes`):
furnished rooms captured by eight Kinect-like views.  To run in well under a minute the
learner uses the fast graph-cut oracle and a loose tolerance; see
:ref:`learning` for what a final model should use.
"""

# %%
# Simulated scans
# ---------------
# Six offices, each about 150,000 points with colours, the views' images and a class
# per point.  Four train the model, two test it.
import numpy as np

from sklearn_scenecrf import (
    labelling_scores,
    make_indoor_scenes,
    make_scene_pipeline,
    plot_labelled_scene,
    point_labels,
)
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS

scenes = make_indoor_scenes(6, kind="office", random_state=0)
train, test = scenes[:4], scenes[4:]
print(f"{len(scenes)} scenes of {scenes[0].n_points} to {max(s.n_points for s in scenes)} "
      f"points; classes in the first: {sorted(str(c) for c in set(scenes[0].labels))}")

# %%
# The pipeline
# ------------
# :func:`~sklearn_scenecrf.make_scene_pipeline` holds the package's recipe: segmenter,
# node features, context edges, binning and the MRF.  ``step__param`` overrides a
# step's setting, as ``set_params`` does.  A colour-aware segmenter keeps keyboards and
# paper off the desks; ``object_parts`` tells the model which classes are parts of one
# object: the associative edge features are used between those pairs only, the
# geometric ones between all pairs.
pipe = make_scene_pipeline(
    segment__color_threshold=0.15,
    edges__context_range=0.3,  # the paper's best range for offices
    mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
    mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=40)
print([name for name, _ in pipe.steps])
pipe.fit(train)
mrf = pipe.named_steps["mrf"]
print(f"learned {mrf.coef_.size} weights in {mrf.n_iter_} rounds "
      f"({mrf.fit_seconds_:.1f} s, converged: {mrf.converged_})")

# %%
# Labels for new scans
# --------------------
# ``pipe.predict(test)`` gives one array per scene with one label per segment.  Here
# the steps are run one by one, which is what ``predict`` does, so that the segments
# and the graphs (which carry each segment's majority ground-truth label) are at hand.
segmented = pipe.named_steps["segment"].transform(test)
graphs = pipe[1:-1].transform(segmented)
pred = mrf.predict(graphs)
scores = labelling_scores([g.labels for g in graphs], pred)
for key in ("micro_precision", "micro_recall", "macro_precision", "macro_recall"):
    print(f"{key:16s} {100 * scores[key]:5.1f} %")

# %%
# The paper's figures are micro precision and recall (the share of segments labelled
# right; equal when every segment gets a label) and their per-class averages, macro
# precision and recall.
#
# Ground truth beside prediction
# ------------------------------
# Each segment's label is spread to its points to draw the first test scan.
per_point = point_labels(segmented[0], graphs[0], pred[0])
print(f"{graphs[0].n_nodes} segments, {np.mean(pred[0] == graphs[0].labels):.0%} right")
fig = plot_labelled_scene(segmented[0], per_point)
