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
from dataclasses import replace
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch

from ..graphs import SceneGraph

__all__ = [
    "read_svmstruct_scene", "read_fold_file", "read_raw_node_features",
    "read_label_names", "read_label_map", "read_object_map", "load_cornell",
    "default_data_dir", "CORNELL_EDGE_FEATURES", "PAPER_EDGE_FEATURES", "EDGE_FEATURE_SETS",
    "paper_edge_features",
]

#: The 43 raw edge features of the authors' svm_struct files, in column order
#: (10 binned bits each): the order in which the authors' feature code
#: (``compute_all_features.cpp``, ``get_pair_features``) writes them.  The
#: files bear it out: every block of 10 bits is a thermometer code, and the
#: blocks of the symmetric features (differences of HOG, hue, coplanarity,
#: convexity, distances, the normals' dot product) are equal on the two
#: directions of an edge, those of the signed ones (saturation and value
#: differences, vertical displacement, angle with the vertical, position from
#: the camera) are not.
CORNELL_EDGE_FEATURES = tuple(
    [f"hog_diff_{i}" for i in range(31)]
    + ["hue_diff", "saturation_diff", "value_diff",             # E1
       "coplanarity", "convexity",                              # E2
       "horizontal_distance", "vertical_displacement",          # E3, E4
       "closest_distance", "vertical_angle_diff", "normal_dot",  # E7, E6, E5
       "camera_position",                                       # E8
       "occupancy"]  # appended by the authors' code with UseVolFeats; not in the paper
)

#: The paper's edge features (its table of features, E1-E8) by potential type:
#: E1 and E2 associative, E3-E8 non-associative (in the files' column order).
PAPER_EDGE_FEATURES = {
    "associative": ("hue_diff", "saturation_diff", "value_diff", "coplanarity", "convexity"),
    "non_associative": ("horizontal_distance", "vertical_displacement", "closest_distance",
                        "vertical_angle_diff", "normal_dot", "camera_position"),
}


#: The ``edge_features`` choices of :func:`load_cornell`.
EDGE_FEATURE_SETS = ("file", "paper", "paper+occupancy")

# The svm_struct header gives no feature dimension, so feature indices have a
# fixed bound (the authors' files use up to 520), and the dense feature
# matrices must stay in proportion to the file: an index typo such as
# 99999999 must not allocate gigabytes.
_MAX_FEATURE_INDEX = 100_000
_DENSE_BUDGET_FACTOR = 16
_DENSE_BUDGET_MIN = 32 * 2**20
_INT64 = (-(2**63), 2**63 - 1)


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


