"""Find objects in a scan: predicted segments grouped into objects by their parts.

A robot asked to fetch "the keyboard" or to sit on "a chair" needs object
locations, not segment labels.  :func:`find_objects` runs a fitted pipeline
(scene -> segment labels) on a scan, joins the segments whose predicted
classes are parts of one object (the paper's object-part map, e.g. table top,
legs and drawers) and that touch in space, and returns every object holding
the class asked for, with its centroid, bounding box and a confidence score.

:func:`predict_segments` is the step underneath: per-segment labels and
confidences for one scan, from which several classes can then be searched
without running the pipeline again.
"""

from dataclasses import dataclass, field
from numbers import Real

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from sklearn.utils.validation import check_is_fitted

from ..crf import single_change_scores
from ..features import close_segment_pairs
from ..graphs import SceneGraph, point_labels
from ..metrics import UNLABELLED
from ..pointcloud import Scene

__all__ = ["find_objects", "predict_segments", "local_margins", "LocatedObject",
           "SegmentPrediction"]


# -- confidences ------------------------------------------------------------------
def local_margins(energy, labels):
    """How much worse the best single change of each segment's label would be.

    For a labelling ``y`` of a scene, the margin of segment ``i`` is the
    score of ``y`` minus the best score over labellings that differ from
    ``y`` at segment ``i`` alone (its neighbours keep their labels)::

        s_i(k) = U[i, k] + sum_{(i, j)} P[., k, y_j] + sum_{(j, i)} P[., y_j, k]
        margin_i = s_i(y_i) - max_{k != y_i} s_i(k)

    It is the structural SVM's own confidence: the learned score gap between
    the chosen class and the runner-up given the segment's context.  At a
    labelling that exact inference (``"mip"``) or expansion moves
    (``"qpbo_complete"``) leave unchanged it is >= 0; it is in units of the
    model's score, so it compares segments and objects labelled by one
    model, not across models.

    Parameters
    ----------
    energy : Energy
        The scene's scores (e.g. from
        :meth:`ParsimoniousMRFClassifier.energies`).
    labels : array-like of shape (n_nodes,), int
        Class index of every segment, -1 for unlabelled.

    Returns
    -------
    margins : ndarray of shape (n_nodes,)
        NaN for unlabelled segments.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.search import local_margins
    >>> e = Energy(np.array([[1.0, 0.0], [0.0, 0.5]]), [[0, 1]],
    ...            np.array([[[0.0, 2.0], [0.0, 0.0]]]))
    >>> local_margins(e, [0, 1]).tolist()
    [3.0, 2.5]
    """
    y = np.asarray(labels)
    if y.ndim != 1:
        raise ValueError(f"labels has shape {y.shape}, expected ({energy.n_nodes},)")
    D = single_change_scores(energy, y)  # checks the labels; D[i, y_i] = 0
    out = np.full(len(y), np.nan)
    lab = np.flatnonzero(y >= 0)
    D[lab, y[lab]] = -np.inf
    out[lab] = -D[lab].max(axis=1)
    return out


# -- per-segment prediction -------------------------------------------------------
@dataclass(eq=False)
class SegmentPrediction:
    """Labels and confidences of the segments of one scan (see :func:`predict_segments`).

    Attributes
    ----------
    scene : Scene
        The scan as segmented by the pipeline (``segments`` set; points in
        the input's order).
    graph : SceneGraph
        The scan's graph as the classifier saw it; its ``segment_ids`` and
        ``metadata`` (segment points, centroids) locate the segments.
    labels : ndarray of shape (n_segments,)
        Predicted class of every segment, in graph order.
    scores : ndarray of shape (n_segments,)
        Confidence of every segment (:func:`local_margins`); NaN where the
        model gives none.
    classes : ndarray of shape (n_classes,)
        The classifier's classes.
    object_parts : list of list
        The classifier's object-part map (empty if it has none).

    Examples
    --------
    :func:`predict_segments` makes one; every label array is in graph order:

    >>> from sklearn_scenecrf.search import SegmentPrediction
    >>> sorted(f for f in SegmentPrediction.__dataclass_fields__)
    ['classes', 'graph', 'labels', 'object_parts', 'scene', 'scores']
    """

    scene: Scene
    graph: SceneGraph
    labels: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    object_parts: list = field(default_factory=list)

    @property
    def segment_ids(self):
        """Id of every segment in ``scene.segments``, in graph order."""
        return np.asarray(self.graph.segment_ids)

    @property
    def n_points(self):
        """Points of every segment."""
        return np.diff(self.graph.metadata["offsets"])

    @property
    def centroids(self):
        """Centroid of every segment, shape (n_segments, 3)."""
        return np.asarray(self.graph.metadata["centroids"])

    @property
    def unlabelled(self):
        """The label of segments the inference left without a class."""
        return UNLABELLED["str"] if self.classes.dtype.kind in "US" else UNLABELLED["int"]

    def point_labels(self, missing=None, unsegmented="mark"):
        """Per-point labels: the segment's label, ``missing`` for points in no segment.

        Points of unlabelled segments get ``missing`` too; by default ``""``
        for string classes, -1 for integer ones (what
        :func:`~sklearn_scenecrf.pointcloud.write_labelled_scene` takes as unlabelled).
        With ``unsegmented="nearest"`` points in no segment take the label of
        the nearest point that has one (:func:`~sklearn_scenecrf.graphs.point_labels`).
        """
        is_str = self.classes.dtype.kind in "US"
        if missing is None:
            missing = "" if is_str else -1
        lab = np.asarray(self.labels)
        lab = np.where(lab == self.unlabelled, missing, lab)
        out = point_labels(self.scene, self.graph, lab, missing=missing,
                           unsegmented=unsegmented)
        return out.astype(str) if is_str else out.astype(np.int64)


