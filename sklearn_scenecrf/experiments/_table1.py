"""Reproduce Table 1 of Koppula et al. (2011) on the real Cornell features.

4-fold cross-validation on the authors' split, figures averaged over folds as
in the paper.  C is chosen per outer fold by an inner 3-fold GroupKFold on the
training scenes (as the paper chose it by cross-validation) unless ``C`` is
given.  The node-only rows on feature subsets use the raw node features,
binned as the authors did (10 quantile stumps fitted on the training folds).
The MRF rows use the paper's edge features E1-E8, E1-E2 associative, unless
``edge_features="file"``.  A directory with only raw node features for a kind
gets the node-only rows with a 4-fold GroupKFold by scene; the rows that need
edges are skipped.

The data is not shipped (it has no licence); :func:`run_table1` reads it from
a directory laid out as described in :mod:`sklearn_scenecrf.datasets`.
Used by ``scenecrf reproduce`` and ``benchmarks/cornell_table1.py``.
"""

import argparse
import inspect
import json
import numbers
import time
from functools import partial
from pathlib import Path

import numpy as np
from sklearn.model_selection import GroupKFold, KFold
from sklearn.utils.parallel import Parallel, delayed

from ..datasets import EDGE_FEATURE_SETS, with_edge_features
from ..features import QuantileStumpBinner, SceneGraphStacker
from ..graphs import SceneGraph
from ..inference import INFERENCE_METHODS
from ..metrics import bootstrap_intervals, fold_average, labelling_scores
from ..model import ParsimoniousMRFClassifier
from ..utils._atomic import atomic_open
from ..utils._checks import check_int

__all__ = ["PAPER", "ALL_ROWS", "NODE_ROWS", "MRF_ROWS", "COMPARED_INFERENCE", "run_table1",
           "mrf_model", "mean_table", "format_table", "add_arguments", "run_from_args",
           "feature_columns", "raw_graphs", "binned", "choose_setting", "setting_label",
           "run_row", "stacked_scenes", "NODE_STACKING"]

PAPER = {  # (micro P/R, macro P, macro R) for home and office, Table 1
    "home": {"chance": (29.38, 5.88, 5.88), "svm_node_only_image": (38.00, 15.03, 14.50),
             "svm_node_only_shape": (56.25, 35.90, 36.52),
             "svm_node_only": (56.50, 37.18, 34.73), "svm_mrf_assoc": (62.50, 44.65, 38.34),
             "svm_mrf_nonassoc": (72.38, 57.82, 53.62),
             "svm_mrf_parsimon": (73.38, 56.81, 54.80)},
    "office": {"chance": (26.23, 5.88, 5.88), "svm_node_only_image": (46.67, 35.73, 31.67),
               "svm_node_only_shape": (75.36, 64.56, 60.88),
               "svm_node_only": (77.97, 69.44, 66.23), "svm_mrf_assoc": (75.94, 63.89, 61.79),
               "svm_mrf_nonassoc": (81.45, 76.79, 70.07),
               "svm_mrf_parsimon": (84.06, 80.52, 72.64)},
}
NODE_ROWS = {"svm_node_only_image": "image", "svm_node_only_shape": "shape",
             "svm_node_only": "image+shape"}
MRF_ROWS = {"svm_mrf_assoc": "associative", "svm_mrf_nonassoc": "non_associative",
            "svm_mrf_parsimon": "parsimonious"}
ALL_ROWS = ["chance", *NODE_ROWS, *MRF_ROWS, "inference"]
#: The backends of the ``inference`` row (PuLP's MIP is ``"mip"`` in another solver).
COMPARED_INFERENCE = tuple(m for m in INFERENCE_METHODS if m != "pulp")
LOSSES = ("micro", "macro")
#: The figures of a row, as :func:`~sklearn_scenecrf.metrics.labelling_scores` names them.
FIGURES = ("micro_precision", "micro_recall", "macro_precision", "macro_recall")
_SHORT = dict(zip(FIGURES, ("micro P", "micro R", "macro P", "macro R")))
NODE_STACKING = ("none", "forest")
IMAGE_PREFIXES = ("H_hist", "S_hist", "V_hist", "HAvg", "SAvg", "VAvg", "HOG")


def feature_columns(names, subset):
    """Mask of the raw node-feature columns of ``subset``: image, shape or image+shape."""
    image = np.array([n.startswith(IMAGE_PREFIXES) for n in names])
    return {"image": image, "shape": ~image, "image+shape": np.ones(len(names), bool)}[subset]