def _read_text(path, what):
    """The text of a data file, with clean errors for missing, binary or odd paths."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such {what} file: {path}")
    if not path.is_file():
        raise ValueError(f"{path}: is not a file ({what})")
    raw = path.read_bytes()
    if b"\0" in raw:
        raise ValueError(f"{path}: not a text file (NUL bytes); expected {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); "
                         f"expected {what}") from None


def _parse_sparse(tokens, n_features, where):
    """'idx:val' tokens (1-based idx) to a dense row."""
    row = np.zeros(n_features)
    if not tokens:
        return row
    idx, vals = _split_pairs(tokens, where, max_index=n_features)
    row[idx - 1] = vals
    return row


def _split_pairs(tokens, where, max_index=_MAX_FEATURE_INDEX):
    """Indices (ints in 1..max_index) and finite values of 'idx:val' tokens."""
    parts = [t.split(":") for t in tokens]
    if any(len(q) != 2 for q in parts):
        raise ValueError(f"{where}: features must be 'index:value' pairs")
    try:
        ints = [int(q[0]) for q in parts]
        vals = np.array([float(q[1]) for q in parts])
    except ValueError:
        raise ValueError(f"{where}: features must be 'index:value' pairs with an integer "
                         "index and a numeric value") from None
    # checked as Python ints, before numpy sees them (10**30 would be an object array)
    if min(ints) < 1:
        raise ValueError(f"{where}: feature indices start at 1, got {min(ints)}")
    if max(ints) > max_index:
        raise ValueError(f"{where}: feature index {max(ints)} is beyond {max_index}, the "
                         "largest this reader accepts (a typo?)")
    idx = np.array(ints, dtype=np.intp)
    if len(np.unique(idx)) != len(idx):
        raise ValueError(f"{where}: repeated feature index")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{where}: feature values hold NaN or inf")
    return idx, vals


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

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the file is not this format, naming the file and line: a header
        that is not four integers with ``N >= 1``, ``E >= 0``, ``K >= 1``,
        ``0 <= A <= 100000``; fewer or more lines than announced (checked
        before anything is allocated for them); malformed or truncated lines,
        non-numeric or non-finite values, integers beyond int64, repeated
        feature indices; feature indices outside ``1..100000`` (the header
        gives no dimension, so this is the bound), or so large that the dense
        feature matrices would take more than 16 times the file's size (and
        32 MB); classes outside ``1..K``; repeated segment ids; edges naming
        unknown segments, self loops, or edge classes that differ from their
        nodes' classes.  No other exception comes out of a bad file.
    OSError
        If the file cannot be read (permissions, I/O errors).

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
    text = _read_text(path, "svm_struct scene")
    # lines split one at a time below: a list of every token would take ~15x the file
    numbered = [(no, ln) for no, ln in enumerate(text.splitlines(), 1) if ln.strip()]
    if not numbered:
        raise ValueError(f"{path}: empty file")
    head_no, head = numbered[0][0], numbered[0][1].split()
    try:
        if len(head) != 4:
            raise ValueError
        n, e, k, a = (int(v) for v in head)
    except ValueError:
        raise ValueError(
            f"{path}:{head_no}: the header must be 'N E K A' (four integers), got "
            f"{' '.join(head)[:80]!r}") from None
    if n < 1:
        raise ValueError(f"{path}:{head_no}: N={n}: the scene has no nodes")
    if e < 0 or k < 1 or a < 0:
        raise ValueError(f"{path}:{head_no}: need E >= 0, K >= 1 and A >= 0, got E={e}, "
                         f"K={k}, A={a}")
    if a > _MAX_FEATURE_INDEX:
        raise ValueError(f"{path}:{head_no}: A={a} associative features, beyond the "
                         f"{_MAX_FEATURE_INDEX} features this reader accepts")
    # the counts against the lines there, before anything is allocated for them
    if len(numbered) < 1 + n + e:
        raise ValueError(
            f"{path}: truncated file: header announces {n} nodes and {e} edges "
            f"({n + e} data lines), found {len(numbered) - 1} data lines, the last at line "
            f"{numbered[-1][0]}")
    if len(numbered) > 1 + n + e:
        raise ValueError(
            f"{path}:{numbered[1 + n + e][0]}: more data lines than the {n} nodes and {e} "
            "edges the header announces")
    node_rows = numbered[1:1 + n]
    edge_rows = numbered[1 + n:]

    def integers(toks, where, what):
        try:
            vals = [int(t) for t in toks]
        except ValueError:
            raise ValueError(f"{where}: {what} must be integers, got {' '.join(toks)[:80]!r}"
                             ) from None
        if any(not _INT64[0] <= v <= _INT64[1] for v in vals):
            raise ValueError(f"{where}: {what} {' '.join(toks)[:80]!r} do not fit in int64")
        return vals

    labels = np.empty(n, dtype=int)
    segs = np.empty(n, dtype=np.int64)
    node_feats = []
    for r, (no, line) in enumerate(node_rows):
        where = f"{path}:{no}"
        toks = line.split()
        if len(toks) < 2:
            raise ValueError(f"{where}: node line needs '<class> <segment> features'")
        label, seg = integers(toks[:2], where, "class and segment id")
        if not 1 <= label <= k:
            raise ValueError(f"{where}: node class {label} outside 1..{k}")
        labels[r], segs[r] = label, seg
        node_feats.append(_split_pairs(toks[2:], where) if len(toks) > 2 else None)
    pos = {int(s): i for i, s in enumerate(segs)}
    if len(pos) != n:
        raise ValueError(f"{path}: repeated segment ids")
    edges = np.empty((e, 2), dtype=np.intp)
    edge_labels = np.empty((e, 2), dtype=int)
    edge_feats = []
    for r, (no, line) in enumerate(edge_rows):
        where = f"{path}:{no}"
        toks = line.split()
        if len(toks) < 4:
            raise ValueError(
                f"{where}: edge line needs '<class_i> <class_j> <seg_i> <seg_j> features'")
        ci, cj, si, sj = integers(toks[:4], where, "edge classes and segment ids")
        try:
            i, j = pos[si], pos[sj]
        except KeyError as exc:
            raise ValueError(f"{where}: edge names unknown segment {exc.args[0]}") from None
        if i == j:
            raise ValueError(f"{where}: edge joins segment {toks[2]} to itself")
        if (ci, cj) != (labels[i], labels[j]):
            raise ValueError(f"{where}: edge classes {(ci, cj)} differ from the classes "
                             f"{(int(labels[i]), int(labels[j]))} of its segments")
        edges[r] = i, j
        edge_labels[r] = ci, cj
        edge_feats.append(_split_pairs(toks[4:], where) if len(toks) > 4 else None)

    # The dense matrices must stay in proportion to the file (sparse lines can
    # name a high index in a few bytes).
    budget = max(_DENSE_BUDGET_MIN, _DENSE_BUDGET_FACTOR * len(text))
    for parsed, rows, what in ((node_feats, node_rows, "node"), (edge_feats, edge_rows, "edge")):
        widths = [int(q[0].max()) if q is not None else 0 for q in parsed]
        if widths and 8 * len(widths) * max(widths) > budget:
            r = int(np.argmax(widths))
            raise ValueError(
                f"{path}:{rows[r][0]}: feature index {widths[r]} makes the {len(widths)} "
                f"{what} rows dense {len(widths)} x {widths[r]} floats "
                f"({8 * len(widths) * widths[r]} bytes), out of proportion to the "
                f"{len(text)}-byte file (a typo in an index?)")

    def dense(parsed, rows):
        d = max((int(q[0].max()) for q in parsed if q is not None), default=0)
        out = np.zeros((len(parsed), d))
        for r, q in enumerate(parsed):
            if q is not None:
                out[r, q[0] - 1] = q[1]
        return out

    X = dense(node_feats, node_rows)
    F = dense(edge_feats, edge_rows)
    d_e = F.shape[1]
    if e and a > d_e:
        raise ValueError(f"{path}: line 1: A={a} associative features but edges have {d_e}")
    if not e:
        F = np.zeros((0, a))
    if class_names is not None:
        names = np.asarray(class_names, dtype=object)
        if names.ndim != 1 or len(names) != k:
            raise ValueError(f"{path}: K={k} but {names.size} class names given")
        labels = names[labels - 1].astype(str)
    scene = re.sub(r"^datas_", "", path.stem)
    try:
        return SceneGraph(
            X, edges, {"associative": F[:, :a], "non_associative": F[:, a:]},
            labels=labels, scene_id=scene, segment_ids=segs,
            metadata={"n_classes": k, "edge_labels": edge_labels, "path": str(path)},
        )
    except (TypeError, ValueError) as exc:  # pragma: no cover - checked above
        raise ValueError(f"{path}: {exc}") from None


def _lines(path, what):
    """The non-empty lines of a text file, stripped, with their line numbers."""
    return [(no, ln.strip()) for no, ln in enumerate(_read_text(path, what).splitlines(), 1)
            if ln.strip()]


def read_fold_file(path):
    """File names listed in a ``fold*_train.txt`` / ``fold*_test.txt`` file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str
        One per non-empty line.

    Raises
    ------
    ValueError
        If the file is empty, not text, repeats a name, or a line holds more
        than one name.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf.datasets import read_fold_file
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = pathlib.Path(d) / "fold1_test.txt"
    ...     _ = f.write_text("datas_1.txt\\ndatas_2.txt\\n")
    ...     out = read_fold_file(f)
    >>> out
    ['datas_1.txt', 'datas_2.txt']
    """
    rows = _lines(path, "fold")
    if not rows:
        raise ValueError(f"{path}: empty fold file")
    for no, ln in rows:
        if len(ln.split()) != 1:
            raise ValueError(f"{path}:{no}: one scene file name a line, got {ln[:80]!r}")
    names = [ln for _, ln in rows]
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise ValueError(f"{path}: repeated scene files {dup[:3]}")
    return names


def read_label_names(path):
    """Raw label names, one a line (``labels.txt``); raw label r is line r.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf.datasets import read_label_names
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = pathlib.Path(d) / "labels.txt"
    ...     _ = f.write_text("wall\\nfloor\\n")
    ...     out = read_label_names(f)
    >>> out
    ['wall', 'floor']
    """
    names = [ln for _, ln in _lines(path, "label names")]
    if not names:
        raise ValueError(f"{path}: empty label-name file")
    return names


def _int_table(path, what):
    rows = []
    for no, ln in _lines(path, what):
        try:
            rows.append((no, [int(v) for v in ln.split()]))
        except ValueError:
            raise ValueError(f"{path}:{no}: {what} must hold integers, got {ln[:80]!r}") from None
    if not rows:
        raise ValueError(f"{path}: empty {what} file")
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

    Raises
    ------
    ValueError
        If a line is not two integers >= 1, or a raw label is mapped twice.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf.datasets import read_label_map
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = pathlib.Path(d) / "home_labelmap.txt"
    ...     _ = f.write_text("33 1\\n1 1\\n2 2\\n")
    ...     out = read_label_map(f)
    >>> out
    {33: 1, 1: 1, 2: 2}
    """
    out = {}
    for no, r in _int_table(path, "a label map"):
        if len(r) != 2:
            raise ValueError(f"{path}:{no}: every label-map line needs 'raw_label class'")
        if min(r) < 1:
            raise ValueError(f"{path}:{no}: raw labels and classes start at 1, got {r}")
        if r[0] in out:
            raise ValueError(f"{path}:{no}: raw label {r[0]} is mapped twice")
        out[r[0]] = r[1]
    return out