def _check_pipeline(model):
    if not hasattr(model, "steps") or not hasattr(model, "predict"):
        raise TypeError("model must be a fitted sklearn Pipeline from scenes to segment labels "
                        "(segment, nodes, edges, bins, mrf), got "
                        f"{type(model).__name__}")
    check_is_fitted(model)
    final = model.steps[-1][1]
    if not hasattr(final, "classes_"):
        raise TypeError(f"the pipeline's last step ({type(final).__name__}) is not a fitted "
                        "classifier with classes_")
    if getattr(final, "multilabel", False):
        raise TypeError("the classifier predicts attributes (multilabel=True), not classes")
    return final


def predict_segments(model, scene):
    """Label the segments of one scan and give each label a confidence.

    Runs the pipeline's transformers one by one (so that the segmented scene
    is kept for locating the segments), then the classifier.

    Parameters
    ----------
    model : sklearn.pipeline.Pipeline
        Fitted, from a list of :class:`~sklearn_scenecrf.Scene` to one label
        array per scene, such as
        :func:`~sklearn_scenecrf.make_scene_pipeline` builds (its steps
        ``"segment"``, ``"nodes"``, ``"edges"``, ``"bins"``, ``"mrf"``).
    scene : Scene
        One scan (its own ``segments``, if any, are replaced by the
        pipeline's segmentation).

    Returns
    -------
    SegmentPrediction
        With ``scores`` from :func:`local_margins` when the classifier has
        an ``energies`` method (as :class:`ParsimoniousMRFClassifier` has),
        else NaN.

    Examples
    --------
    >>> from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline
    >>> from sklearn_scenecrf.search import predict_segments
    >>> scenes = make_indoor_scenes(3, n_views=3, image_size=(80, 60), random_state=0)
    >>> model = make_scene_pipeline(
    ...     edges__context_range=0.3, mrf__train_inference="qpbo_complete",
    ...     mrf__inference="qpbo_complete", mrf__tol=0.1).fit(scenes[:2])
    >>> pred = predict_segments(model, scenes[2])
    >>> len(pred.labels) == len(pred.scores) == len(pred.segment_ids)
    True
    """
    final = _check_pipeline(model)
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    Xt, segmented = [scene], None
    for _, step in model.steps[:-1]:
        if step is None or (isinstance(step, str) and step == "passthrough"):
            continue
        Xt = step.transform(Xt)
        if isinstance(Xt[0], Scene):
            segmented = Xt[0]
    graph = Xt[0]
    if not isinstance(graph, SceneGraph):
        raise TypeError(f"the pipeline's transformers give a {type(graph).__name__}, "
                        "not a SceneGraph")
    if segmented is None or segmented.segments is None:
        raise TypeError("the pipeline has no step that segments the scene")
    if graph.segment_ids is None or not {"offsets", "centroids"} <= set(graph.metadata):
        raise ValueError("the pipeline's graphs lack segment ids or geometry; build them "
                         "with NodeFeaturizer")
    labels = np.asarray(final.predict([graph])[0])
    classes = np.asarray(final.classes_)
    scores = np.full(len(labels), np.nan)
    if hasattr(final, "energies"):
        idx = np.clip(np.searchsorted(classes, labels), 0, len(classes) - 1)
        idx = np.where(classes[idx] == labels, idx, -1)  # "unlabelled" -> -1
        scores = local_margins(final.energies([graph])[0], idx)
    parts = getattr(final, "object_parts", None) or []
    return SegmentPrediction(segmented, graph, labels, scores, classes,
                             [list(p) for p in parts])


