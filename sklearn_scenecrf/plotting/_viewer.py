"""An interactive viewer: a labelled cloud as one self-contained HTML page (plotly).

:func:`view_scene` draws a scan with one WebGL ``Scatter3d`` trace a class, so
the legend names the classes and a click on a class hides or shows it; with
ground truth, the truth and the prediction are two 3-D scenes side by side
whose cameras move together.  The page holds the plotly.js bundle itself
(``include_plotlyjs=True``): it opens offline, from a file, in any browser.
Colours follow :func:`~sklearn_scenecrf.plotting.class_palette`, the rule
of the labelled ``.ply`` and of the PNG pictures.
"""

import html
import numbers
import os
from pathlib import Path

import numpy as np

from ..utils._atomic import atomic_write_text
from ._plots import _keyed, _point_labels, _scene_palette, _subsample, _unlabelled

__all__ = ["view_scene"]

HTML_SUFFIXES = (".html", ".htm")

# keeps the two 3-D scenes' cameras together: a move of one is copied to the other
# (``{plot_id}`` is plotly's placeholder for the figure's div)
_LINK_CAMERAS = """
var gd = document.getElementById('{plot_id}');
var target = null, queued = null;  // the scene being moved by a copy; the next copy
function copyCamera(ev) {
  if (!ev) { return; }
  var from = ev['scene.camera'] ? 'scene' : (ev['scene2.camera'] ? 'scene2' : null);
  if (from === null || from === target) { return; }  // no camera, or our own copy's echo
  queued = {from: from, camera: ev[from + '.camera']};
  if (target === null) { flush(); }
}
function flush() {
  if (queued === null) { target = null; return; }
  var q = queued, update = {};
  queued = null;
  target = q.from === 'scene' ? 'scene2' : 'scene';
  update[target + '.camera'] = q.camera;
  Plotly.relayout(gd, update).then(flush, flush);
}
gd.on('plotly_relayouting', copyCamera);
gd.on('plotly_relayout', copyCamera);
"""


def _rgb(color):
    """A plotly colour string of RGB floats in [0, 1] (8 bits a channel)."""
    r, g, b = (int(round(255 * float(v))) for v in color)
    return f"rgb({r},{g},{b})"


