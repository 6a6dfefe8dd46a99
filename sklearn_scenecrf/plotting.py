"""Pictures of labelled clouds: ground truth beside prediction, headless (matplotlib Agg)."""

import numpy as np

__all__ = ["point_labels", "plot_labelled_scene"]


def point_labels(scene, graph, segment_labels, missing=""):
    """Spread per-segment labels (aligned with ``graph.segment_ids``) to the points.

    Points in no segment, or in a segment the graph does not have, get ``missing``.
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
    from .io import class_colors

    return dict(zip(classes, class_colors(len(classes))))


def plot_labelled_scene(scene, predicted=None, *, path=None, classes=None, max_points=60000,
                        elev=35, azim=-60, random_state=0):
    """Render a labelled cloud: ground truth beside prediction, with a class legend.

    Parameters
    ----------
    scene : Scene
        With per-point ``labels`` (ground truth).
    predicted : array-like of shape (n_points,), default=None
        Per-point predicted labels (see :func:`point_labels`); one panel if None.
    path : str or Path, default=None
        Write a PNG there.
    classes : sequence, default=None
        Class order of the legend and colours (default: sorted labels seen).
    max_points : int, default=60000
        Points drawn per panel (a random subset, through ``random_state``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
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
    seen = sorted({str(v) for _, lab in panels for v in np.unique(lab.astype(str)) if v not in ("", "-1")})
    classes = [str(c) for c in classes] if classes is not None else seen
    colors = _palette(classes)
    rng = np.random.default_rng(random_state)
    idx = np.arange(scene.n_points)
    if len(idx) > max_points:
        idx = np.sort(rng.choice(idx, max_points, replace=False))
    P = scene.points[idx]
    fig = plt.figure(figsize=(6 * len(panels) + 2, 6))
    for k, (title, lab) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        lab = lab[idx].astype(str)
        c = np.array([colors.get(v, (0.75, 0.75, 0.75)) for v in lab]) if len(lab) else None
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=c, s=0.5, linewidths=0)
        ax.set_title(title)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        span = np.ptp(P, axis=0).max() / 2
        mid = (P.max(axis=0) + P.min(axis=0)) / 2
        for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
            setter(m - span, m + span)
    handles = [Patch(color=colors[c], label=c) for c in classes if c in seen]
    fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
    fig.subplots_adjust(left=0, right=0.85, wspace=0)
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