# -- objects ----------------------------------------------------------------------
@dataclass(eq=False)
class LocatedObject:
    """One object found in a scan by :func:`find_objects`.

    Attributes
    ----------
    label : str or int
        The class searched for.
    parts : tuple
        Predicted classes of the object's segments, sorted.
    segment_ids : ndarray of int
        Its segments (values of the segmented scene's ``segments``).
    centroid : ndarray of shape (3,)
        Mean of its points.
    bbox_min, bbox_max : ndarray of shape (3,)
        Axis-aligned bounding box of its points.
    n_points : int
    score : float
        Point-weighted mean confidence of its segments
        (:func:`local_margins`; NaN if the model gives none).
    point_indices : ndarray of int
        Its points, as indices into the scan.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.search import LocatedObject
    >>> chair = LocatedObject("chairBase", ("chairBack", "chairBase"), np.array([3, 7]),
    ...                       np.array([1.0, 2.0, 0.4]), np.array([0.7, 1.7, 0.0]),
    ...                       np.array([1.3, 2.3, 0.9]), 5400, 0.8, np.arange(5400))
    >>> chair.extent.round(2).tolist()
    [0.6, 0.6, 0.9]
    >>> chair.to_dict()["n_points"]
    5400
    """

    label: object
    parts: tuple
    segment_ids: np.ndarray
    centroid: np.ndarray
    bbox_min: np.ndarray
    bbox_max: np.ndarray
    n_points: int
    score: float
    point_indices: np.ndarray = field(repr=False)

    @property
    def extent(self):
        """Size of the bounding box along x, y and z."""
        return self.bbox_max - self.bbox_min

    def to_dict(self):
        """JSON-ready fields (no point indices; NaN score as None)."""
        def py(v):
            return v.item() if isinstance(v, np.generic) else v

        def xyz(v):  # 10 micrometres: far below any scanner's noise
            return np.round(v, 5).tolist()

        return {"label": py(self.label), "parts": [py(p) for p in self.parts],
                "segment_ids": [int(s) for s in self.segment_ids],
                "centroid": xyz(self.centroid), "extent": xyz(self.extent),
                "bbox_min": xyz(self.bbox_min), "bbox_max": xyz(self.bbox_max),
                "n_points": int(self.n_points),
                "score": None if not np.isfinite(self.score) else float(self.score)}


def _match_label(label, classes):
    """``label`` as the classifier spells it; ints may be given as strings."""
    names = [str(c) for c in classes]
    if str(label) not in names:
        raise ValueError(f"unknown class {label!r}; the model knows {len(names)} classes: "
                         f"{', '.join(names)}")
    found = classes[names.index(str(label))]
    return found.item() if isinstance(found, np.generic) else found  # a plain str or int


def _object_group(label, object_parts, classes):
    if not isinstance(object_parts, (list, tuple)) or not all(
            isinstance(p, (list, tuple)) for p in object_parts):
        raise TypeError("object_parts must be a list of lists of class names, e.g. "
                        "[['tableTop', 'tableLeg'], ...]")
    names = {str(c): c for c in classes}
    group = {label}
    for obj in object_parts:
        if str(label) in {str(p) for p in obj}:
            group.update(names[str(p)] for p in obj if str(p) in names)
    return group


