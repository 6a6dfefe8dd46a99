"""Pictures, headless (matplotlib Agg): labelled clouds, objects found, confusion matrices.

- :func:`class_palette`: the colour of every class, one rule for the labelled
  ``.ply`` (:func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`), the
  PNG pictures and the HTML viewer (:func:`~sklearn_scenecrf.plotting.view_scene`);
- :func:`plot_labelled_scene`: ground truth beside prediction, coloured by class;
- :func:`plot_objects`: the objects :func:`~sklearn_scenecrf.search.find_objects`
  located, boxed in the cloud;
- :func:`plot_confusion_matrix`: true against predicted segment classes over
  many scenes;
- :func:`point_labels` (from :mod:`sklearn_scenecrf.graphs`): per-segment labels spread
  to the points, for drawing
  or writing a labelled cloud.
"""

from pathlib import Path

import numpy as np

from ..utils._atomic import atomic_path

__all__ = ["class_palette", "plot_labelled_scene", "plot_objects",
           "plot_confusion_matrix"]


def _save(fig, path):
    """Write the figure to ``path`` atomically (the old picture stays if this fails)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")



def _pyplot():
    import matplotlib

    # no display needed; force=False keeps a backend the caller chose
    # (e.g. sphinx-gallery's or a notebook's)
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _point_labels(name, labels, n_points):
    """``labels`` as a 1-D array of ints or strings, one per point, or an error naming it."""
    try:
        arr = np.asarray(labels)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a 1-D array of ints or strings: {exc}") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of one label per point, got shape "
                         f"{arr.shape}")
    if n_points is not None and len(arr) != n_points:
        raise ValueError(f"{name} has {len(arr)} labels for {n_points} points")
    return _label_array(name, arr)


def _label_array(name, arr):
    if arr.dtype.kind == "O":
        arr = arr.astype(str)
    if arr.dtype.kind == "f":
        if not np.all(arr == np.round(arr)):  # NaN fails too
            raise ValueError(f"{name} must be ints or strings, got non-integral floats")
        arr = arr.astype(np.int64)
    if arr.dtype.kind not in "iuUS":
        raise TypeError(f"{name} must be ints or strings, got dtype {arr.dtype}")
    return arr


def class_palette(*labels, classes=None):
    """The colour of every class: one rule for the labelled PLY, the PNG and the HTML page.

    Class ``k`` of the class list gets colour ``k`` of
    :func:`~sklearn_scenecrf.pointcloud.class_colors`.  The class list is
    ``classes`` (e.g. a model's ``classes_``, or the ``classes`` given to
    :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`), followed by
    the labels not in it, sorted.  Without ``classes``, string labels are
    sorted, and integer label ``k >= 0`` gets colour ``k``.  This is the rule
    of :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`, so the
    pictures of :func:`plot_labelled_scene` and the pages of
    :func:`~sklearn_scenecrf.plotting.view_scene` colour a class as the
    labelled file does (they pass ``scene.metadata["classes"]``, the class
    list of a file read back, when no ``classes`` is given).  Unlabelled
    points (``""`` or -1) are not classes: they take
    :data:`~sklearn_scenecrf.pointcloud.UNLABELLED_COLOR`.

    Parameters
    ----------
    *labels : array-like of shape (n,)
        Label arrays (ints or strings) whose classes need a colour; None is
        skipped.
    classes : sequence, default=None
        The class list, in colour order.

    Returns
    -------
    palette : dict
        ``{class: (r, g, b)}`` (floats in [0, 1]) for every class of
        ``classes`` and every label seen, in colour order; string keys when
        the labels or classes are strings (integer labels are then written
        as strings), else int keys.

    Raises
    ------
    TypeError
        If a label array is not ints or strings, or ``classes`` is a string.
    ValueError
        If a label array is not 1-D, or ``classes`` names a class twice.

    Examples
    --------
    >>> from sklearn_scenecrf.plotting import class_palette
    >>> palette = class_palette(["floor", "wall", "", "chair"], classes=["wall", "floor"])
    >>> list(palette)
    ['wall', 'floor', 'chair']
    >>> [round(v, 3) for v in palette["floor"]]
    [1.0, 0.498, 0.055]
    >>> sorted(class_palette([3, -1, 1]))  # integer label k: colour k
    [1, 3]
    """
    from ..pointcloud import class_colors

    arrays = []
    for k, lab in enumerate(labels):
        if lab is None:
            continue
        arr = np.asarray(lab)
        if arr.ndim != 1:
            raise ValueError(f"labels[{k}] must be a 1-D label array, got shape {arr.shape}")
        arrays.append(_label_array(f"labels[{k}]", arr))
    if classes is not None:
        if isinstance(classes, (str, bytes)) or not hasattr(classes, "__iter__"):
            raise TypeError(f"classes must be a sequence of classes, got "
                            f"{type(classes).__name__}")
        classes = list(np.asarray(list(classes)).tolist())
        twice = sorted({str(c) for c in classes if classes.count(c) > 1})
        if twice:
            raise ValueError(f"classes names {twice[:5]} more than once")
    is_str = any(a.dtype.kind in "US" for a in arrays) or any(
        isinstance(c, str) for c in classes or ())
    if is_str:
        seen = set()
        for a in arrays:
            if a.dtype.kind in "iu":
                a = a[a >= 0]
            seen.update(np.unique(a.astype(str)).tolist())
        known = [str(c) for c in classes or ()]
    else:
        seen = set()
        for a in arrays:
            seen.update(int(v) for v in np.unique(a[a >= 0]))
        if classes is None:  # integer label k: colour k
            colours = class_colors(max(seen) + 1 if seen else 0)
            return {v: tuple(colours[v].tolist()) for v in sorted(seen)}
        known = [int(c) for c in classes]
    seen.discard("")
    order = [c for c in known if c != ""] + sorted(seen - set(known))
    return dict(zip(order, map(tuple, class_colors(len(order)).tolist())))


def _scene_palette(scene, arrays, classes):
    """class_palette of the label arrays drawn from ``scene``: ``classes`` or, for
    string labels, the class list of the file the scene was read from."""
    if classes is None and all(a.dtype.kind in "US" for a in arrays if a is not None):
        classes = scene.metadata.get("classes")
    return class_palette(*arrays, classes=classes)


def _keyed(palette):
    """The palette keyed by ``str(label)`` (label arrays drawn are compared as strings)."""
    return {str(k): v for k, v in palette.items()}


def _colours(labels, palette, default=None):
    """RGB of every label: one lookup per distinct label, not per point (labels not in
    the palette, the unlabelled ones, get ``default``: UNLABELLED_COLOR)."""
    if default is None:
        from ..pointcloud import UNLABELLED_COLOR

        default = UNLABELLED_COLOR
    values, inverse = np.unique(labels, return_inverse=True)
    table = np.array([palette.get(v, default) for v in values], dtype=float).reshape(-1, 3)
    return table[inverse.ravel()]


def _unlabelled(labels):
    """Mask of the unlabelled entries ("" or -1) of a label array."""
    return labels == "" if labels.dtype.kind in "US" else labels < 0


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

    Classes are coloured by :func:`class_palette`, the rule of
    :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`: give both the
    same ``classes`` (``scenecrf label`` gives the model's) and a class has
    one colour in the picture and in the labelled file.  The legend names the
    classes drawn, in colour order, and the unlabelled points (in
    :data:`~sklearn_scenecrf.pointcloud.UNLABELLED_COLOR`) if there are any.

    Parameters
    ----------
    scene : Scene
        With per-point ``labels`` (ground truth); without them only the
        prediction is drawn.
    predicted : array-like of shape (n_points,), default=None
        Per-point predicted labels (see :func:`point_labels`); one panel if None.
    path : str or Path, default=None
        Write a PNG there (atomically: an interrupted write leaves the old file).
    classes : sequence, default=None
        Class list in colour order (class ``k`` gets colour ``k``); labels not
        in it follow, sorted.  Default: ``scene.metadata["classes"]`` (the
        class list of a labelled file read back) for string labels, else
        integer label ``k`` gets colour ``k``, as in
        :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`.
    max_points : int, default=60000
        Points drawn per panel (a random subset, through ``random_state``).
    elev, azim : float, default=35, -60
        Viewing angles in degrees.
    random_state : int, default=0
        Seed of the subset of points drawn.

    Returns
    -------
    matplotlib.figure.Figure
        Its legend (``fig.legends[0]``) has one handle a class drawn.

    Raises
    ------
    ValueError
        If ``predicted`` does not have one label per point, or there is
        nothing to draw.

    See Also
    --------
    sklearn_scenecrf.plotting.view_scene : the same, as an interactive HTML page.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.plotting import plot_labelled_scene
    >>> rng = np.random.default_rng(0)
    >>> scene = Scene(rng.random((500, 3)), labels=np.where(rng.random(500) < 0.5, "wall", "floor"))
    >>> fig = plot_labelled_scene(scene, predicted=np.full(500, "wall"), classes=["wall", "floor"])
    >>> len(fig.axes), [t.get_text() for t in fig.legends[0].get_texts()]
    (2, ['wall', 'floor'])
    """
    plt = _pyplot()
    from matplotlib.patches import Patch

    from ..pointcloud import UNLABELLED_COLOR

    panels = [("ground truth", scene.labels)]
    if predicted is not None:
        panels.append(("prediction", _point_labels("predicted", predicted, scene.n_points)))
    if scene.labels is None:
        panels = panels[1:]
    if not panels:
        raise ValueError("nothing to draw: the scene has no labels and no prediction was given")
    palette = _scene_palette(scene, [lab for _, lab in panels], classes)
    colors = _keyed(palette)
    seen = set()
    for _, lab in panels:
        seen.update(np.unique(lab[~_unlabelled(lab)].astype(str)).tolist())
    idx = _subsample(scene.n_points, max_points, random_state)
    P = scene.points[idx]
    fig = plt.figure(figsize=(6 * len(panels) + 2, 6))
    for k, (title, lab) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        c = _colours(lab[idx].astype(str), colors) if len(idx) else None
        # no depth shading: it would fade the class colours, which must match the files'
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=c, s=0.5, linewidths=0, depthshade=False)
        ax.set_title(title)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        _equal_axes(ax, P)
    handles = [Patch(color=rgb, label=c) for c, rgb in colors.items() if c in seen]
    if any(_unlabelled(lab).any() for _, lab in panels):
        # points in no segment (or unlabelled) have a colour of their own: say so
        handles.append(Patch(color=UNLABELLED_COLOR, label="no segment / unlabelled"))
    fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
    fig.subplots_adjust(left=0, right=0.85, wspace=0)
    if path is not None:
        _save(fig, path)
    return fig


# the 12 edges of a box, as pairs of corner indices (corner bits: x, y, z)
_BOX_EDGES = [(a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit]


def plot_objects(scene, objects, *, path=None, labels=None, max_points=60000, elev=35,
                 azim=-60, title=None, random_state=0, classes=None):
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
        Per-point labels to colour the background by (e.g. the prediction),
        in the colours of :func:`class_palette`; grey if None.
    max_points : int, default=60000
        Background points drawn (a random subset, through ``random_state``).
    elev, azim : float, default=35, -60
        Viewing angles in degrees.
    title : str, default=None
    random_state : int, default=0
    classes : sequence, default=None
        Class list of the background colours, as in :func:`plot_labelled_scene`.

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
        labels = np.asarray(labels)
        if labels.ndim != 1 or len(labels) != scene.n_points:
            raise ValueError(f"labels has {len(labels)} entries for {scene.n_points} points")
        labels = _point_labels("labels", labels, scene.n_points)
        back = _colours(labels[idx].astype(str), _keyed(_scene_palette(scene, [labels],
                                                                        classes)))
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