def raw_graphs(bunch):
    """Raw-feature node-only graphs: the svm_struct segments if present, else all mapped ones."""
    raw = bunch.raw
    if bunch.graphs:
        key = {(s, g): r for r, (s, g) in enumerate(zip(raw.scene, raw.segment))}
        out = []
        for g in bunch.graphs:
            rows = [key.get((int(g.scene_id), int(s))) for s in g.segment_ids]
            if any(r is None for r in rows):
                raise ValueError(f"scene {g.scene_id}: segments missing from the raw features")
            out.append(SceneGraph(raw.data[rows], labels=g.labels, scene_id=g.scene_id))
        return out
    ok = np.array([lab is not None for lab in raw.labels])
    out = []
    for s in np.unique(raw.scene[ok]):
        m = ok & (raw.scene == s)
        out.append(SceneGraph(raw.data[m], labels=raw.labels[m].astype(str), scene_id=str(s)))
    return out


def binned(graphs, cols, train_idx):
    """Node features of ``cols`` binned by quantile stumps fitted on the training scenes."""
    binner = QuantileStumpBinner(10).fit(np.vstack([graphs[i].node_features[:, cols]
                                                    for i in train_idx]))
    return [SceneGraph(binner.transform(g.node_features[:, cols]), labels=g.labels,
                       scene_id=g.scene_id) for g in graphs], binner


def _fit_score(make, setting, train, test, one_job, prepare=None):
    if prepare is not None:
        train, test = prepare(setting, train, test)
    clf = make(setting)
    if one_job:  # the fits are the parallel tasks: no nested workers
        clf.set_params(n_jobs=None)
    clf.fit(train)
    return labelling_scores([g.labels for g in test], clf.predict(test))["micro_recall"]


def setting_label(setting):
    """``"C=1, loss=macro"``: a setting of the inner search as the log and the JSON show it."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in setting.items())


def _inner_splits(n, n_inner, n_repeats, random_state):
    """Folds of ``n`` scenes: GroupKFold, then ``n_repeats - 1`` shuffled KFolds."""
    splits = list(GroupKFold(n_inner).split(np.zeros(n), groups=np.arange(n)))
    for r in range(1, n_repeats):
        # one scene a group, so a KFold over scenes is a GroupKFold by scene
        splits += KFold(n_inner, shuffle=True, random_state=random_state + r).split(np.zeros(n))
    return splits


def choose_setting(make, data, grid, n_inner=3, n_jobs=None, prepare=None, n_repeats=1,
                   random_state=0):
    """Inner GroupKFold over the training scenes: the setting with the best micro recall.

    ``grid`` is a list of settings (dicts such as ``{"C": 1.0, "loss": "macro"}``),
    ``make(setting)`` builds the classifier and ``data(setting)`` gives the
    training scenes, the same scenes in the same order for every setting (the
    edge features may differ).  ``prepare(setting, train, test)``, if given,
    returns the two fitted-on-train transformations of the scenes of one split
    (see :func:`stacked_scenes`).  With ``n_repeats`` > 1 the inner CV is
    repeated on shuffled folds (seeded by ``random_state``) and every setting
    scored by its mean over all of them: with a few scenes per inner fold the
    scores of close settings swap from one split to the next, and the mean of
    several splits chooses more steadily.  Ties go to the earlier setting.
    The fits run in parallel over settings and inner folds (``n_jobs``).
    Returns the setting and the mean inner score of each (by
    :func:`setting_label`).
    """
    if len(grid) == 1:
        return grid[0], {}
    scenes = [data(s) for s in grid]
    n = len(scenes[0])
    splits = _inner_splits(n, n_inner, n_repeats, random_state)
    got = Parallel(n_jobs=n_jobs)(
        delayed(_fit_score)(make, s, [sc[i] for i in tr], [sc[i] for i in te],
                            n_jobs not in (None, 1), prepare)
        for s, sc in zip(grid, scenes) for tr, te in splits)
    means = [float(np.mean(got[k * len(splits):(k + 1) * len(splits)])) for k in range(len(grid))]
    # argmax takes the first of equal scores: ties go to the earlier setting
    return grid[int(np.argmax(means))], dict(zip(map(setting_label, grid), means))


def run_row(name, make, data, folds, grid, log, inference=None, n_jobs=None, prepare=None,
            n_repeats=1, random_state=0):
    """Cross-validate one row; per inference backend: (backend, scores, s/scene, chosen, labels).

    ``chosen`` is the setting of every fold, ``labels`` a ``(true, predicted)``
    pair of per-scene label lists for every fold.

    ``make``, ``data``, ``grid``, ``n_repeats`` and ``random_state`` as
    :func:`choose_setting` takes them, ``data`` giving all the scenes of which
    ``folds`` index the training and test ones.
    """
    def subset(s, idx):
        scenes = data(s)
        return [scenes[i] for i in idx]

    per_fold, secs, chosen, labels = [], [], [], []
    for f, (tr, te) in enumerate(folds):
        setting, inner = choose_setting(make, lambda s, tr=tr: subset(s, tr), grid, n_jobs=n_jobs,
                                        prepare=prepare, n_repeats=n_repeats,
                                        random_state=random_state)
        train, test = subset(setting, tr), subset(setting, te)
        if prepare is not None:
            train, test = prepare(setting, train, test)
        clf = make(setting)
        t = time.perf_counter()
        clf.fit(train)
        fit_s = time.perf_counter() - t
        chosen.append(setting)
        for inf in inference or [None]:
            t = time.perf_counter()
            runs = clf._infer(test, inf)
            sec = [r[3] if r[3] is not None else np.nan for r in runs]
            pred = clf._decode(runs)
            truth = [g.labels for g in test]
            s = labelling_scores(truth, pred)
            per_fold.append((inf, s))
            labels.append((inf, (truth, list(pred))))
            secs.append((inf, np.nanmedian(sec) if np.isfinite(sec).any() else
                         (time.perf_counter() - t) / len(test)))
            log(f"  {name} fold {f + 1} {setting_label(setting)} inference={inf or clf.inference}: "
                f"micro P {100 * s['micro_precision']:.2f} R {100 * s['micro_recall']:.2f} "
                f"macro P {100 * s['macro_precision']:.2f} R {100 * s['macro_recall']:.2f} "
                f"median {secs[-1][1]:.3f} s/scene (fit {fit_s:.1f}s, {clf.n_iter_} rounds"
                f"{', inner ' + str(inner) if inner else ''})")
    out = []
    for inf in inference or [None]:
        avg = fold_average([s for i, s in per_fold if i == inf])
        out.append((inf, avg, float(np.median([t for i, t in secs if i == inf])), chosen,
                    [lab for i, lab in labels if i == inf]))
    return out


def _silent(msg):
    pass


def stacked_scenes(setting, train, test, random_state=0):
    """The scenes of one split with ``setting["node_stacking"]``'s node features.

    ``"forest"``: a :class:`~sklearn_scenecrf.SceneGraphStacker` (its default
    forest, seeded by ``random_state``) fitted on ``train`` appends its class
    probabilities, cross-fitted on the training scenes; ``"none"`` leaves both
    as they are.
    """
    if setting.get("node_stacking", "none") == "none":
        return train, test
    stacker = SceneGraphStacker(random_state=random_state)
    return stacker.fit_transform(train), stacker.transform(test)


def mrf_model(C, potentials, object_parts, *, edge_scale=1.0, train_inference="qpbo",
              loss="micro", max_iter=1000, tol=5e-3, stabilization=0.1, time_limit=10.0,
              pairwise_scale=1.0, n_jobs=None):
    """The classifier of the MRF rows of Table 1, with :func:`run_table1`'s defaults."""
    return ParsimoniousMRFClassifier(
        C=C, potentials=potentials, object_parts=object_parts, edge_scale=edge_scale,
        train_inference=train_inference, loss=loss, max_iter=max_iter, tol=tol,
        stabilization=stabilization, time_limit=time_limit, pairwise_scale=pairwise_scale,
        n_jobs=n_jobs)