def _check_path(path):
    """The page's path, refused before any work if it cannot be written as asked."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or path-like, got {type(path).__name__}")
    path = Path(path)
    if path.suffix.lower() not in HTML_SUFFIXES:
        raise ValueError(f"path {str(path)!r} must end in .html or .htm (the page is HTML)")
    if path.is_dir():
        raise ValueError(f"path {str(path)!r} is a directory; give a file name")
    folder = path.parent
    if not folder.exists():
        raise FileNotFoundError(2, f"cannot write {path}: directory {folder} does not exist",
                                str(folder))
    if not folder.is_dir():
        raise NotADirectoryError(20, f"cannot write {path}: {folder} is not a directory",
                                 str(folder))
    return path


def _check_number(name, value, low, integer):
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind):
        raise TypeError(f"{name} must be {'an integer' if integer else 'a number'}, got "
                        f"{type(value).__name__}")
    if not np.isfinite(value) or value < low:
        raise ValueError(f"{name} must be >= {low}, got {value!r}")
    return int(value) if integer else float(value)


def _check_random_state(random_state):
    if random_state is None or isinstance(random_state, np.random.Generator):
        return random_state
    if isinstance(random_state, bool) or not isinstance(random_state, numbers.Integral):
        raise TypeError(f"random_state must be an int, None or a numpy Generator, got "
                        f"{type(random_state).__name__}")
    if random_state < 0:
        raise ValueError(f"random_state must be >= 0, got {random_state}")
    return int(random_state)


def view_scene(scene, path=None, *, labels=None, true_labels=None, classes=None,
               max_points=200_000, point_size=2.0, title=None, random_state=0):
    """Write a labelled cloud as one interactive, self-contained HTML page.

    One WebGL ``Scatter3d`` trace a class: the legend names every class
    drawn, in colour order, and a click on one hides it (a double click
    shows it alone); the unlabelled points are a trace of their own.  With
    ``true_labels``, the page holds two 3-D scenes, ground truth beside the
    prediction, as :func:`plot_labelled_scene` draws them, whose cameras
    move together; a class's legend entry toggles it in both.  Axes have
    one scale (the room is not squashed).  Hovering a point shows its class,
    its segment (when ``scene.segments`` is set; -1: in no segment) and its
    coordinates.  The page embeds plotly.js, so it opens offline; a 20 000
    point scene makes a page of about 5 MB, most of it plotly.js.

    Colours are those of :func:`class_palette`, the rule of
    :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene`: a class has
    the same colour in the page, in the labelled ``.ply`` and in the PNG.

    Parameters
    ----------
    scene : Scene
        The scan.
    path : str or path-like, default=None
        Where to write the page (ending in ``.html`` or ``.htm``), atomically:
        an interrupted write leaves the old file as it was.  None: return the
        figure instead.
    labels : array-like of shape (n_points,), default=None
        Labels to colour the points by (e.g. a prediction, see
        :func:`point_labels`); ``scene.labels`` by default.  With neither,
        the points keep their own colours (``scene.colors``, else grey) in
        one trace.
    true_labels : array-like of shape (n_points,), default=None
        Ground truth, drawn in a second scene beside ``labels``.
    classes : sequence, default=None
        Class list in colour order (e.g. the model's ``classes_``); labels
        not in it follow, sorted.  Default: ``scene.metadata["classes"]`` for
        string labels (the class list of a labelled file read back), else
        integer label ``k`` gets colour ``k``.
    max_points : int, default=200000
        Points drawn at most (a random subset, the same in both scenes).
    point_size : float, default=2.0
        Marker size in pixels.
    title : str, default=None
        Title of the page; ``scene.name`` when None.
    random_state : int, numpy Generator or None, default=0
        Seed of the subset of points drawn.

    Returns
    -------
    pathlib.Path or plotly.graph_objects.Figure
        The path written, or the figure when ``path`` is None.

    Raises
    ------
    TypeError
        If ``scene`` is not a Scene, labels are not ints or strings, or an
        argument has the wrong type.
    ValueError
        If ``labels`` or ``true_labels`` do not have one label per point,
        ``true_labels`` are given with nothing to compare them with, the path
        does not end in ``.html``/``.htm`` or is a directory, or a number is
        out of range.
    FileNotFoundError
        If the directory of ``path`` does not exist.

    See Also
    --------
    plot_labelled_scene : the same as a PNG picture.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.plotting import view_scene
    >>> rng = np.random.default_rng(0)
    >>> scene = Scene(rng.random((300, 3)), labels=np.where(rng.random(300) < 0.5, "wall", "floor"))
    >>> fig = view_scene(scene, labels=np.full(300, "wall"), true_labels=scene.labels)
    >>> [(t.name, t.scene, len(t.x)) for t in fig.data]  # truth, then the prediction
    [('floor', 'scene', 153), ('wall', 'scene', 147), ('wall', 'scene2', 300)]

    Written to a page (``view_scene(scene, "scene.html", ...)``), it opens in a
    browser; ``scenecrf view labelled.ply`` writes one from the command line.
    """
    from ..pointcloud import Scene

    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if path is not None:
        path = _check_path(path)
    n = scene.n_points
    max_points = _check_number("max_points", max_points, 1, integer=True)
    point_size = _check_number("point_size", point_size, 0, integer=False)
    if point_size == 0:
        raise ValueError("point_size must be > 0, got 0")
    random_state = _check_random_state(random_state)
    if title is not None and not isinstance(title, str):
        raise TypeError(f"title must be a str or None, got {type(title).__name__}")
    labels = scene.labels if labels is None else _point_labels("labels", labels, n)
    if true_labels is not None:
        true_labels = _point_labels("true_labels", true_labels, n)
        if labels is None:
            raise ValueError("true_labels given, but there is nothing to compare them with: "
                             "pass labels (the scene has none)")
    panels = [] if labels is None else [("prediction" if true_labels is not None else
                                         "labels", labels)]
    if true_labels is not None:
        panels.insert(0, ("ground truth", true_labels))
    if title is None:
        title = scene.name

    import plotly.graph_objects as go

    idx = _subsample(n, max_points, random_state)
    P = scene.points[idx].astype(np.float32)  # 4 bytes a coordinate in the page
    segments = None if scene.segments is None else scene.segments[idx].astype(np.int32)
    hover = ("<b>%{fullData.name}</b>" + ("" if segments is None else
                                         "<br>segment %{customdata}")
             + "<br>x %{x:.3f}, y %{y:.3f}, z %{z:.3f}<extra>%s</extra>")
    marker = {"size": point_size, "opacity": 1.0}
    traces = []
    if not panels:  # no labels: the scan's own colours
        colors = scene.colors[idx] if scene.colors is not None else np.full((len(idx), 3), 0.6)
        rgb = [_rgb(c) for c in colors] if scene.colors is not None else _rgb(colors[0])
        traces.append(go.Scatter3d(
            x=P[:, 0], y=P[:, 1], z=P[:, 2], mode="markers", name="points", scene="scene",
            marker=dict(marker, color=rgb), customdata=segments,
            hovertemplate=hover.replace("%s", "points")))
    else:
        from ..pointcloud import UNLABELLED_COLOR

        palette = _keyed(_scene_palette(scene, [lab for _, lab in panels], classes))
        in_legend = set()
        for k, (panel, lab) in enumerate(panels):
            shown = lab[idx]
            keys = shown.astype(str)
            unlabelled = _unlabelled(shown)
            # (legend group, name, rows, colour): a class named "unlabelled" stays a class
            groups = [(f"class {c}", c, np.flatnonzero((keys == c) & ~unlabelled), rgb)
                      for c, rgb in palette.items()]
            groups.append(("unlabelled", "unlabelled", np.flatnonzero(unlabelled),
                           UNLABELLED_COLOR))
            for group, name, rows, rgb in groups:
                if not len(rows):
                    continue
                traces.append(go.Scatter3d(
                    x=P[rows, 0], y=P[rows, 1], z=P[rows, 2], mode="markers",
                    name=html.escape(name, quote=False),  # plotly renders names as HTML
                    legendgroup=group, showlegend=group not in in_legend,
                    scene="scene" if k == 0 else f"scene{k + 1}",
                    marker=dict(marker, color=_rgb(rgb)),
                    customdata=None if segments is None else segments[rows],
                    hovertemplate=hover.replace("%s", html.escape(panel))))
                in_legend.add(group)
    fig = go.Figure(traces)
    # one scale on x, y and z, the same in both scenes: the box of the whole scan
    lo, hi = scene.points.min(axis=0), scene.points.max(axis=0)
    span = np.maximum(hi - lo, 1e-3 * max(float((hi - lo).max()), 1e-3))
    mid = (lo + hi) / 2
    lo, hi = mid - span / 2, mid + span / 2
    axes = {f"{a}axis": {"title": {"text": f"{a} (m)"}, "range": [float(lo[i]), float(hi[i])]}
            for i, a in enumerate("xyz")}
    ratio = span / span.max()
    aspect = {"x": float(ratio[0]), "y": float(ratio[1]), "z": float(ratio[2])}
    camera = {"eye": {"x": -1.25, "y": -1.25, "z": 1.0}, "up": {"x": 0, "y": 0, "z": 1}}
    n_scenes = max(len(panels), 1)
    gap = 0.02
    width = (1 - gap * (n_scenes - 1)) / n_scenes
    layout = {"title": {"text": html.escape(title) if title else None},
              "legend": {"itemsizing": "constant", "title": {"text": "class (click: hide)"}},
              "margin": {"l": 0, "r": 0, "t": 60 if title or len(panels) > 1 else 20, "b": 0},
              "template": "plotly_white", "uirevision": "keep"}
    annotations = []
    for k in range(n_scenes):
        x0 = k * (width + gap)
        key = "scene" if k == 0 else f"scene{k + 1}"
        layout[key] = dict(axes, aspectmode="manual", aspectratio=aspect, camera=camera,
                           domain={"x": [x0, x0 + width], "y": [0, 1]})
        if len(panels) > 1:
            annotations.append({"text": f"<b>{panels[k][0]}</b>", "x": x0 + width / 2,
                                "y": 1.0, "xref": "paper", "yref": "paper",
                                "xanchor": "center", "yanchor": "bottom",
                                "showarrow": False})
    fig.update_layout(layout, annotations=annotations)
    fig.layout.meta = {"n_points": int(n), "n_drawn": int(len(idx)),
                       "panels": [p for p, _ in panels]}
    if path is None:
        return fig
    page = fig.to_html(include_plotlyjs=True, full_html=True,
                       post_script=_LINK_CAMERAS if len(panels) > 1 else None,
                       config={"displaylogo": False, "responsive": True},
                       default_height="100vh")
    head = "<style>body {margin: 0;}</style>"  # no scroll bars around the 100vh figure
    if title:
        head = f"<title>{html.escape(title)}</title>" + head
    page = page.replace("</head>", head + "</head>", 1)
    atomic_write_text(path, page)
    return path
