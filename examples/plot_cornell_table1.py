"""
==============================================
Table 1 on the real Cornell features, briefly
==============================================

The paper's Table 1 compares, on the authors' 4-fold split of their 28 home scenes,
chance, a node-only SVM and MRFs with several kinds of edge potentials.  The authors
published the features their code computed (:ref:`reproducing`); this example reads them
with :func:`~sklearn_scenecrf.load_cornell` and runs the rows that fit in a minute:

- *chance* (the most frequent class) and *svm_node_only* on all four folds;
- *svm_mrf_parsimon* on the first fold only, with the paper's edge features E1-E8 and the
  authors' roof-dual oracle, trained to convergence (about half a minute).

The full reproduction, all rows on all folds with every inference backend, is
``benchmarks/cornell_table1.py`` (see the README).

The data is not shipped with the package.  It is looked for in ``$SCENECRF_CORNELL_DIR``
and in ``../shared/data/cornell``; without it the example only says so, and the gallery
still builds.
"""

# %%
# The data
# --------
import time

import matplotlib.pyplot as plt
import numpy as np

from sklearn_scenecrf import (
    ParsimoniousMRFClassifier,
    fold_average,
    labelling_scores,
    load_cornell,
)
from sklearn_scenecrf.datasets import default_data_dir
from sklearn_scenecrf.experiments import PAPER

# micro P/R, macro P, macro R on the home scenes, from the paper's Table 1
PAPER = PAPER["home"]

data_dir = default_data_dir()
have_data = data_dir is not None and (data_dir / "home").is_dir()
if not have_data:
    print("The Cornell features were not found: set SCENECRF_CORNELL_DIR to the data "
          "directory (the one holding home/ and meta/) to run this example. Nothing to do.")
else:
    # the paper's eleven edge features, E1-E2 associative (see the user guide)
    data = load_cornell(data_dir, "home", edge_features="paper")
    parts = [[data.class_names[c] for c in obj] for obj in data.object_parts]
    print(f"{len(data.graphs)} home scenes, {sum(g.n_nodes for g in data.graphs)} segments, "
          f"{sum(g.n_edges for g in data.graphs)} directed edges, "
          f"{len(data.class_names)} classes, {len(data.folds)} folds")
    print("objects and their parts:", parts)


def scores_on(test, pred):
    """The paper's four figures, in percent."""
    s = labelling_scores([data.graphs[i].labels for i in test], pred)
    return {k: 100 * v for k, v in s.items()}


# %%
# Chance and node-only, four folds
# --------------------------------
# The node-only model is the multi-class SVM on the binned node features
# (``potentials="node_only"``).  A tolerance of 0.05 instead of the default 1e-3
# keeps it to a few seconds per fold.
rows = {}
if have_data:
    chance, node = [], []
    t = time.perf_counter()
    for train, test in data.folds:
        labels = np.concatenate([data.graphs[i].labels for i in train])
        values, counts = np.unique(labels, return_counts=True)
        top = values[np.argmax(counts)]
        chance.append(scores_on(test, [np.full(data.graphs[i].n_nodes, top) for i in test]))
        clf = ParsimoniousMRFClassifier(C=0.01, potentials="node_only", tol=0.05)
        clf.fit([data.graphs[i] for i in train])
        node.append(scores_on(test, clf.predict([data.graphs[i] for i in test])))
    # each row: our scores and the paper's row they compare with
    rows["chance"] = fold_average(chance), "chance"
    rows["svm_node_only"] = fold_average(node), "svm_node_only"
    print(f"node-only: micro {rows['svm_node_only'][0]['micro_recall']:.2f} over the folds "
          f"(the paper: {PAPER['svm_node_only'][0]}), {time.perf_counter() - t:.0f} s")

# %%
# The parsimonious MRF, one fold
# ------------------------------
# The settings of the benchmark: the roof-dual oracle (``train_inference="qpbo"``, as
# the authors trained), stabilised queries and a tight tolerance.  Prediction uses
# ``"qpbo_complete"``, graph cut completed by expansion moves, which labels every
# segment in a fraction of a second; exact MIP takes seconds on some of these scenes.
if have_data:
    train, test = data.folds[0]
    mrf = ParsimoniousMRFClassifier(C=1.0, object_parts=parts, train_inference="qpbo",
                                    inference="qpbo_complete", tol=0.005, stabilization=0.1,
                                    edge_scale=1.0, max_iter=1000)
    mrf.fit([data.graphs[i] for i in train])
    rows["svm_node_only, fold 1"] = node[0], "svm_node_only"
    rows["svm_mrf_parsimon, fold 1"] = scores_on(
        test, mrf.predict([data.graphs[i] for i in test])), "svm_mrf_parsimon"
    print(f"parsimonious MRF on fold 1: {mrf.n_iter_} rounds in {mrf.fit_seconds_:.0f} s, "
          f"converged: {mrf.converged_}")

# %%
# The table beside the paper's
# ----------------------------
if have_data:
    print(f"{'row':38s} {'micro P':>8s} {'micro R':>8s} {'macro P':>8s} {'macro R':>8s}"
          "   paper (micro, macro P, macro R)")
    for name, (s, ref) in rows.items():
        print(f"{name:38s} {s['micro_precision']:8.2f} {s['micro_recall']:8.2f} "
              f"{s['macro_precision']:8.2f} {s['macro_recall']:8.2f}   "
              + "{:.2f} {:.2f} {:.2f}".format(*PAPER[ref]))

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    names = list(rows)
    y = np.arange(len(names))
    ax1.barh(y - 0.2, [rows[n][0]["micro_recall"] for n in names], 0.4, label="this run")
    ax1.barh(y + 0.2, [PAPER[rows[n][1]][0] for n in names], 0.4,
             label="paper (mean of 4 folds)")
    ax1.set_yticks(y, names)
    ax1.invert_yaxis()
    ax1.set_xlim(0, 100)
    ax1.set_xlabel("micro precision = recall (%)")
    ax1.set_title("Cornell home scenes")
    ax1.legend(loc="lower right")
    hist = mrf.training_history_
    ax2.plot([h["iter"] for h in hist], [h["violation"] for h in hist], marker=".")
    ax2.axhline(mrf.tol, color="k", ls="--", lw=1, label="tol")
    ax2.set_xlabel("round of loss-augmented inference")
    ax2.set_ylabel("violation of the new constraint")
    ax2.set_yscale("log")
    ax2.set_title("Learning of the MRF, fold 1")
    ax2.legend()
    fig.tight_layout()

# %%
# What the run shows
# ------------------
# The node-only row can be compared with the paper's directly.  Fold 1 is the hardest of
# the four (its test scenes hold most of the sofa parts and shelf racks, rare in its
# training scenes); context lifts it by about ten points all the same.
if have_data:
    gap = rows["svm_node_only"][0]["micro_recall"] - PAPER["svm_node_only"][0]
    mrf_s = rows["svm_mrf_parsimon, fold 1"][0]["micro_recall"]
    node_s = rows["svm_node_only, fold 1"][0]["micro_recall"]
    print(f"node-only is {gap:+.2f} points from the paper's figure over the four folds")
    print(f"on fold 1, the parsimonious MRF is {mrf_s - node_s:+.2f} points from node-only")

# %%
# All four folds, every row and every inference backend:
# ``python benchmarks/cornell_table1.py --data DIR``; the parsimonious row alone with
# ``--rows svm_mrf_parsimon,inference --C 1`` (a few minutes on two cores).
