"""Pictures, headless (matplotlib Agg): labelled clouds, objects found, confusion matrices.

- :func:`plot_labelled_scene`: ground truth beside prediction, coloured by class;
- :func:`plot_objects`: the objects :func:`~sklearn_scenecrf.search.find_objects`
  located, boxed in the cloud;
- :func:`plot_confusion_matrix`: true against predicted segment classes over
  many scenes;
- :func:`point_labels`: per-segment labels spread to the points, for drawing
  or writing a labelled cloud.
"""

from pathlib import Path

import numpy as np

from ..utils._atomic import atomic_path

__all__ = ["point_labels", "plot_labelled_scene", "plot_objects", "plot_confusion_matrix"]


def _save(fig, path):
    """Write the figure to ``path`` atomically (the old picture stays if this fails)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")

_GREY = (0.75, 0.75, 0.75)


def _pyplot():
    import matplotlib

    # no display needed; force=False keeps a backend the caller chose
    # (e.g. sphinx-gallery's or a notebook's)
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def point_labels(scene, graph, segment_labels, missing=""):
    """Spread per-segment labels (aligned with ``graph.segment_ids``) to the points.

    Parameters
    ----------
    scene : Scene
        The segmented scene the graph was built from (``scene.segments``
        set).
    graph : SceneGraph
        Its graph; ``graph.segment_ids[k]`` is the segment of node ``k``.
    segment_labels : array-like of shape (n_nodes,)
        One label per node, e.g. one scene's output of ``predict``.
    missing : str or int, default=""
        Label of points in no segment (``segments == -1``) or in a segment
        the graph does not have.

    Returns
    -------
    labels : ndarray of shape (n_points,)
        Strings when the segment labels are strings.

    Raises
    ------
    ValueError
        If the scene has no segments.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene, SceneGraph
    >>> from sklearn_scenecrf.plotting import point_labels
    >>> scene = Scene(np.zeros((4, 3)), segments=[0, 0, 5, -1])
    >>> graph = SceneGraph(np.zeros((2, 1)), segment_ids=[0, 5])
    >>> point_labels(scene, graph, ["wall", "floor"]).tolist()
    ['wall', 'wall', 'floor', '']
    """
    seg_labels = np.asarray(segment_labels)
    ids = np.asarray(graph.segment_ids)
    out = np.full(scene.n_points, missing, dtype=object)
    if scene.segments is None:
        raise ValueError("the scene has no segments")
    order = np.argsort(ids)
    pos = np.searchsorted(ids[order], scene.segments)
    pos = np.clip(pos, 0, len(ids) - 1)
    hit = (scene.segments >= 0) & (ids[order][pos] == scene.segments)
    out[hit] = seg_labels[order][pos[hit]]
    return out.astype(str) if seg_labels.dtype.kind in "OUS" else out


def _palette(classes):
    from ..pointcloud import class_colors

    return dict(zip(classes, class_colors(len(classes))))


def _colours(labels, palette, default=_GREY):
    """RGB of every label: one lookup per distinct label, not per point."""
    values, inverse = np.unique(labels, return_inverse=True)
    table = np.array([palette.get(v, default) for v in values], dtype=float).reshape(-1, 3)
    return table[inverse.ravel()]


def _subsample(n, max_points, random_state):
    idx = np.arange(n)
    if n > max_points:
        rng = np.random.default_rng(random_state)
        idx = np.sort(rng.choice(idx, max_points, replace=False))
    return idx


def _equal_axes(ax, P):
    """Same scale on x, y and z so that the room is not squashed."""
    span = np.ptp(P, axis=0).max() / 2
    mid = (P.max(axis=0) + P.min(axis=0)) / 2
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(m - span, m + span)


def plot_labelled_scene(scene, predicted=None, *, path=None, classes=None, max_points=60000,
                        elev=35, azim=-60, random_state=0):
    """Render a labelled cloud: ground truth beside prediction, with a class legend.

    Parameters
    ----------
    scene : Scene
        With per-point ``labels`` (ground truth); without them only the
        prediction is drawn.
    predicted : array-like of shape (n_points,), default=None
        Per-point predicted labels (see :func:`point_labels`); one panel if None.
    path : str or Path, default=None
        Write a PNG there.
    classes : sequence, default=None
        Class order of the legend and colours (default: sorted labels seen).
        Labels not in it are drawn grey.
    max_points : int, default=60000
        Points drawn per panel (a random subset, through ``random_state``).
    elev, azim : float, default=35, -60
        Viewing angles in degrees.
    random_state : int, default=0
        Seed of the subset of points drawn.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If ``predicted`` does not have one label per point, or there is
        nothing to draw.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.plotting import plot_labelled_scene
    >>> rng = np.random.default_rng(0)
    >>> scene = Scene(rng.random((500, 3)), labels=np.where(rng.random(500) < 0.5, "wall", "floor"))
    >>> fig = plot_labelled_scene(scene, predicted=np.full(500, "wall"))
    >>> len(fig.axes)
    2
    """
    plt = _pyplot()
    from matplotlib.patches import Patch

    panels = [("ground truth", scene.labels)]
    if predicted is not None:
        predicted = np.asarray(predicted)
        if len(predicted) != scene.n_points:
            raise ValueError(f"predicted has {len(predicted)} labels for {scene.n_points} points")
        panels.append(("prediction", predicted))
    if scene.labels is None:
        panels = panels[1:]
    if not panels:
        raise ValueError("nothing to draw: the scene has no labels and no prediction was given")
    seen = sorted({str(v) for _, lab in panels for v in np.unique(lab.astype(str))
                   if v not in ("", "-1")})
    classes = [str(c) for c in classes] if classes is not None else seen
    colors = _palette(classes)
    idx = _subsample(scene.n_points, max_points, random_state)
    P = scene.points[idx]
    fig = plt.figure(figsize=(6 * len(panels) + 2, 6))
    for k, (title, lab) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        c = _colours(lab[idx].astype(str), colors) if len(idx) else None
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=c, s=0.5, linewidths=0)
        ax.set_title(title)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        _equal_axes(ax, P)
    handles = [Patch(color=colors[c], label=c) for c in classes if c in seen]
    if any(np.isin(lab.astype(str), ["", "-1"]).any() for _, lab in panels):
        # points in no segment (or unlabelled) are grey: say so
        handles.append(Patch(color=_GREY, label="no segment / unlabelled"))
    fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
    fig.subplots_adjust(left=0, right=0.85, wspace=0)
    if path is not None:
        _save(fig, path)
    return fig


# the 12 edges of a box, as pairs of corner indices (corner bits: x, y, z)
_BOX_EDGES = [(a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit]


def plot_objects(scene, objects, *, path=None, labels=None, max_points=60000, elev=35,
                 azim=-60, title=None, random_state=0):
    """Draw a scan with the objects found in it boxed and numbered.

    The points of every object get a colour of their own (in rank order)
    and its bounding box; the rest of the cloud is drawn faintly, grey or
    in its class colours.

    Parameters
    ----------
    scene : Scene
        The scan the objects were found in.
    objects : list of LocatedObject
        From :func:`~sklearn_scenecrf.search.find_objects`.
    path : str or Path, default=None
        Write a PNG there.
    labels : array-like of shape (n_points,), default=None
        Per-point labels to colour the background by (e.g. the prediction);
        grey if None.
    max_points : int, default=60000
        Background points drawn (a random subset, through ``random_state``).
    elev, azim : float, default=35, -60
        Viewing angles in degrees.
    title : str, default=None
    random_state : int, default=0

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.plotting import plot_objects
    >>> from sklearn_scenecrf.search import LocatedObject
    >>> scene = Scene(np.random.default_rng(0).random((300, 3)))
    >>> box = LocatedObject("keyboard", ("keyboard",), np.array([0]), np.full(3, 0.5),
    ...                     np.zeros(3), np.ones(3), 300, 1.0, np.arange(300))
    >>> fig = plot_objects(scene, [box], title="keyboard")
    >>> fig.axes[0].get_title()
    'keyboard'
    """
    plt = _pyplot()
    from matplotlib.patches import Patch

    from ..pointcloud import class_colors

    objects = list(objects)
    idx = _subsample(scene.n_points, max_points, random_state)
    P = scene.points[idx]
    if labels is not None:
        labels = np.asarray(labels).astype(str)
        if len(labels) != scene.n_points:
            raise ValueError(f"labels has {len(labels)} entries for {scene.n_points} points")
        seen = sorted(set(np.unique(labels[idx]).tolist()) - {"", "-1"})
        back = _colours(labels[idx], _palette(seen))
    else:
        back = np.tile((0.5, 0.5, 0.5), (len(idx), 1))
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=back, s=0.5, linewidths=0, alpha=0.45)
    # strong colours for the objects, red first; not the palette's grey, which
    # is the background's
    strong = class_colors(max(len(objects) + 11, 20))
    colors = strong[[3, 1, 2, 4, 5, 6, 8, 9, 0] + list(range(10, len(strong)))]
    handles = []
    for r, (obj, col) in enumerate(zip(objects, colors), 1):
        Q = scene.points[obj.point_indices]
        ax.scatter(Q[:, 0], Q[:, 1], Q[:, 2], color=col, s=1.5, linewidths=0)
        lo, hi = obj.bbox_min, obj.bbox_max
        corners = np.array([[(hi if a & 1 else lo)[0], (hi if a & 2 else lo)[1],
                             (hi if a & 4 else lo)[2]] for a in range(8)])
        for a, b in _BOX_EDGES:
            ax.plot(*corners[[a, b]].T, color=col, linewidth=1.2)
        ax.text(*(obj.centroid[:2]), hi[2] + 0.05, str(r), color=col, fontsize=10)
        score = "" if not np.isfinite(obj.score) else f", score {obj.score:.3g}"
        handles.append(Patch(color=col, label=f"{r}: {obj.label} ({obj.n_points} points{score})"))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    # one scale on all axes, with the box shaped like the room (no empty cube)
    lo, hi = scene.points.min(axis=0), scene.points.max(axis=0)
    for setter, a, b in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lo, hi):
        setter(a, b)
    ax.set_box_aspect(np.maximum(hi - lo, 1e-6), zoom=1.1)
    if title is not None:
        ax.set_title(title)
    if handles:
        fig.legend(handles=handles, loc="lower center", fontsize=8, frameon=False,
                   ncol=1 if len(handles) <= 3 else 2)
    fig.subplots_adjust(left=0, right=1, top=0.93, bottom=0.04 + 0.035 * min(
        len(handles), 3 if len(handles) <= 3 else (len(handles) + 1) // 2))
    if path is not None:
        _save(fig, path)
    return fig


def _flatten(y, name):
    """One flat label array from a flat array or from one array per scene."""
    if isinstance(y, np.ndarray) and y.ndim == 1 and y.dtype != object:
        return y, None
    if isinstance(y, (str, bytes)) or not hasattr(y, "__len__"):
        raise TypeError(f"{name} must be a label array or a list of per-scene label "
                        f"arrays, got {type(y).__name__}")
    y = list(y)
    if not y:
        raise ValueError(f"{name} is empty")
    if all(np.ndim(v) == 0 for v in y):
        return np.asarray(y), None
    parts = [np.asarray(v) for v in y]
    bad = [k for k, v in enumerate(parts) if v.ndim != 1]
    if bad:
        raise ValueError(f"{name}[{bad[0]}] has shape {parts[bad[0]].shape}: expected one "
                         "1-D label array per scene (multi-label matrices are not classes)")
    return np.concatenate(parts), [len(v) for v in parts]


def plot_confusion_matrix(y_true, y_pred, *, labels=None, path=None, normalize=None,
                          title=None, ax=None, cmap="Blues", include_values=None,
                          values_format=None, xticks_rotation="vertical"):
    """Confusion matrix of segment classes, over one or many scenes.

    Built on :class:`sklearn.metrics.ConfusionMatrixDisplay`; the per-scene
    label arrays that ``predict`` returns are flattened first, so every
    segment counts once.

    Parameters
    ----------
    y_true, y_pred : array-like or list of array-like
        True and predicted class of every segment: flat arrays, or one
        array per scene (as ``ParsimoniousMRFClassifier.predict`` returns;
        the scenes must match in number and lengths).
    labels : sequence, default=None
        Classes to show, in order (default: every class in ``y_true`` or
        ``y_pred``, sorted).  As in scikit-learn, segments whose true *or*
        predicted class is not among them are left out, also from the
        normalisation.
    path : str or Path, default=None
        Write a PNG there.
    normalize : {"true", "pred", "all"} or None, default=None
        Divide by the row sums (``"true"``: each row shows the recall of
        its class), the column sums (``"pred"``: precision) or the total.
    title : str, default=None
    ax : matplotlib Axes, default=None
        Draw there; a new figure is made if None.
    cmap : str or Colormap, default="Blues"
    include_values : bool, default=None
        Print the counts in the cells; default when at most 20 classes.
    values_format : str, default=None
        Format of the cell values; ``"d"`` for counts, ``".2f"`` when
        normalised.
    xticks_rotation : {"vertical", "horizontal"} or float, default="vertical"

    Returns
    -------
    matplotlib.figure.Figure
        The figure (its ``ConfusionMatrixDisplay`` is ``fig.confusion_display``).

    Raises
    ------
    ValueError
        If the labels do not line up (different numbers of segments, or of
        scenes), ``normalize`` is not one of the options, or ``labels``
        holds none of the classes present.

    See Also
    --------
    sklearn.metrics.ConfusionMatrixDisplay
    sklearn_scenecrf.metrics.labelling_scores : the paper's micro/macro figures.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.plotting import plot_confusion_matrix
    >>> y_true = [np.array(["wall", "floor", "wall"]), np.array(["table", "wall"])]
    >>> y_pred = [np.array(["wall", "wall", "wall"]), np.array(["table", "floor"])]
    >>> fig = plot_confusion_matrix(y_true, y_pred, normalize="true")
    >>> fig.confusion_display.confusion_matrix.round(2)
    array([[0.  , 0.  , 1.  ],
           [0.  , 1.  , 0.  ],
           [0.33, 0.  , 0.67]])
    """
    from sklearn.metrics import ConfusionMatrixDisplay, confusion_matrix

    if normalize not in (None, "true", "pred", "all"):
        raise ValueError(f"normalize must be None, 'true', 'pred' or 'all', got {normalize!r}")
    yt, nt = _flatten(y_true, "y_true")
    yp, npred = _flatten(y_pred, "y_pred")
    if nt is not None and npred is not None:
        if len(nt) != len(npred):
            raise ValueError(f"y_true has {len(nt)} scenes but y_pred has {len(npred)}")
        bad = [k for k, (a, b) in enumerate(zip(nt, npred)) if a != b]
        if bad:
            k = bad[0]
            raise ValueError(f"scene {k}: {nt[k]} true labels but {npred[k]} predicted")
    if len(yt) != len(yp):
        raise ValueError(f"y_true has {len(yt)} labels but y_pred has {len(yp)}")
    if (yt.dtype.kind in "OUS") != (yp.dtype.kind in "OUS") or yt.dtype.kind == "O":
        yt, yp = yt.astype(str), yp.astype(str)  # one label type, as sklearn needs
    if labels is None:
        labels = np.unique(np.concatenate([yt, yp]))
    else:
        labels = np.asarray(labels)
        if yt.dtype.kind in "US":
            labels = labels.astype(str)
        if not np.isin(labels, np.concatenate([yt, yp])).any():
            raise ValueError("labels holds none of the classes in y_true or y_pred")
    K = len(labels)
    cm = confusion_matrix(yt, yp, labels=labels, normalize=normalize)
    disp = ConfusionMatrixDisplay(cm, display_labels=[str(v) for v in labels])
    if ax is None:
        plt = _pyplot()
        size = max(5.0, 0.45 * K + 2.5)
        fig, ax = plt.subplots(figsize=(size + 1, size))
    else:
        fig = ax.figure
    if include_values is None:
        include_values = K <= 20
    if values_format is None:
        values_format = "d" if normalize is None else ".2f"
    disp.plot(ax=ax, cmap=cmap, include_values=include_values, values_format=values_format,
              xticks_rotation=xticks_rotation, colorbar=True)
    if include_values and K > 10:
        for t in disp.text_.ravel():
            t.set_fontsize(7)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    if title is not None:
        ax.set_title(title)
    fig.tight_layout()
    fig.confusion_display = disp
    if path is not None:
        _save(fig, path)
    return fig