def find_objects(model, scene, label, *, object_parts=None, max_gap=0.1,
                 whole_object=True):
    """Locate every object of a scan that has a part of class ``label``.

    The pipeline labels the scan's segments (:func:`predict_segments`).  The
    segments predicted as ``label`` or as another part of the same object
    (``object_parts``: e.g. ``tableLeg`` belongs with ``tableTop`` and
    ``tableDrawer``) are joined when their closest points are less than
    ``max_gap`` apart, and joined again through chains of such segments;
    every group that holds a segment predicted as ``label`` is one object.
    A class in no object of the map forms objects of its own segments.

    Parameters
    ----------
    model : sklearn.pipeline.Pipeline or None
        A fitted pipeline from scenes to segment labels (see
        :func:`predict_segments`); None only when ``scene`` is already a
        :class:`SegmentPrediction`.
    scene : Scene or SegmentPrediction
        The scan, or its prediction from :func:`predict_segments` (to
        search several classes while running the pipeline once).
    label : str or int
        The class searched for; one of the classifier's ``classes_`` (an
        integer class may be given as its string).
    object_parts : list of list, default=None
        Object-part map, one list of part classes per object; default the
        classifier's own ``object_parts`` (empty if it has none).
    max_gap : float, default=0.1
        Metres between the closest points of two segments of one object.
        Parts of one object touch, so a few centimetres suffice when the
        scan is dense; the default also bridges parts whose connecting
        segment (a chair's back posts) was missed, at the risk of merging
        two objects that stand closer than this.
    whole_object : bool, default=True
        Report the whole object (all its parts); False: only its segments
        predicted as ``label`` (a table's legs, grouped per table).

    Returns
    -------
    objects : list of LocatedObject
        Sorted by decreasing ``score`` (NaN last), then by size; empty if
        no segment is predicted as ``label``.

        ``score`` is the point-weighted mean over the object's segments of
        the classifier's confidence :func:`local_margins`: how much the
        learned score of the scan would drop if the segment alone took its
        next-best class, its neighbours kept.  It ranks the objects one
        model finds; it is not a probability.  NaN when the classifier has
        no ``energies`` method.

    Raises
    ------
    ValueError
        If ``label`` is not a class of the model (the message lists the
        classes) or ``max_gap`` is not a positive number.
    TypeError
        If ``model`` is not a fitted pipeline, ``scene`` not a Scene, or
        ``object_parts`` not a list of lists.

    See Also
    --------
    predict_segments : the per-segment labels and confidences.
    sklearn_scenecrf.plotting.plot_objects : draw the objects found.

    Examples
    --------
    >>> from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline
    >>> from sklearn_scenecrf.search import find_objects
    >>> from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS
    >>> scenes = make_indoor_scenes(3, n_views=3, image_size=(80, 60), random_state=0)
    >>> model = make_scene_pipeline(
    ...     edges__context_range=0.3, mrf__object_parts=OFFICE_OBJECT_PARTS,
    ...     mrf__train_inference="qpbo_complete", mrf__inference="qpbo_complete",
    ...     mrf__tol=0.1).fit(scenes[:2])
    >>> floors = find_objects(model, scenes[2], "floor")
    >>> [(o.label, o.n_points > 0) for o in floors[:1]]
    [('floor', True)]
    >>> try:
    ...     find_objects(model, scenes[2], "sofa")
    ... except ValueError as exc:
    ...     print(str(exc)[:21])
    unknown class 'sofa';
    """
    if isinstance(scene, SegmentPrediction):
        pred = scene
    else:
        if model is None:
            raise TypeError("model is None: pass a fitted pipeline, or a SegmentPrediction "
                            "as scene")
        _check_pipeline(model)
        # check the class before the (slow) pipeline runs
        _match_label(label, np.asarray(model.steps[-1][1].classes_))
        pred = predict_segments(model, scene)
    if isinstance(max_gap, bool) or not isinstance(max_gap, Real) or not max_gap > 0:
        raise ValueError(f"max_gap must be a positive number of metres, got {max_gap!r}")
    label = _match_label(label, pred.classes)
    group = _object_group(label, pred.object_parts if object_parts is None else object_parts,
                          pred.classes)
    labels = np.asarray(pred.labels)
    cand = np.flatnonzero(np.isin(labels, list(group)))
    if not np.any(labels[cand] == label):
        return []
    comp = _components(pred.graph.metadata, cand, float(max_gap))
    keep = labels[cand] == label if not whole_object else np.ones(len(cand), bool)
    hit = np.unique(comp[labels[cand] == label])  # objects holding the class asked for

    scene_ = pred.scene
    ids = pred.segment_ids
    # graph position of every point's segment (-1: none), then its object
    order = np.argsort(ids)
    pos = np.clip(np.searchsorted(ids[order], scene_.segments), 0, len(ids) - 1)
    node = np.where((scene_.segments >= 0) & (ids[order][pos] == scene_.segments),
                    order[pos], -1)
    obj_of_node = np.full(len(ids) + 1, -1)  # the extra slot takes node -1
    sel = keep & np.isin(comp, hit)
    obj_of_node[cand[sel]] = comp[sel]
    obj_of_point = obj_of_node[node]
    n_seg = pred.n_points
    scores = np.asarray(pred.scores, dtype=float)
    out = []
    for c in hit:
        members = cand[sel & (comp == c)]
        pts = np.flatnonzero(obj_of_point == c)
        P = scene_.points[pts]
        w = n_seg[members].astype(float)
        s = scores[members]
        fin = np.isfinite(s)
        score = float(np.sum(w[fin] * s[fin]) / np.sum(w[fin])) if fin.any() else np.nan
        out.append(LocatedObject(
            label=label, parts=tuple(sorted(set(labels[members].tolist()), key=str)),
            segment_ids=ids[members], centroid=P.mean(axis=0), bbox_min=P.min(axis=0),
            bbox_max=P.max(axis=0), n_points=len(pts), score=score, point_indices=pts))
    out.sort(key=lambda o: (-o.score if np.isfinite(o.score) else np.inf, -o.n_points))
    return out


def _components(geometry, nodes, max_gap):
    """Object index of every node in ``nodes``: chains of closest-point gaps < max_gap."""
    m = len(nodes)
    pairs, _ = close_segment_pairs(geometry["points"], geometry["offsets"], max_gap, nodes)
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return connected_components(adj, directed=False)[1]