def read_object_map(path):
    """One object per line, the classes that are its parts (``*_objectmap.txt``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    objects : list of list of int
        The 1-based classes of each object's parts.

    Raises
    ------
    ValueError
        If a line holds a non-integer, a class below 1 or a repeated class.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf.datasets import read_object_map
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = pathlib.Path(d) / "home_objectmap.txt"
    ...     _ = f.write_text("1\\n3 16 17\\n")
    ...     out = read_object_map(f)
    >>> out
    [[1], [3, 16, 17]]
    """
    rows = _int_table(path, "an object map")
    for no, r in rows:
        if min(r) < 1:
            raise ValueError(f"{path}:{no}: object-map classes start at 1, got {r}")
        if len(set(r)) != len(r):
            raise ValueError(f"{path}:{no}: repeated class in {r}")
    return [r for _, r in rows]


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

    Raises
    ------
    ValueError
        If there is no ``@DATA`` section, fewer than four columns, a row of
        another length, a non-numeric or non-finite value, or a
        non-integer (or beyond int64) scene, segment or label.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from sklearn_scenecrf.datasets import read_raw_node_features
    >>> with tempfile.TemporaryDirectory() as d:
    ...     f = pathlib.Path(d) / "home_data_nodefeats.txt"
    ...     _ = f.write_text("#scene\\n#segment\\n#label\\n#height\\n@DATA\\n1 7 3 0.5\\n")
    ...     raw = read_raw_node_features(f)
    >>> raw.segment.tolist(), raw.data.tolist(), raw.feature_names.tolist()
    ([7], [[0.5]], ['height'])
    """
    path = Path(path)
    names, rows, in_data = [], [], False
    for no, s in _lines(path, "raw node features"):
        if not in_data:
            if s.startswith("#"):
                names.append(s[1:])
            elif s == "@DATA":
                in_data = True
                if len(names) < 4:
                    raise ValueError(f"{path}:{no}: the header names {len(names)} columns; "
                                     "need scene, segment, label and at least one feature")
            continue
        try:
            rows.append([float(v) for v in s.split()])
        except ValueError:
            raise ValueError(f"{path}:{no}: non-numeric value") from None
        if len(rows[-1]) != len(names):
            raise ValueError(
                f"{path}:{no}: {len(rows[-1])} values, header names {len(names)} columns")
        if not np.all(np.isfinite(rows[-1])):
            raise ValueError(f"{path}:{no}: NaN or inf value")
    if not in_data or not rows:
        raise ValueError(f"{path}: no @DATA section with rows")
    a = np.asarray(rows)
    ids = a[:, :3]
    # integers that fit int64 (2**63 is exact as a float): 1e30 would wrap in the cast
    bad = (ids != np.round(ids)) | (ids < -(2.0**63)) | (ids >= 2.0**63)
    if np.any(bad):
        r = int(np.argmax(bad.any(axis=1)))
        raise ValueError(f"{path}: the scene, segment and label columns must hold integers "
                         f"(int64); data row {r + 1} holds {ids[r].tolist()}")
    return Bunch(scene=a[:, 0].astype(int), segment=a[:, 1].astype(int),
                 raw_label=a[:, 2].astype(int), data=a[:, 3:],
                 feature_names=np.array(names[3:]))


def paper_edge_features(graph, n_bins=10, occupancy=False):
    """The graph with the paper's edge features E1-E8 only, split as the paper splits them.

    The svm_struct files' header calls the first ``A`` binned edge features
    associative, and the home files say ``A = 10``: only the first block,
    the difference of the first HOG value, which is not one of the paper's
    features.  The paper (its table of features) uses eleven edge features:
    E1 (differences of the mean hue, saturation and value) and E2
    (coplanarity, convexity) associative, E3-E8 (horizontal distance and
    vertical displacement of the centroids, the normals' dot product, the
    difference of their angles with the vertical, the distance of the closest
    points, the position from the camera) non-associative.  This keeps those
    (see :data:`CORNELL_EDGE_FEATURES`), leaving out the 31 HOG differences
    and the occupancy value.

    Parameters
    ----------
    graph : SceneGraph
        As :func:`read_svmstruct_scene` gives it: 43 raw edge features of
        ``n_bins`` bits each, in the types ``"associative"`` and
        ``"non_associative"``.
    n_bins : int, default=10

    Returns
    -------
    graph : SceneGraph
        The same nodes, edges and labels; edge features ``"associative"``
        (E1-E2, ``5 * n_bins`` columns) and ``"non_associative"`` (E3-E8,
        ``6 * n_bins``; ``7 * n_bins`` with the occupancy).

    Raises
    ------
    ValueError
        If the graph's edge features are not ``43 * n_bins`` columns in all.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import SceneGraph
    >>> from sklearn_scenecrf.datasets import paper_edge_features
    >>> F = np.zeros((2, 430))
    >>> g = SceneGraph(np.zeros((2, 3)), [[0, 1], [1, 0]],
    ...                {"associative": F[:, :10], "non_associative": F[:, 10:]})
    >>> {t: f.shape for t, f in paper_edge_features(g).edge_features.items()}
    {'associative': (2, 50), 'non_associative': (2, 60)}
    """
    want = len(CORNELL_EDGE_FEATURES) * n_bins
    parts = [graph.edge_features[t] for t in ("associative", "non_associative")
             if t in graph.edge_features]
    full = np.hstack(parts) if parts else np.zeros((len(graph.edges), 0))
    if not len(graph.edges):  # a file without edges has no width to check
        full = np.zeros((0, want))
    if full.shape[1] != want or set(graph.edge_features) - {"associative", "non_associative"}:
        raise ValueError(
            f"scene {graph.scene_id!r}: the paper's edge features need the "
            f"{len(CORNELL_EDGE_FEATURES)} x {n_bins} binned edge features of the authors' "
            f"files as types 'associative' and 'non_associative', got "
            f"{ {t: f.shape[1] for t, f in graph.edge_features.items()} }; for files of "
            "another layout use edge_features='file' (--edge-features file), the files' own "
            "split")
    pos = {name: i for i, name in enumerate(CORNELL_EDGE_FEATURES)}

    def cols(names):
        return np.concatenate([np.arange(pos[n] * n_bins, (pos[n] + 1) * n_bins) for n in names])

    names = dict(PAPER_EDGE_FEATURES)
    if occupancy:
        names["non_associative"] += ("occupancy",)
    return replace(graph, edge_features={t: full[:, cols(n)] for t, n in names.items()})


def with_edge_features(graph, edge_features):
    """A file's graph with the edge features of an :data:`EDGE_FEATURE_SETS` choice."""
    if edge_features == "file":
        return graph
    return paper_edge_features(graph, occupancy=edge_features == "paper+occupancy")


