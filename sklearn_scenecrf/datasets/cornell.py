"""Readers for the Cornell 3D scene-labelling features (Koppula et al. 2011).

The data is not shipped with the package; every reader takes a path.  The
layout of a data directory (``kind`` is ``home`` or ``office``)::

    <kind>/datas_<scene>.txt        svm_struct scene files
    <kind>/fold{1..4}_{train,test}.txt
    <kind>_data_nodefeats.txt       raw node features
    meta/labels.txt                 raw label names (1-based line numbers)
    meta/<kind>_labelmap.txt        raw label -> class (1..K)
    meta/<kind>_objectmap.txt       one object per line: its part classes
"""

import os
import re
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch

from ..graph import SceneGraph

__all__ = [
    "read_svmstruct_scene", "read_fold_file", "read_raw_node_features",
    "read_label_names", "read_label_map", "read_object_map", "load_cornell",
    "default_data_dir",
]


def default_data_dir():
    """Where the Cornell features are, if they are anywhere.

    Looks at ``$SCENECRF_CORNELL_DIR``, then ``../shared/data/cornell``
    from the working directory, then ``shared/data/cornell`` beside the
    directory that holds this checkout.

    Returns
    -------
    path : pathlib.Path or None
        The first of those that is a directory, or None.

    Examples
    --------
    >>> from sklearn_scenecrf.datasets import default_data_dir
    >>> path = default_data_dir()  # None where the data is absent
    >>> path is None or path.is_dir()
    True
    """
    env = os.environ.get("SCENECRF_CORNELL_DIR")
    cands = [env] if env else []
    cands += [Path.cwd() / ".." / "shared" / "data" / "cornell",
              Path(__file__).resolve().parents[3] / "shared" / "data" / "cornell"]
    for c in cands:
        if c and Path(c).is_dir():
            return Path(c).resolve()
    return None


def _parse_sparse(tokens, n_features, where):
    """'idx:val' tokens (1-based idx) to a dense row."""
    row = np.zeros(n_features)
    if not tokens:
        return row
    try:
        pairs = np.array([t.split(":") for t in tokens], dtype=float)
    except ValueError:
        raise ValueError(f"{where}: features must be 'index:value' pairs") from None
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        raise ValueError(f"{where}: features must be 'index:value' pairs")
    idx = pairs[:, 0].astype(int) - 1
    if idx.min() < 0 or idx.max() >= n_features:
        raise ValueError(f"{where}: feature index outside 1..{n_features}")
    row[idx] = pairs[:, 1]
    return row


