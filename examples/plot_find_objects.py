"""
Find objects in a scan
======================

A robot asked to fetch a chair needs to know *where* the chair is, not only
which segments are chair parts.  :func:`~sklearn_scenecrf.search.find_objects`
labels a scan's segments with a fitted pipeline, joins the segments whose
classes are parts of one object (the paper's object-part map: a chair's
seat, back rest and back posts) and that touch, and returns every object
with its centroid, bounding box and a confidence score.

This example simulates a few office scans, trains a small pipeline with fast
settings, and looks for objects in a scan it has not seen: chairs, monitors,
and the keyboard the paper's robot was sent to find.
"""

# %%
# Simulated office scans
# ----------------------
# Eleven rooms, each ray-cast from six Kinect-like views; ten to train on,
# the first one (two chairs, two monitors, a keyboard) held out.
import time

import numpy as np

from sklearn_scenecrf import (
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.plotting import plot_objects
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS
from sklearn_scenecrf.search import find_objects, predict_segments

t_start = time.perf_counter()
scenes = make_indoor_scenes(11, kind="office", n_views=6, random_state=2)
held_out, train = scenes[0], scenes[1:]
print(f"{len(scenes)} scans, {held_out.n_points} points in the held-out one")

# %%
# A small pipeline, trained quickly
# ---------------------------------
# The demo's segmentation, plus a colour test (``color_threshold``:
# neighbours whose colours differ by more than 0.15 in RGB are not joined),
# which keeps a keyboard apart from the desk it lies on: at 1.5-3.5 cm it is
# too thin for the plane test alone.  Then the paper's features and context
# edges (0.3 m for offices), and the parsimonious MRF.  Graph-cut inference (``qpbo_complete``)
# for learning and prediction and a loose tolerance keep the fit short.  The
# training scans are separable, so every ``C`` above some value gives the
# same model; a small one converges in fewer rounds.
import warnings

pipe = make_scene_pipeline(
    n_jobs=2, segment__color_threshold=0.15, edges__context_range=0.3, mrf__C=0.1,
    mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
    mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=100)
with warnings.catch_warnings():
    # object parts absent from the training labels are left out, with a warning
    warnings.simplefilter("ignore", UserWarning)
    pipe.fit(train)
mrf = pipe[-1]
print(f"trained in {time.perf_counter() - t_start:.0f} s ({mrf.n_iter_} rounds, "
      f"converged: {mrf.converged_}); classes: {', '.join(mrf.classes_)}")

# %%
# Label the held-out scan once, search it for several classes
# ------------------------------------------------------------
# :func:`~sklearn_scenecrf.search.predict_segments` runs the pipeline and keeps
# the segmented scan; every segment gets a confidence, the MRF's score margin
# over the segment's next-best class with its neighbours' labels fixed.
pred = predict_segments(pipe, held_out)
print(f"{len(pred.labels)} segments; mean confidence {np.mean(pred.scores):.3f}")


def show(objects):
    for rank, o in enumerate(objects, 1):
        x, y, z = o.centroid
        dx, dy, dz = o.extent
        score = "-" if np.isnan(o.score) else f"{o.score:.3f}"
        print(f"{rank}. score {score}, {o.n_points:5d} points at ({x:.2f}, {y:.2f}, "
              f"{z:.2f}) m, {dx:.2f} x {dy:.2f} x {dz:.2f} m, parts: {', '.join(o.parts)}")


# %%
# Chairs are made of parts: a seat (``chairBase``), a back rest and back posts.
# Asking for the seat returns each whole chair, its parts joined because
# they touch (closest points less than ``max_gap`` = 10 cm apart), the most
# confident first.
chairs = find_objects(None, pred, "chairBase")
show(chairs)

# %%
# The chairs found, boxed and numbered by rank in the scan (the rest of the
# cloud in grey):
plot_objects(pred.scene, chairs, title="chairs found in the held-out scan")

# %%
# How right is that?  The same search on the segments' true labels (the
# majority label of each segment's points) gives the chairs really there.
from sklearn_scenecrf.search import SegmentPrediction

truth = SegmentPrediction(pred.scene, pred.graph, pred.graph.labels,
                          np.full(len(pred.labels), np.nan), pred.classes, pred.object_parts)
true_chairs = find_objects(None, truth, "chairBase")
show(true_chairs)

# %%
# Each object found, against the true chairs: the share of its points that
# belong to one.  Segments wrongly taken for chair parts (thin table legs
# look like chair legs) form objects of their own, usually with low scores:
# the score is what to threshold on, or to take the best of.
in_a_chair = np.zeros(held_out.n_points, bool)
for o in true_chairs:
    in_a_chair[o.point_indices] = True
for rank, o in enumerate(chairs, 1):
    print(f"{rank}. score {o.score:.3f}: {100 * in_a_chair[o.point_indices].mean():3.0f} % "
          "of its points in a true chair")

# %%
# Monitors have a single part: each group of touching monitor segments is one
# monitor.
monitors = find_objects(None, pred, "monitor")
show(monitors)
plot_objects(pred.scene, monitors, title="monitors")

# %%
# The robot's errand: find the keyboard
# --------------------------------------
# A keyboard has one part.  The model learned it from the keyboards of the
# training scans, where the colour test made them segments of their own;
# context helps it tell a keyboard from a book or paper (in front of a
# monitor, on a table top).
keyboards = find_objects(None, pred, "keyboard")
show(keyboards)

# %%
# Against the truth: the keyboards really there (segments whose points are
# mostly keyboard), and how many of each found object's points are keyboard.
is_keyboard = held_out.labels == "keyboard"
show(find_objects(None, truth, "keyboard"))
for rank, o in enumerate(keyboards, 1):
    print(f"{rank}. score {o.score:.3f}: {100 * is_keyboard[o.point_indices].mean():3.0f} % "
          f"keyboard points, {100 * is_keyboard[o.point_indices].sum() / is_keyboard.sum():3.0f} "
          "% of the scan's keyboard points")
if keyboards:
    plot_objects(pred.scene, keyboards[:1], title="the keyboard found")

# %%
# Without the colour test (``color_threshold=None``, geometry only) the
# keyboards of these scans merge into the desk tops: no segment is mostly
# keyboard, so the class cannot even be learned.
[plain] = make_scene_pipeline()[:1].fit_transform([held_out])
ids = plain.segments[is_keyboard]
print(f"geometry only: the keyboard's {is_keyboard.sum()} points lie in segments "
      f"{sorted(set(ids[ids >= 0].tolist()))}, of sizes "
      f"{[int(np.sum(plain.segments == i)) for i in sorted(set(ids[ids >= 0].tolist()))]}")
print(f"example ran in {time.perf_counter() - t_start:.0f} s")