def run_table1(data, kind="home", rows=None, *, C=None, C_grid=(0.1, 0.3, 1.0, 3.0),
               edge_scale=1.0, train_inference="qpbo", loss="micro", max_iter=1000, tol=5e-3,
               stabilization=0.1, time_limit=10.0, pairwise_scale=1.0, n_jobs=None,
               edge_features="paper", node_stacking="none", random_state=0, bootstrap=0,
               inner_repeats=1, outer_shuffle=None, log=None):
    """Cross-validate the rows of Table 1 on the Cornell features.

    Parameters
    ----------
    data : str or Path
        The Cornell data directory (see :mod:`sklearn_scenecrf.datasets`).
    kind : {"home", "office"}, default="home"
    rows : list of str, default=None
        Rows to run, from :data:`ALL_ROWS` (default all): ``"chance"``, the
        node-only rows on image, shape and all features, the associative,
        non-associative and parsimonious MRFs, and ``"inference"`` (the
        parsimonious model under every inference backend).
    C : float, default=None
        Use this C and skip the inner search over ``C_grid``.
    C_grid : sequence of float, default=(0.1, 0.3, 1, 3)
    edge_scale : float or "auto", default=1.0
        Edge-feature scale of the MRF rows.
    train_inference : str, default="qpbo"
        Loss-augmented inference of the MRF rows: by default the authors'
        oracle, the roof dual (``"lp"``, the classifier's default, takes
        over ten minutes a fold here).
    loss : {"micro", "macro"} or sequence of them, default="micro"
        Loss of the MRF rows (``"macro"`` weights every segment by the
        inverse frequency of its class, as the authors' ``--l macro``).
        Several: the inner search chooses among them, with C and the edge
        features.
    max_iter : int, default=1000
    tol : float or sequence of float, default=0.005
        Cutting-plane tolerance of the MRF rows (a share of segments).  A
        looser one stops the learner earlier, which acts as regularisation.
        Several: the inner search chooses among them, with the other settings.
    stabilization : float, default=0.1
        Where the MRF rows' learner asks its oracle (see
        :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier`).
    time_limit : float, default=10.0
        Seconds per scene for inference in prediction.
    pairwise_scale : float, default=1.0
        Factor on the MRF rows' pairwise scores in prediction (see
        :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier`); ``1.5`` is the
        value that passed the README's test on fresh outer splits.
    n_jobs : int, default=None
        Parallel fits of the inner search; the final fit of each fold runs
        its oracle over scenes in parallel.
    edge_features : str or sequence of str, default="paper"
        Edge features of the MRF rows: ``"paper"``, the paper's E1-E8, E1-E2
        associative (:func:`~sklearn_scenecrf.datasets.paper_edge_features`);
        ``"paper+occupancy"``, those and the authors' occupancy value
        (non-associative); or ``"file"``, all 43 of the files with their
        header's split (only the first, a HOG difference, associative).
        Several: the inner search chooses among them.
    node_stacking : {"none", "forest"} or sequence of them, default="none"
        Node features of the MRF rows: the files' binned ones (``"none"``),
        or those and the class probabilities of a random forest on them,
        cross-fitted on the training scenes (``"forest"``,
        :class:`~sklearn_scenecrf.SceneGraphStacker`; fitted on the
        training scenes of every split, inner ones included).  Several: the
        inner search chooses.
    random_state : int, default=0
        Seed of the stacked forest and of the bootstrap (the only random
        choices of the run).
    bootstrap : int, default=0
        Scene resamples for 95 % intervals of every row's figures
        (:func:`~sklearn_scenecrf.metrics.bootstrap_intervals`; the test
        scenes of each fold drawn with replacement); 0 for none.
    inner_repeats : int, default=1
        Repeats of the inner 3-fold CV (the first as before, the others on
        shuffled folds seeded by ``random_state``): every candidate setting
        is scored by its mean over all of them (see :func:`choose_setting`).
    outer_shuffle : int or sequence of int, default=None
        Seed of a shuffled outer 4-fold split of the scenes, in place of the
        authors' split (or of the unshuffled ``GroupKFold`` where the data
        has no fold files): how much a figure owes to the one split.
        Several distinct seeds run the table on each split and return the
        mean (:func:`mean_table`), not with ``bootstrap``.
    log : callable, default=None
        Called with one progress line at a time (e.g. printing to stderr).

    Returns
    -------
    table : dict
        ``kind``, ``C_grid``, ``edge_features``, ``loss``, ``node_stacking``,
        ``tol`` (a name or value, or the list of candidates), ``bootstrap``,
        ``inner_repeats``, ``random_state``, ``outer_shuffle``, ``n_folds``
        and ``rows``: one dict per result with ``features``, ``algorithm``,
        ``inference``, the four figures in percent, ``seconds_per_scene``,
        ``settings`` (the setting the inner search chose on each fold) and,
        with ``bootstrap``, ``intervals`` (each figure's 95 % interval, in
        percent).  With several ``outer_shuffle`` seeds, ``outer_shuffle``
        is their list, the figures are means over the splits, and every row
        has ``per_split`` (each figure's list, one value per split).

    Raises
    ------
    ValueError
        If the directory does not exist or holds no scenes of ``kind``, or
        a row is unknown.

    Examples
    --------
    >>> from sklearn_scenecrf.datasets import default_data_dir
    >>> from sklearn_scenecrf.experiments import format_table, run_table1
    >>> data = default_data_dir()
    >>> if data is not None:  # the Cornell data is not shipped
    ...     print(format_table(run_table1(data, rows=["chance"])))  # doctest: +SKIP
    """
    arguments = dict(locals())  # for one run per split of several outer_shuffle seeds
    from ..datasets import load_cornell

    log = log or _silent
    rows = list(ALL_ROWS) if rows is None else [r for r in rows if r]
    unknown = set(rows) - set(ALL_ROWS)
    if unknown:
        raise ValueError(f"unknown rows {sorted(unknown)}; choose from {ALL_ROWS}")
    if kind not in PAPER:
        raise ValueError(f"kind must be 'home' or 'office', got {kind!r}")
    grid = [float(C)] if C is not None else [float(c) for c in C_grid]
    edge_sets = _candidates(edge_features, "edge_features", EDGE_FEATURE_SETS)
    losses = _candidates(loss, "loss", LOSSES)
    stackings = _candidates(node_stacking, "node_stacking", NODE_STACKING)
    tols = _tolerances(tol)
    bootstrap = check_int("bootstrap", bootstrap, 0)
    inner_repeats = check_int("inner_repeats", inner_repeats, 1)
    inner = {"n_repeats": inner_repeats, "random_state": random_state}
    if outer_shuffle is not None:
        seeds = _seeds([outer_shuffle] if isinstance(outer_shuffle, numbers.Integral)
                       else outer_shuffle)
        if len(seeds) > 1:
            if bootstrap:
                raise ValueError("bootstrap intervals are per outer split; give one "
                                 "outer_shuffle seed with bootstrap")
            return mean_table([run_table1(**{**arguments, "outer_shuffle": s})
                               for s in seeds])
        outer_shuffle = seeds[0]
    root = Path(data)
    if not root.is_dir():
        raise ValueError(f"Cornell data directory {root} does not exist")
    bunch = load_cornell(root, kind, edge_features="file")
    if not bunch.graphs and bunch.raw is None:
        raise ValueError(f"{root} holds no Cornell {kind} scenes (expected {kind}/datas_*.txt "
                         f"or {kind}_data_nodefeats.txt)")
    if not bunch.graphs and "labels" not in bunch.raw:
        raise ValueError(f"{root}: {kind}_data_nodefeats.txt has no class labels without "
                         f"svm_struct scenes; it needs meta/{kind}_labelmap.txt and "
                         "meta/labels.txt")
    results = []

    def add(features, algorithm, inference, s, sec, settings=None, labels=None):
        row = {"features": features, "algorithm": algorithm, "inference": inference,
               **{k: 100 * s[k] for k in FIGURES},
               "seconds_per_scene": sec, "settings": settings or []}
        if bootstrap and labels:
            ci = bootstrap_intervals([t for t, _ in labels], [p for _, p in labels],
                                     n_resamples=bootstrap, random_state=random_state)
            row["intervals"] = {k: [100 * ci[k][0], 100 * ci[k][1]] for k in FIGURES}
        results.append(row)

    graphs_raw = raw_graphs(bunch) if bunch.raw is not None else None
    base = bunch.graphs or graphs_raw
    if outer_shuffle is not None:
        # one scene per group, so KFold over scenes is a group split
        log(f"shuffled outer 4-fold split of the scenes (seed {outer_shuffle})")
        folds = list(KFold(4, shuffle=True, random_state=outer_shuffle).split(base))
    elif bunch.folds:
        folds = bunch.folds
    else:
        log(f"no fold files for {kind}: 4-fold GroupKFold by scene")
        groups = np.arange(len(graphs_raw))
        folds = list(GroupKFold(4).split(graphs_raw, groups=groups))

    if "chance" in rows:
        per, labels = [], []
        for tr, te in folds:
            lab = np.concatenate([base[i].labels for i in tr])
            vals, cnt = np.unique(lab, return_counts=True)
            top = vals[np.argmax(cnt)]
            labels.append(([base[i].labels for i in te],
                           [np.full(base[i].n_nodes, top) for i in te]))
            per.append(labelling_scores(*labels[-1]))
        add("none", "chance", None, fold_average(per), 0.0, labels=labels)

    for row, subset in NODE_ROWS.items():
        if row not in rows:
            continue
        if graphs_raw is None:
            log(f"skipping {row}: no raw node features")
            continue
        cols = feature_columns(bunch.raw.feature_names, subset)
        per, chosen, labels = [], [], []
        for f, (tr, te) in enumerate(folds):
            gb, _ = binned(graphs_raw, cols, tr)
            make = lambda s: ParsimoniousMRFClassifier(  # noqa: E731
                C=s["C"], potentials="node_only", max_iter=max_iter, n_jobs=n_jobs)
            res = run_row(f"{row} [fold {f + 1}]", make, lambda s, gb=gb: gb, [(tr, te)],
                          [{"C": c} for c in grid], log, n_jobs=n_jobs, **inner)
            per.append(res[0][1])
            chosen += res[0][3]
            labels += res[0][4]
        add(subset, "svm_node_only", None, fold_average(per), 0.0, chosen, labels)

    if bunch.graphs and graphs_raw is not None and "svm_node_only" in rows:
        # how close is our binning to the shipped bits (stumps fitted on all segments)?
        allraw = np.vstack([g.node_features for g in graphs_raw])
        bits = QuantileStumpBinner(10).fit(allraw).transform(allraw)
        shipped = np.vstack([g.node_features for g in bunch.graphs])
        log(f"binning check: {100 * np.mean(bits == shipped):.2f} % of node bits equal the "
            "shipped ones (stumps from all segments)")

    object_parts = [[bunch.class_names[c] for c in obj] for obj in bunch.object_parts]
    need_edges = [r for r in MRF_ROWS if r in rows] + (["inference"] if "inference" in rows else [])
    if need_edges and not bunch.graphs:
        log(f"skipping {need_edges}: no svm_struct scenes with edges for {kind}")
    elif need_edges:
        graphs = {e: [with_edge_features(g, e) for g in bunch.graphs] for e in edge_sets}
        settings = [{"C": c, "edge_features": e, "loss": lo, "node_stacking": st, "tol": t}
                    for c in grid for e in edge_sets for lo in losses for st in stackings
                    for t in tols]
        for row, pot in MRF_ROWS.items():
            want_inf = row == "svm_mrf_parsimon" and "inference" in rows
            if row not in rows and not want_inf:
                continue
            make = lambda s, pot=pot: mrf_model(  # noqa: E731
                s["C"], pot, object_parts, edge_scale=edge_scale,
                train_inference=train_inference, loss=s["loss"], max_iter=max_iter,
                tol=s["tol"], stabilization=stabilization, time_limit=time_limit,
                pairwise_scale=pairwise_scale, n_jobs=n_jobs)
            infs = list(COMPARED_INFERENCE) if want_inf else ["mip"]
            for inf, avg, sec, chosen, labels in run_row(
                    row, make, lambda s: graphs[s["edge_features"]], folds, settings, log,
                    infs, n_jobs=n_jobs, prepare=partial(stacked_scenes,
                                                         random_state=random_state),
                    **inner):
                if inf == "mip" and row in rows:
                    add("image+shape & context", row, "mip", avg, sec, chosen, labels)
                if want_inf:
                    add("image+shape & context", "svm_mrf_parsimon (inference)", inf, avg, sec,
                        chosen, labels)
    return {"kind": kind, "C_grid": grid, "edge_features": _one_or_all(edge_sets),
            "loss": _one_or_all(losses), "node_stacking": _one_or_all(stackings),
            "tol": _one_or_all(tols), "pairwise_scale": pairwise_scale,
            "bootstrap": bootstrap, "inner_repeats": inner_repeats,
            "random_state": random_state, "outer_shuffle": outer_shuffle,
            "n_folds": len(folds), "rows": results}


