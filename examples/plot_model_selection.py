"""
===========================================================
Model selection: C and the context range by grid search
===========================================================

Every step of the labeller is a scikit-learn estimator, so its hyper-parameters -- the
MRF's ``C`` and the edge builder's ``context_range`` among them -- are tuned with
:class:`~sklearn.model_selection.GridSearchCV`.  Two things make that practical for
point clouds:

- the samples are whole scenes, and scans of one room must stay on one side of a split,
  so the splitter is :class:`~sklearn.model_selection.GroupKFold` with one group per room;
- ``Pipeline(memory=...)`` caches the front end: the node features of a training fold are
  computed once and reused by every candidate, and the context edges once per range.

The search here is tiny (four simulated offices, two folds, a loose tolerance) so that it
runs in under a minute; with real data use more scenes, ``GroupKFold(4)``, a grid over
several decades of ``C`` and the default ``tol``.
"""

# %%
# Scans, segmented once
# ---------------------
# :class:`~sklearn_scenecrf.SceneSegmenter` learns nothing from the training data, so
# segmenting every scan once before the search leaks nothing.  It also saves time: a
# ``Pipeline`` caches only what its steps compute while fitting, and every candidate
# would otherwise segment the test fold again to score it.
import shutil
import tempfile
import warnings

import matplotlib.pyplot as plt
import numpy as np
from sklearn.model_selection import GridSearchCV, GroupKFold

from sklearn_scenecrf import (
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS

scenes = make_indoor_scenes(4, kind="office", random_state=1)
recipe = make_scene_pipeline(
    memory=tempfile.mkdtemp(prefix="scenecrf-cache-"), mrf__object_parts=OFFICE_OBJECT_PARTS,
    mrf__train_inference="qpbo_complete", mrf__inference="qpbo_complete", mrf__tol=0.1,
    mrf__max_iter=10)
segmented = recipe[:1].fit_transform(scenes)
rooms = np.arange(len(segmented))  # every simulated scan is its own room

# %%
# The searched pipeline, with a cache
# -----------------------------------
# the recipe after its segmenter: a slice of a pipeline keeps its cache
pipe = recipe[1:]
cache = pipe.memory

param_grid = {"mrf__C": [1e-4, 1.0], "edges__context_range": [0.15, 0.3]}
search = GridSearchCV(pipe, param_grid, cv=GroupKFold(n_splits=2), refit=False)

# %%
# The short learner stops at ``max_iter`` before reaching ``tol`` on some folds; the
# warning that says so is silenced here, not in real use.
with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="the cutting plane did not reach tol")
    warnings.filterwarnings("ignore", message="object_parts names classes")
    search.fit(segmented, groups=rooms)
shutil.rmtree(cache, ignore_errors=True)

# %%
# Results
# -------
# The score is the pipeline's own: the share of test segments labelled correctly.
res = search.cv_results_
for params, mean, std, fit_s in zip(res["params"], res["mean_test_score"],
                                    res["std_test_score"], res["mean_fit_time"]):
    print(f"C={params['mrf__C']:<6g} context_range={params['edges__context_range']:.2f} m: "
          f"{100 * mean:5.1f} +- {100 * std:4.1f} % (fit {fit_s:.1f} s)")
print("best:", search.best_params_)

fig, ax = plt.subplots(figsize=(5, 3.5))
for r in param_grid["edges__context_range"]:
    rows = [i for i, p in enumerate(res["params"]) if p["edges__context_range"] == r]
    Cs = [res["params"][i]["mrf__C"] for i in rows]
    ax.errorbar(Cs, 100 * res["mean_test_score"][rows], yerr=100 * res["std_test_score"][rows],
                marker="o", capsize=3, label=f"context range {r:.2f} m")
ax.set_xscale("log")
ax.set_xlabel("C")
ax.set_ylabel("micro accuracy over folds (%)")
ax.set_title("Grid search on simulated offices")
ax.legend()
fig.tight_layout()

# %%
# With four scans the differences between candidates are well within the spread over
# the two folds, so this search cannot choose with any confidence; it shows the
# mechanics.  Binned features make the training scenes nearly separable, which is why
# ``C`` often matters only below some value: search it over several decades.