def load_cornell(data_dir, kind="home", edge_features="file"):
    """Load a kind's scenes, folds, class names and object parts from a directory.

    Parameters
    ----------
    data_dir : str or Path
        The directory laid out as in this module's docstring.
    kind : {"home", "office"}
    edge_features : {"file", "paper", "paper+occupancy"}, default="file"
        ``"file"``: all edge features, the first ``A`` of the header
        associative, as the files say; ``"paper"``: the paper's E1-E8 only,
        E1-E2 associative (:func:`paper_edge_features`); ``"paper+occupancy"``:
        those and the authors' occupancy value, non-associative.

    Returns
    -------
    data : Bunch
        ``graphs`` (list of SceneGraph, labels as class names; empty when the
        directory has no svm_struct scenes for the kind), ``folds`` (list of
        ``(train_idx, test_idx)``, empty without fold files), ``class_names``,
        ``object_parts`` (lists of class indices, 0-based), ``raw`` (the raw
        node features Bunch with a ``labels`` column of class names, ``None``
        for unmapped segments; or None) and ``kind``.

    Raises
    ------
    ValueError
        If the directory is missing or holds no scenes for ``kind``, or a
        file is corrupt (see the readers), the label map names raw labels
        beyond ``labels.txt``, the object map classes beyond the label map,
        or a fold's training and test files share a scene.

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
    if not isinstance(kind, str) or not kind or any(ch in kind for ch in "/\\"):
        raise ValueError(f"kind must be a name such as 'home' or 'office', got {kind!r}")
    if edge_features not in EDGE_FEATURE_SETS:
        raise ValueError(f"edge_features must be one of {', '.join(map(repr, EDGE_FEATURE_SETS))}, "
                         f"got {edge_features!r}")
    root = Path(data_dir)
    if not root.is_dir():
        raise ValueError(f"data directory {root} does not exist")
    meta = root / "meta"
    class_names = None
    label_map = None
    if (meta / f"{kind}_labelmap.txt").exists() and (meta / "labels.txt").exists():
        map_file = meta / f"{kind}_labelmap.txt"
        label_map = read_label_map(map_file)
        raw_names = read_label_names(meta / "labels.txt")
        beyond = sorted(r for r in label_map if r > len(raw_names))
        if beyond:
            raise ValueError(f"{map_file}: raw labels {beyond[:5]} are beyond the "
                             f"{len(raw_names)} lines of {meta / 'labels.txt'}")
        K = max(label_map.values())
        class_names = []
        for c in range(1, K + 1):
            raws = sorted(r for r, cc in label_map.items() if cc == c)
            if not raws:
                raise ValueError(f"{map_file}: class {c} has no raw label")
            class_names.append(raw_names[raws[0] - 1])
    object_parts = []
    if (meta / f"{kind}_objectmap.txt").exists():
        objects = read_object_map(meta / f"{kind}_objectmap.txt")
        if class_names is not None:
            beyond = sorted({c for obj in objects for c in obj if c > len(class_names)})
            if beyond:
                raise ValueError(f"{meta / f'{kind}_objectmap.txt'}: classes {beyond[:5]} are "
                                 f"beyond the {len(class_names)} classes of the label map")
        object_parts = [[c - 1 for c in obj] for obj in objects if len(obj) > 1]
    sdir = root / kind
    files = sorted(sdir.glob("datas_*.txt"), key=lambda p: (len(p.stem), p.stem)) \
        if sdir.is_dir() else []
    graphs = [with_edge_features(read_svmstruct_scene(f, class_names), edge_features)
              for f in files]
    folds = []
    names = [f.name for f in files]
    for i in range(1, 100):
        tr, te = sdir / f"fold{i}_train.txt", sdir / f"fold{i}_test.txt"
        if not (tr.exists() and te.exists()):
            break
        idx = {n: j for j, n in enumerate(names)}
        try:
            train = np.array([idx[n] for n in read_fold_file(tr)])
            test = np.array([idx[n] for n in read_fold_file(te)])
        except KeyError as exc:
            raise ValueError(f"fold {i} names scene file {exc.args[0]} that is not in "
                             f"{sdir}") from None
        both = sorted(set(train) & set(test))
        if both:  # a test scene seen in training: every score of the fold would be inflated
            raise ValueError(f"fold {i}: scene files {[names[j] for j in both][:3]} are in "
                             f"both {tr.name} and {te.name}")
        folds.append((train, test))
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