def _seeds(value):
    """Distinct outer-split seeds (integers >= 0) from a sequence, in order."""
    try:
        seeds = [check_int("outer_shuffle", v, 0) for v in value]
    except TypeError:
        raise ValueError(f"outer_shuffle must be an integer >= 0 or a sequence of them, "
                         f"got {value!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"outer_shuffle must be one or more distinct seeds, got {value!r}")
    return seeds


def mean_table(tables):
    """Tables of the same rows on several outer splits, averaged row by row.

    Every figure is the mean over the splits; ``per_split`` holds each
    split's, ``outer_shuffle`` the seeds, ``settings`` every fold's choice.
    """
    if len({tuple((r["features"], r["algorithm"], r["inference"]) for r in t["rows"])
            for t in tables}) != 1:
        raise ValueError("the tables hold different rows")
    rows = []
    for group in zip(*(t["rows"] for t in tables)):
        row = {k: group[0][k] for k in ("features", "algorithm", "inference")}
        row.update({k: float(np.mean([r[k] for r in group])) for k in FIGURES})
        row["seconds_per_scene"] = float(np.mean([r["seconds_per_scene"] for r in group]))
        row["settings"] = [s for r in group for s in r["settings"]]
        row["per_split"] = {k: [r[k] for r in group] for k in FIGURES}
        rows.append(row)
    return {**tables[0], "outer_shuffle": [t["outer_shuffle"] for t in tables], "rows": rows}


def _one_or_all(names):
    return names[0] if len(names) == 1 else names


def _tolerances(value):
    """``tol``'s candidates as a list of distinct positive floats."""
    vals = [value] if np.ndim(value) == 0 else list(value)
    try:
        vals = [float(v) for v in vals]
    except (TypeError, ValueError):
        raise TypeError(f"tol must be a number or a sequence of numbers, got {value!r}") from None
    if not vals or not all(np.isfinite(v) and v > 0 for v in vals):
        raise ValueError(f"tol must be one or more positive numbers, got {value!r}")
    return list(dict.fromkeys(vals))


def _candidates(value, name, allowed):
    """A setting's candidates as a list: one name, or a sequence of them, each in ``allowed``."""
    vals = [value] if isinstance(value, str) else list(value)
    bad = [v for v in vals if v not in allowed]
    if not vals or bad:
        raise ValueError(f"{name} must be one or more of {', '.join(allowed)}, got {value!r}")
    return list(dict.fromkeys(vals))


def format_table(table):
    """Our figures beside the paper's, as printed by ``scenecrf reproduce``."""
    paper = PAPER[table["kind"]]
    lines = [f"\nTable 1 ({table['kind']} scenes, {table['n_folds']} folds, "
             f"C grid {table['C_grid']}, edge features: "
             f"{_names(table.get('edge_features', 'paper'))}, "
             f"loss: {_names(table.get('loss', 'micro'))}, "
             f"node stacking: {_names(table.get('node_stacking', 'none'))}, "
             f"tol: {_names(table.get('tol', 0.005), '{:g}'.format)}"
             + (f", pairwise scale {table['pairwise_scale']:g}"
                if table.get("pairwise_scale", 1.0) != 1.0 else "")
             + (f", inner CV repeated {table['inner_repeats']} times"
                if table.get("inner_repeats", 1) > 1 else "")
             + _outer_split(table.get("outer_shuffle")) + "):",
             f"{'features':24s} {'algorithm':30s} {'inference':14s} {'micro P':>8s} "
             f"{'micro R':>8s} {'macro P':>8s} {'macro R':>8s} {'s/scene':>8s}  "
             "paper (micro, macro P, macro R)"]
    for r in table["rows"]:
        key = r["algorithm"] if r["algorithm"] != "svm_node_only" else \
            {"image": "svm_node_only_image", "shape": "svm_node_only_shape"}.get(
                r["features"], "svm_node_only")
        ref = None if r["algorithm"].endswith("(inference)") else paper.get(key, None)
        ref_s = "" if ref is None else f"  {ref[0]:.2f} {ref[1]:.2f} {ref[2]:.2f}"
        lines.append(
            f"{r['features']:24s} {r['algorithm']:30s} {str(r['inference'] or '-'):14s} "
            f"{r['micro_precision']:8.2f} {r['micro_recall']:8.2f} {r['macro_precision']:8.2f} "
            f"{r['macro_recall']:8.2f} {r['seconds_per_scene']:8.4f}{ref_s}")
        if r.get("per_split"):
            ps = r["per_split"]
            lines.append(f"{'':24s} sd over {len(ps['micro_precision'])} splits: " + ", ".join(
                f"{_SHORT[k]} {np.std(ps[k], ddof=1):.2f}" for k in FIGURES)
                + "; micro P per split: " + ", ".join(f"{v:.2f}" for v in ps["micro_precision"]))
        if r.get("intervals"):
            ci = r["intervals"]
            lines.append(f"{'':24s} 95 % interval, {table.get('bootstrap', '')} scene "
                         "resamples: " + ", ".join(
                             f"{_SHORT[k]} {ci[k][0]:.2f}-{ci[k][1]:.2f}" for k in FIGURES))
    return "\n".join(lines)


def _outer_split(seeds):
    if seeds is None:
        return ""
    if isinstance(seeds, numbers.Integral):
        return f", shuffled outer folds (seed {seeds})"
    return (f", mean over {len(seeds)} shuffled outer splits "
            f"(seeds {', '.join(map(str, seeds))})")


def _names(v, fmt=str):
    """One candidate, or several joined by "or", each through ``fmt``."""
    return fmt(v) if isinstance(v, str) or np.ndim(v) == 0 else " or ".join(map(fmt, v))


def add_arguments(parser, data_required=True):
    """The command-line options of the Table 1 run (shared by the CLI and the benchmark)."""
    if data_required:
        parser.add_argument("--data", required=True, help="the Cornell data directory")
    else:
        parser.add_argument("--data", default=None, metavar="DIR",
                            help="the Cornell data directory (default: $SCENECRF_CORNELL_DIR, "
                                 "else ../shared/data/cornell from the current directory)")
    # the defaults are run_table1's own: one place to change them
    d = {k: p.default for k, p in inspect.signature(run_table1).parameters.items()}
    parser.add_argument("--kind", default=d["kind"], choices=list(PAPER))
    parser.add_argument("--rows", type=_parse_rows, default=list(ALL_ROWS),
                        help=f"comma-separated rows (default all: {','.join(ALL_ROWS)})")
    parser.add_argument("--C", type=float, default=d["C"], help="skip the inner search")
    parser.add_argument("--C-grid", default=",".join(f"{c:g}" for c in d["C_grid"]),
                        help="C values of the inner 3-fold search (default %(default)s)")
    parser.add_argument("--edge-scale", default=d["edge_scale"],
                        help="edge-feature scale of the MRF rows: a number or 'auto' "
                             "(default %(default)s)")
    parser.add_argument("--train-inference", default=d["train_inference"],
                        help="loss-augmented inference of the MRF rows (default %(default)s, "
                             "the authors' roof dual; lp takes over ten minutes a fold)")
    parser.add_argument("--loss", type=_parse_choices("loss", LOSSES), default=d["loss"],
                        help="loss of the MRF rows: every segment alike (micro) or "
                             "weighted by the inverse frequency of its class (macro); "
                             "comma-separated: the inner search chooses (default %(default)s)")
    parser.add_argument("--max-iter", type=int, default=d["max_iter"])
    parser.add_argument("--tol", type=_parse_tol, default=d["tol"],
                        help="cutting-plane tolerance of the MRF rows, a share of segments; "
                             "a looser one stops earlier; comma-separated: the inner search "
                             "chooses (default %(default)s)")
    parser.add_argument("--stabilization", type=float, default=d["stabilization"],
                        help="where the MRF rows' learner asks its oracle, in (0, 1]: "
                             "1 at the working set's optimum, below 1 nearer the best "
                             "weights so far (default %(default)s)")
    parser.add_argument("--time-limit", type=float, default=d["time_limit"],
                        help="seconds per scene for inference in prediction")
    parser.add_argument("--pairwise-scale", type=float, default=d["pairwise_scale"],
                        help="factor on the MRF rows' pairwise scores in prediction, not "
                             "while learning (default %(default)s; 1.5 passed the README's "
                             "test on fresh outer splits)")
    parser.add_argument("--n-jobs", type=int, default=d["n_jobs"])
    parser.add_argument("--edge-features", type=_parse_choices("edge_features", EDGE_FEATURE_SETS),
                        default=d["edge_features"],
                        help="edge features of the MRF rows: paper (E1-E8, E1-E2 "
                             "associative; the default), paper+occupancy (and the authors' "
                             "occupancy value), or file (all 43, split as the files' header "
                             "says); comma-separated: the inner search chooses")
    parser.add_argument("--node-stacking",
                        type=_parse_choices("node_stacking", NODE_STACKING),
                        default=d["node_stacking"],
                        help="node features of the MRF rows: the binned ones (none; the "
                             "default) or those and a random forest's cross-fitted class "
                             "probabilities (forest); comma-separated: the inner search "
                             "chooses")
    parser.add_argument("--random-state", type=int, default=d["random_state"],
                        help="seed of the stacked forest and of the bootstrap "
                             "(default %(default)s)")
    from ..utils._arguments import nonnegative_int, positive_int

    parser.add_argument("--bootstrap", type=nonnegative_int, default=d["bootstrap"],
                        help="scene resamples for a 95 %% interval of every figure (the "
                             "test scenes of each fold drawn with replacement); 0 for none "
                             "(default %(default)s)")
    parser.add_argument("--inner-repeats", type=positive_int, default=d["inner_repeats"],
                        help="repeats of the inner 3-fold CV, the later ones on shuffled "
                             "folds; every candidate is scored by its mean over all "
                             "(default %(default)s)")
    parser.add_argument("--outer-shuffle", type=_parse_seeds, default=d["outer_shuffle"],
                        metavar="SEED[,SEED...]",
                        help="a shuffled outer 4-fold split of the scenes with this seed, "
                             "in place of the authors' split; several seeds: the table "
                             "averaged over their splits, with the spread")
    parser.add_argument("--json", default=None, help="also write the results there")
    return parser


def _parse_rows(value):
    """argparse type of ``--rows``: the names, each one of :data:`ALL_ROWS`."""
    rows = [r for r in value.split(",") if r]
    unknown = set(rows) - set(ALL_ROWS)
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown rows {sorted(unknown)}; choose from {', '.join(ALL_ROWS)}")
    return rows


def _parse_choices(name, allowed):
    """argparse type: a comma-separated list of names from ``allowed`` (:func:`_candidates`)."""
    def parse(value):
        try:
            return _one_or_all(_candidates([v for v in value.split(",") if v], name, allowed))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{exc} (comma-separated)") from None
    return parse


def _parse_seeds(value):
    """argparse type of ``--outer-shuffle``: one seed, or several distinct ones as a list."""
    try:
        seeds = _seeds([int(v) for v in value.split(",") if v.strip()])
    except ValueError:
        raise argparse.ArgumentTypeError(
            "--outer-shuffle must be one or more distinct integers >= 0, comma-separated, "
            f"got {value!r}") from None
    return seeds[0] if len(seeds) == 1 else seeds


def _parse_tol(value):
    """argparse type of ``--tol``: one positive number or comma-separated ones."""
    try:
        return _one_or_all(_tolerances([v for v in value.split(",") if v.strip()]))
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(
            f"--tol must be comma-separated positive numbers, got {value!r}") from None


def _parse_edge_scale(value):
    if value == "auto":
        return value
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"--edge-scale must be a number or 'auto', got {value!r}") from None