def read_svmstruct_scene(path, class_names=None):
    """Read one scene in the authors' svm_struct format as a :class:`SceneGraph`.

    Line 1 is ``N E K A``; then ``N`` node lines ``<class> <segment> i:v ...``
    and ``E`` edge lines ``<class_i> <class_j> <seg_i> <seg_j> i:v ...``.  The
    first ``A`` edge features become type ``"associative"``, the rest
    ``"non_associative"``.

    Parameters
    ----------
    path : str or Path
        A ``datas_<scene>.txt`` file; the scene id is ``<scene>``.
    class_names : sequence of str, default=None
        Names of classes 1..K; labels are then names, else the 1-based ints.

    Returns
    -------
    graph : SceneGraph
        ``metadata`` holds ``n_classes``, ``edge_labels`` and ``path``.

    Examples
    --------
    A scene of two segments, two classes and one associative edge feature:

    >>> import os, tempfile
    >>> from sklearn_scenecrf.datasets import read_svmstruct_scene
    >>> text = ("2 2 2 1\\n"
    ...         "1 7 1:1 2:0\\n2 8 1:0 2:1\\n"
    ...         "1 2 7 8 1:1 2:0\\n2 1 8 7 1:1 2:1\\n")
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = os.path.join(d, "datas_1.txt")
    ...     with open(path, "w") as fh:
    ...         _ = fh.write(text)
    ...     g = read_svmstruct_scene(path, class_names=["wall", "floor"])
    >>> g.scene_id, g.labels.tolist(), g.edges.tolist()
    ('1', ['wall', 'floor'], [[0, 1], [1, 0]])
    >>> {t: f.shape for t, f in g.edge_features.items()}
    {'associative': (2, 1), 'non_associative': (2, 1)}
    """
    path = Path(path)
    with open(path) as fh:
        lines = [ln.split() for ln in fh if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: empty file")
    try:
        n, e, k, a = (int(v) for v in lines[0])
    except ValueError:
        raise ValueError(
            f"{path}: line 1 must be 'N E K A' (four integers), got {' '.join(lines[0])!r}"
        ) from None
    if n < 1:
        raise ValueError(f"{path}: scene has no nodes")
    if len(lines) < 1 + n + e:
        raise ValueError(
            f"{path}: truncated file: header announces {n} nodes and {e} edges, "
            f"found {len(lines) - 1} data lines"
        )
    node_rows = lines[1:1 + n]
    edge_rows = lines[1 + n:1 + n + e]

    def width(rows, skip):
        m = 0
        for r in rows:
            if len(r) > skip:
                m = max(m, int(r[-1].split(":")[0]))
        return m

    d_n = width(node_rows, 2)
    d_e = width(edge_rows, 4)
    labels = np.empty(n, dtype=int)
    segs = np.empty(n, dtype=int)
    X = np.empty((n, d_n))
    for r, toks in enumerate(node_rows):
        where = f"{path}:{r + 2}"
        if len(toks) < 2:
            raise ValueError(f"{where}: node line needs '<class> <segment> features'")
        try:
            labels[r], segs[r] = int(toks[0]), int(toks[1])
        except ValueError:
            raise ValueError(f"{where}: class and segment id must be integers") from None
        X[r] = _parse_sparse(toks[2:], d_n, where)
    if labels.min() < 1 or labels.max() > k:
        raise ValueError(f"{path}: node classes must lie in 1..{k}")
    pos = {s: i for i, s in enumerate(segs)}
    if len(pos) != n:
        raise ValueError(f"{path}: repeated segment ids")
    edges = np.empty((e, 2), dtype=np.intp)
    edge_labels = np.empty((e, 2), dtype=int)
    F = np.empty((e, d_e))
    for r, toks in enumerate(edge_rows):
        where = f"{path}:{r + 2 + n}"
        if len(toks) < 4:
            raise ValueError(
                f"{where}: edge line needs '<class_i> <class_j> <seg_i> <seg_j> features'")
        try:
            edge_labels[r] = int(toks[0]), int(toks[1])
            edges[r] = pos[int(toks[2])], pos[int(toks[3])]
        except ValueError:
            raise ValueError(f"{where}: edge classes and segment ids must be integers") from None
        except KeyError as exc:
            raise ValueError(f"{where}: edge names unknown segment {exc.args[0]}") from None
        F[r] = _parse_sparse(toks[4:], d_e, where)
    if not 0 <= a <= d_e:
        raise ValueError(f"{path}: A={a} associative features but edges have {d_e}")
    if class_names is not None:
        names = np.asarray(class_names, dtype=object)
        if len(names) != k:
            raise ValueError(f"{path}: K={k} but {len(names)} class names given")
        labels = names[labels - 1].astype(str)
    scene = re.sub(r"^datas_", "", path.stem)
    return SceneGraph(
        X, edges, {"associative": F[:, :a], "non_associative": F[:, a:]},
        labels=labels, scene_id=scene, segment_ids=segs,
        metadata={"n_classes": k, "edge_labels": edge_labels, "path": str(path)},
    )


def _lines(path):
    """The non-empty lines of a text file, stripped."""
    with open(path) as fh:
        return [ln.strip() for ln in fh if ln.strip()]


def read_fold_file(path):
    """File names listed in a ``fold*_train.txt`` / ``fold*_test.txt`` file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str
        One per non-empty line.
    """
    return _lines(path)


def read_label_names(path):
    """Raw label names, one a line (``labels.txt``); raw label r is line r.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str
    """
    return _lines(path)


def _int_table(path, what):
    rows = []
    with open(path) as fh:
        for no, ln in enumerate(fh, 1):
            if not ln.strip():
                continue
            try:
                rows.append([int(v) for v in ln.split()])
            except ValueError:
                raise ValueError(f"{path}:{no}: {what} must hold integers") from None
    return rows


def read_label_map(path):
    """``raw label -> class`` from a ``*_labelmap.txt`` (two ints a line).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    label_map : dict of int to int
        Raw label (1-based line of ``labels.txt``) to class (1..K).
    """
    rows = _int_table(path, "a label map")
    if any(len(r) != 2 for r in rows):
        raise ValueError(f"{path}: every label-map line needs 'raw_label class'")
    return {r[0]: r[1] for r in rows}


def read_object_map(path):
    """One object per line, the classes that are its parts (``*_objectmap.txt``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    objects : list of list of int
        The 1-based classes of each object's parts.
    """
    return _int_table(path, "an object map")


def read_raw_node_features(path):
    """Raw (unbinned) node features with their named columns.

    Parameters
    ----------
    path : str or Path
        A ``<kind>_data_nodefeats.txt`` file: ``#`` lines naming the
        columns, ``@DATA``, then one row per segment.

    Returns
    -------
    raw : Bunch
        ``scene`` (int), ``segment`` (int), ``raw_label`` (int),
        ``data`` (n, n_features) and ``feature_names``.
    """
    path = Path(path)
    names, rows, in_data = [], [], False
    with open(path) as fh:
        for no, ln in enumerate(fh, 1):
            s = ln.strip()
            if not s:
                continue
            if not in_data:
                if s.startswith("#"):
                    names.append(s[1:])
                elif s == "@DATA":
                    in_data = True
                continue
            try:
                rows.append([float(v) for v in s.split()])
            except ValueError:
                raise ValueError(f"{path}:{no}: non-numeric value") from None
            if len(rows[-1]) != len(names):
                raise ValueError(
                    f"{path}:{no}: {len(rows[-1])} values, header names {len(names)} columns")
    if not in_data or not rows:
        raise ValueError(f"{path}: no @DATA section with rows")
    a = np.asarray(rows)
    return Bunch(scene=a[:, 0].astype(int), segment=a[:, 1].astype(int),
                 raw_label=a[:, 2].astype(int), data=a[:, 3:],
                 feature_names=np.array(names[3:]))


def load_cornell(data_dir, kind="home"):
    """Load a kind's scenes, folds, class names and object parts from a directory.

    Parameters
    ----------
    data_dir : str or Path
        The directory laid out as in this module's docstring.
    kind : {"home", "office"}

    Returns
    -------
    data : Bunch
        ``graphs`` (list of SceneGraph, labels as class names; empty when the
        directory has no svm_struct scenes for the kind), ``folds`` (list of
        ``(train_idx, test_idx)``, empty without fold files), ``class_names``,
        ``object_parts`` (lists of class indices, 0-based), ``raw`` (the raw
        node features Bunch with a ``labels`` column of class names, ``None``
        for unmapped segments; or None) and ``kind``.

    See Also
    --------
    default_data_dir : Where the data is looked for.

    Examples
    --------
    The data is not shipped; a directory with one tiny scene and its
    metadata shows the layout:

    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf import load_cornell
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> (root / "home").mkdir()
    >>> (root / "meta").mkdir()
    >>> _ = (root / "home" / "datas_1.txt").write_text(
    ...     "2 2 2 1\\n1 7 1:1 2:0\\n2 8 1:0 2:1\\n1 2 7 8 1:1 2:0\\n2 1 8 7 1:1 2:1\\n")
    >>> _ = (root / "meta" / "labels.txt").write_text("tableTop\\ntableLeg\\n")
    >>> _ = (root / "meta" / "home_labelmap.txt").write_text("1 1\\n2 2\\n")
    >>> _ = (root / "meta" / "home_objectmap.txt").write_text("1 2\\n")
    >>> data = load_cornell(root, "home")
    >>> data.class_names, data.object_parts, data.graphs[0].labels.tolist()
    (['tableTop', 'tableLeg'], [[0, 1]], ['tableTop', 'tableLeg'])
    >>> data.folds  # no fold files in this directory
    []
    >>> import shutil
    >>> shutil.rmtree(root)
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise ValueError(f"data directory {root} does not exist")
    meta = root / "meta"
    class_names = None
    label_map = None
    if (meta / f"{kind}_labelmap.txt").exists() and (meta / "labels.txt").exists():
        label_map = read_label_map(meta / f"{kind}_labelmap.txt")
        raw_names = read_label_names(meta / "labels.txt")
        K = max(label_map.values())
        class_names = []
        for c in range(1, K + 1):
            raws = sorted(r for r, cc in label_map.items() if cc == c)
            if not raws:
                raise ValueError(f"{meta}/{kind}_labelmap.txt: class {c} has no raw label")
            class_names.append(raw_names[raws[0] - 1])
    object_parts = []
    if (meta / f"{kind}_objectmap.txt").exists():
        object_parts = [[c - 1 for c in obj] for obj in read_object_map(
            meta / f"{kind}_objectmap.txt") if len(obj) > 1]
    sdir = root / kind
    files = sorted(sdir.glob("datas_*.txt"), key=lambda p: (len(p.stem), p.stem)) \
        if sdir.is_dir() else []
    graphs = [read_svmstruct_scene(f, class_names) for f in files]
    folds = []
    names = [f.name for f in files]
    for i in range(1, 100):
        tr, te = sdir / f"fold{i}_train.txt", sdir / f"fold{i}_test.txt"
        if not (tr.exists() and te.exists()):
            break
        idx = {n: j for j, n in enumerate(names)}
        try:
            folds.append((np.array([idx[n] for n in read_fold_file(tr)]),
                          np.array([idx[n] for n in read_fold_file(te)])))
        except KeyError as exc:
            raise ValueError(f"fold {i} names scene file {exc.args[0]} that is not in {sdir}") from None
    raw = None
    rawf = root / f"{kind}_data_nodefeats.txt"
    if rawf.exists():
        raw = read_raw_node_features(rawf)
        if label_map is not None:
            raw.labels = np.array(
                [class_names[label_map[r] - 1] if r in label_map else None
                 for r in raw.raw_label], dtype=object)
    if not graphs and raw is None:
        raise ValueError(f"{root} holds neither {kind}/datas_*.txt nor {kind}_data_nodefeats.txt")
    return Bunch(graphs=graphs, folds=folds, class_names=class_names,
                 object_parts=object_parts, raw=raw, kind=kind)
