"""
=====================================================================
Inference methods: exact MIP, LP, QPBO, expansion and message passing
=====================================================================

Labelling a scene means maximising the model's score over all labellings, an NP-hard
problem for many classes.  The classifier has several backends (:ref:`inference`):

- ``"mip"``: the exact integer program (HiGHS, started from the graph-cut labelling);
- ``"lp"``: its linear relaxation, rounded;
- ``"qpbo"``: the paper's graph cut, which may leave segments without a label;
- ``"qpbo_complete"``: the graph cut completed by expansion moves, every segment labelled;
- ``"mplp"``: a few sweeps of message passing decoded by ICM, every segment labelled in
  milliseconds;
- ``"expansion"``: graph cut by alpha-expansion moves from ICM's labelling, every segment
  labelled in milliseconds.

One model is trained here on simulated offices and every backend labels the same test
scans through ``predict(X, inference=...)``.  The paper reports that the graph cut gives
higher precision and lower recall than the MIP (segments it cannot decide stay
unlabelled) at a small fraction of the time.
"""

# %%
# One model
# ---------
# Trained with the fast oracle and a loose tolerance to stay short; the backends are
# compared on what it learned.
import time
import warnings

import matplotlib.pyplot as plt
import numpy as np

from sklearn_scenecrf import (
    labelling_scores,
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS

scenes = make_indoor_scenes(6, kind="office", random_state=2)
recipe = make_scene_pipeline(
    edges__context_range=0.3, mrf__object_parts=OFFICE_OBJECT_PARTS,
    mrf__train_inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=30,
    mrf__time_limit=20.0)
front, model = recipe[:3], recipe[3:]
graphs = front.fit_transform(scenes)
train, test = graphs[:3], graphs[3:]

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="the cutting plane did not reach tol")
    model.fit(train)
bins, mrf = model[0], model[-1]
test_bits = bins.transform(test)
truth = [g.labels for g in test]
print(f"{len(test)} test scans: {sum(g.n_nodes for g in test)} segments, "
      f"{sum(g.n_edges for g in test)} directed edges")

# %%
# Every backend on the same scans
# -------------------------------
# ``time_limit`` caps the exact search per scene; when it is hit the best labelling found
# is used and a warning says so.
methods = ["mip", "lp", "qpbo", "qpbo_complete", "mplp", "expansion"]
results = {}
for method in methods:
    t = time.perf_counter()
    pred = mrf.predict(test_bits, inference=method)
    seconds = (time.perf_counter() - t) / len(test)
    results[method] = labelling_scores(truth, pred), seconds
    s = results[method][0]
    print(f"{method:14s} micro P {100 * s['micro_precision']:5.1f}  "
          f"R {100 * s['micro_recall']:5.1f}  labelled {100 * s['coverage']:5.1f} %  "
          f"{seconds:7.3f} s/scene")

# %%
# Accuracy and time
# -----------------
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
x = np.arange(len(methods))
prec = [100 * results[m][0]["micro_precision"] for m in methods]
rec = [100 * results[m][0]["micro_recall"] for m in methods]
ax1.bar(x - 0.2, prec, 0.4, label="micro precision")
ax1.bar(x + 0.2, rec, 0.4, label="micro recall")
ax1.set_xticks(x, methods)
ax1.set_ylabel("%")
ax1.set_title("Accuracy on the test scans")
ax1.set_ylim(0, 125)
ax1.legend(loc="upper left", ncols=2)
ax2.bar(x, [results[m][1] for m in methods], color="tab:gray")
ax2.set_yscale("log")
ax2.set_xticks(x, methods)
ax2.set_ylabel("seconds per scene")
ax2.set_title("Time")
fig.tight_layout()

# %%
# ``"qpbo"`` labels only the segments whose indicators its relaxation decides, so its
# precision is over fewer segments than its recall.  ``"qpbo_complete"`` labels every
# segment at graph-cut speed and is what the other gallery examples use.  ``"mplp"`` and
# ``"expansion"`` label every segment faster still, but as local searches (from three
# sweeps of message passing, from ICM's labelling) they can stop short of the best
# labelling (compare their accuracy above); ``"mip"`` is the reference when time
# allows.  The same comparison on the Cornell scenes is the ``inference`` row of
# ``benchmarks/cornell_table1.py``.