def _parse_grid(value):
    try:
        grid = [float(c) for c in value.split(",") if c.strip()]
    except ValueError:
        raise ValueError(f"--C-grid must be comma-separated numbers, got {value!r}") from None
    if not grid:
        raise ValueError("--C-grid is empty")
    return grid


def run_from_args(args, log):
    """Run the table for parsed :func:`add_arguments` options; print it; write the JSON."""
    table = run_table1(
        args.data, args.kind, args.rows, C=args.C, C_grid=_parse_grid(args.C_grid),
        edge_scale=_parse_edge_scale(args.edge_scale), train_inference=args.train_inference,
        loss=args.loss, max_iter=args.max_iter, tol=args.tol, stabilization=args.stabilization,
        time_limit=args.time_limit, pairwise_scale=args.pairwise_scale, n_jobs=args.n_jobs,
        edge_features=args.edge_features, node_stacking=args.node_stacking,
        random_state=args.random_state, bootstrap=args.bootstrap,
        inner_repeats=args.inner_repeats, outer_shuffle=args.outer_shuffle, log=log)
    print(format_table(table))
    if args.json:
        with atomic_open(args.json, "w") as fh:
            # the whole record but the fold count, which the rows do not need
            json.dump({k: v for k, v in table.items() if k != "n_folds"}, fh, indent=1)
    return table
