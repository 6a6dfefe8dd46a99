"""
==========================================
Attributes: several labels per segment
==========================================

A robot often needs less than the exact class: to clear a floor it must know what can be
moved, to put something down it must find flat horizontal surfaces.  The paper learns ten
such *attributes* -- wall, floor, flat-horizontal-surfaces, furniture, fabric, heavy,
seating-areas, small-objects, table-top-objects, electronics -- with the same model in
multi-label mode: a segment may switch on several indicators, there is no sum-to-one
constraint, and the loss counts wrong attribute indicators.

Each segment gets the attributes of its class (:mod:`sklearn_scenecrf.crf`), and
:func:`~sklearn_scenecrf.attribute_scores` counts precision and recall over attributes, as
the paper does.
"""

# %%
# Scene graphs with attribute targets
# -----------------------------------
import warnings

import matplotlib.pyplot as plt
import numpy as np

from sklearn_scenecrf import (
    SceneGraph,
    attribute_scores,
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.crf import ATTRIBUTES, OFFICE_ATTRIBUTES, attribute_matrix

# the paper gives each kind of room the attributes its classes have: no fabric in offices
names = [a for a in ATTRIBUTES if any(a in attrs for attrs in OFFICE_ATTRIBUTES.values())]
scenes = make_indoor_scenes(6, kind="office", random_state=3)
recipe = make_scene_pipeline(
    edges__context_range=0.3, mrf__multilabel=True, mrf__train_inference="qpbo",
    mrf__inference="qpbo", mrf__tol=0.05, mrf__max_iter=100)
front = recipe[:3]
graphs = [SceneGraph(g.node_features, g.edges, g.edge_features, labels=g.labels,
                     attributes=attribute_matrix(g.labels, "office", names), scene_id=g.scene_id,
                     segment_ids=g.segment_ids)
          for g in front.fit_transform(scenes)]
train, test = graphs[:4], graphs[4:]
print(f"{len(names)} attributes; a monitor has",
      [a for a, on in zip(names, attribute_matrix(["monitor"], "office", names)[0]) if on])

# %%
# The multi-label model
# ---------------------
# With ``multilabel=True`` the targets are the graphs' ``attributes`` and ``predict``
# returns 0/1 matrices.  Expansion moves need one label per segment, so the graph cut
# ``"qpbo"`` does loss-augmented inference here; without sum-to-one its relaxation is
# tight for far more segments than in single-label mode.
model = recipe[3:]
with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="the cutting plane did not reach tol")
    model.fit(train)
mrf = model[-1]
print(f"{mrf.n_iter_} rounds, converged: {mrf.converged_}")

pred = model.predict(test)
scores = attribute_scores([g.attributes for g in test], pred)
print(f"over all attributes: precision {100 * scores['precision']:.1f} %, "
      f"recall {100 * scores['recall']:.1f} %")

# %%
# Precision and recall per attribute
# ----------------------------------
# On the real office scans the paper reports 87.92 % precision and 71.93 % recall over
# attributes.  Per attribute, the number of test segments that have it is printed beside
# its figures: with two test scans some are rare.
true_counts = np.sum([g.attributes.sum(axis=0) for g in test], axis=0)
for a, p, r, n in zip(names, scores["per_attribute_precision"],
                      scores["per_attribute_recall"], true_counts):
    print(f"{a:26s} P {100 * p:5.1f}  R {100 * r:5.1f}  ({n} segments)")

fig, ax = plt.subplots(figsize=(8, 3.5))
x = np.arange(len(names))
ax.bar(x - 0.2, 100 * scores["per_attribute_precision"], 0.4, label="precision")
ax.bar(x + 0.2, 100 * scores["per_attribute_recall"], 0.4, label="recall")
ax.set_xticks(x, names, rotation=40, ha="right")
ax.set_ylabel("%")
ax.set_title("Attributes of simulated office segments")
ax.legend()
fig.tight_layout()
