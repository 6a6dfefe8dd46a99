"""Per-point predictions of a fitted scene pipeline."""

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..graphs import SceneGraph, point_labels
from ..pointcloud import Scene, check_scenes

__all__ = ["predict_points"]


def predict_points(pipeline, X, *, unsegmented="nearest", missing=None):
    """Every point's predicted class, from a fitted pipeline of scenes to segment labels.

    The pipeline (e.g. :func:`make_scene_pipeline` fitted) segments each
    scene, builds its graph and labels the segments; every point then takes
    its segment's label.

    Parameters
    ----------
    pipeline : sklearn.pipeline.Pipeline
        Fitted, from scenes to one label array per scene (single-label).
    X : list of Scene
        The scans, segmented or not (as the pipeline's first steps expect).
    unsegmented : {"nearest", "mark"}, default="nearest"
        Points the segmenter put in no segment take the label of the nearest
        point that has one, or ``missing``.
    missing : str or int, default=None
        The label of points without one (``""`` for string classes, -1 for
        integer ones by default); segments the classifier left unlabelled
        give it too.

    Returns
    -------
    labels : list of ndarray of shape (n_points,)
        One per scene, in the scene's point order.

    Raises
    ------
    ValueError
        If the pipeline predicts attributes (multi-label) or gives no graphs.

    Examples
    --------
    >>> from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline, predict_points
    >>> scenes = make_indoor_scenes(3, n_views=3, image_size=(80, 60), random_state=0)
    >>> pipe = make_scene_pipeline(mrf__potentials="node_only").fit(scenes[:2])
    >>> (labels,) = predict_points(pipe, scenes[2:])
    >>> labels.shape == (scenes[2].n_points,) and "" not in set(labels)
    True
    """
    if not hasattr(pipeline, "steps"):
        raise TypeError(f"pipeline must be a fitted sklearn Pipeline, got "
                        f"{type(pipeline).__name__}")
    check_is_fitted(pipeline)
    final = pipeline.steps[-1][1]
    if getattr(final, "multilabel", False):
        raise ValueError("the pipeline predicts attributes (multilabel=True): spread them "
                         "to points with graphs.point_labels per attribute column")
    scenes = check_scenes(X)
    Xt, segmented = scenes, None
    for _, step in pipeline.steps[:-1]:
        if step is None or step == "passthrough":
            continue
        Xt = step.transform(Xt)
        if Xt and isinstance(Xt[0], Scene):
            segmented = Xt
    if segmented is None:
        segmented = scenes
    if not Xt or not isinstance(Xt[0], SceneGraph):
        raise ValueError("the pipeline's transformers give no scene graphs")
    pred = final.predict(Xt)
    out = []
    for s, g, p in zip(segmented, Xt, pred):
        p = np.asarray(p)
        miss = missing if missing is not None else ("" if p.dtype.kind in "OUS" else -1)
        unl = "unlabelled" if p.dtype.kind in "OUS" else -1  # what the classifier leaves
        p = np.where(p == unl, miss, p) if miss != unl else p
        out.append(point_labels(s, g, p, missing=miss, unsegmented=unsegmented))
    return out
