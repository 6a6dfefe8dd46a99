"""Segment features N1-N9 and context edges E1-E8 of the paper's Table 2.

:class:`NodeFeaturizer` turns a segmented :class:`~sklearn_scenecrf.Scene`
into a :class:`~sklearn_scenecrf.SceneGraph` without edges; it keeps the
segments' geometry in the graph's ``metadata`` so that
:class:`EdgeGraphBuilder` can then join segments whose closest points are
within ``context_range`` and compute the edge features.
"""

import logging
import time
from numbers import Integral, Real

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from ..graphs import SceneGraph, check_graphs
from ..pointcloud import check_scenes, segment_labels
from ..utils._checks import N_JOBS
from ..utils._numba import kernel
from ..utils._progress import VerboseDefaultMixin, log, map_items, progress
from ..utils._tags import scene_tags
from ..utils._voxels import voxel_keys
from ._hog import N_HOG, felzenszwalb_hog

__all__ = ["NodeFeaturizer", "EdgeGraphBuilder", "NODE_FEATURE_NAMES", "EDGE_FEATURE_NAMES",
           "close_segment_pairs", "segment_attributes"]

_H_BINS, _S_BINS, _V_BINS = 6, 4, 4
#: Names of the 56 node features, in column order (``get_feature_names_out``).
NODE_FEATURE_NAMES = tuple(
    [f"h_hist{i}" for i in range(_H_BINS)] + [f"s_hist{i}" for i in range(_S_BINS)]
    + [f"v_hist{i}" for i in range(_V_BINS)] + ["h_mean", "s_mean", "v_mean"]
    + [f"hog{i}" for i in range(N_HOG)]
    + ["linearness", "planarness", "scatter", "normal_z", "centroid_z",
       "vertical_extent", "horizontal_extent", "boundary_distance"])
#: Names of the edge features of each type, in column order.
EDGE_FEATURE_NAMES = {
    "associative": ("h_diff", "s_diff", "v_diff", "coplanarity", "convexity"),
    "non_associative": ("horizontal_distance", "vertical_displacement", "normal_dot",
                        "vertical_angle_diff", "closest_distance", "behind"),
}
# a viewpoint for orienting normals of scans without cameras: above the middle
_DEFAULT_VIEW_HEIGHT = 1.5
_PARALLEL_COS = np.cos(np.deg2rad(10.0))
_COPLANAR_SCALE = 0.05  # m: plane offset at which coplanarity falls to 1/e
#: Every how many points of a segment are searched first (see _closest_distances).
_PROBE_STEP = 32
_MAX_BOX_PAIRS = 1 << 22  # candidate segment pairs tested at once

_logger = logging.getLogger(__name__)


def _rgb_to_hsv(colors):
    """OpenCV's ``cvtColor(float32 RGB, COLOR_RGB2HSV)`` in numpy: H in [0, 360], S, V.

    The same float32 arithmetic as OpenCV's vectorised kernel (``V = max``,
    ``S = (V - min) / (|V| + eps)``, ``H = (n * 60 / (V - min + eps)) + 0, 120
    or 240`` as one fused multiply-add, then ``+ 360`` where negative; eps is
    float32's), so the result is OpenCV's to the bit where its build fuses the
    multiply-add (x86-64 AVX2 wheels) and within one float32 ulp of H (3.1e-5
    degrees) where it does not.  The fused multiply-add is taken in float64:
    the product of two float32 numbers is exact there, and the sum rounds once
    before it is rounded to float32.
    """
    rgb = np.asarray(colors, dtype=np.float32).reshape(-1, 3)
    compiled = _hsv_kernel()
    if compiled is not None and np.isfinite(rgb).all():
        out = np.empty_like(rgb)
        compiled(np.ascontiguousarray(rgb), out)
        return out
    r, g, b = rgb.T
    v = rgb.max(axis=1)
    diff = v - rgb.min(axis=1)
    eps = np.finfo(np.float32).eps
    s = diff / (np.abs(v) + eps)
    k = np.float32(60.0) / (diff + eps)
    r_max, g_max = v == r, (v == g) & (v != r)
    n = np.where(r_max, g - b, np.where(g_max, b - r, r - g))
    offset = np.where(r_max, 0.0, np.where(g_max, 120.0, 240.0))
    h = (n.astype(np.float64) * k + offset).astype(np.float32)
    h = np.where(h < 0, h + np.float32(360.0), h)
    return np.stack([h, s, v], axis=1)


def _hsv_kernel():
    """:func:`_rgb_to_hsv` compiled (the same float32 steps, one pass), or None."""
    return kernel(_rgb_to_hsv_rows)


def _rgb_to_hsv_rows(rgb, out):
    eps = np.float32(np.finfo(np.float32).eps)
    for i in range(rgb.shape[0]):
        r, g, b = rgb[i, 0], rgb[i, 1], rgb[i, 2]
        v = max(r, max(g, b))
        diff = v - min(r, min(g, b))
        k = np.float32(60.0) / (diff + eps)
        if v == r:
            n, offset = g - b, 0.0
        elif v == g:
            n, offset = b - r, 120.0
        else:
            n, offset = r - g, 240.0
        h = np.float32(np.float64(n) * np.float64(k) + offset)
        out[i, 0] = h + np.float32(360.0) if h < 0 else h
        out[i, 1] = diff / (abs(v) + eps)
        out[i, 2] = v


def _hsv(colors):
    hsv = _rgb_to_hsv(colors).astype(float)
    hsv[:, 0] /= 360.0
    return np.clip(hsv, 0.0, 1.0)


def _per_segment_hist(inv, values, n_bins, n_seg):
    b = np.minimum((values * n_bins).astype(int), n_bins - 1)
    counts = np.bincount(inv * n_bins + b, minlength=n_seg * n_bins).reshape(n_seg, n_bins)
    return counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)


def _segment_hog(scene, inv, valid, n_seg, cell_size):
    out = np.zeros((n_seg, N_HOG))
    if scene.images is None or scene.pixels is None or scene.camera_index is None:
        return out
    V, H, W = scene.images.shape[:3]
    cs = cell_size if cell_size != "auto" else max(4, int(round(8 * W / 640)))
    hogs = np.stack([felzenszwalb_hog(img, cs) for img in scene.images])  # (V, ch, cw, 31)
    ch, cw = hogs.shape[1:3]
    cam = scene.camera_index[valid]
    uv = scene.pixels[valid]
    ok = cam >= 0
    cy = np.clip(uv[:, 1] // cs, 0, ch - 1)
    cx = np.clip(uv[:, 0] // cs, 0, cw - 1)
    cell = (cam * ch + cy) * cw + cx
    # every image block a segment spans counts once, however many points hit it
    code = inv[ok].astype(np.int64) * (V * ch * cw) + cell[ok]
    if n_seg * V * ch * cw <= 4 * len(code) + 1024:  # a dense table is cheaper than a sort
        hit = np.zeros(n_seg * V * ch * cw, bool)
        hit[code] = True
        code = np.flatnonzero(hit)
    else:
        code = np.unique(code)
    seg = code // (V * ch * cw)
    vec = hogs.reshape(-1, N_HOG)[code % (V * ch * cw)]
    np.add.at(out, seg, vec)
    n = np.bincount(seg, minlength=n_seg)
    return out / np.maximum(n, 1)[:, None]


def _boundary_distance(points_xy, centroids_xy):
    """Horizontal distance of each centroid from the scene's convex outline."""
    try:
        hull = ConvexHull(points_xy)
    except (QhullError, ValueError):
        return np.zeros(len(centroids_xy))
    a = points_xy[hull.vertices]
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("sed,ed->se", centroids_xy[:, None] - a[None], ab)
                / np.maximum(np.einsum("ed,ed->e", ab, ab), 1e-12), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(centroids_xy[:, None] - closest, axis=2), axis=1)


def segment_attributes(scene, segment_ids):
    """0/1 attributes of segments: those held by at least half of a segment's points.

    Parameters
    ----------
    scene : Scene
        With ``segments`` and ``attributes``.
    segment_ids : array-like of int
        The segments, in the order of the rows returned.

    Returns
    -------
    attributes : ndarray of shape (n_segments, n_attributes), int8

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.features import segment_attributes
    >>> s = Scene(np.zeros((4, 3)), segments=[0, 0, 0, 1],
    ...           attributes=[[1, 0], [1, 1], [0, 0], [0, 1]], attribute_names=["a", "b"])
    >>> segment_attributes(s, [0, 1]).tolist()
    [[1, 0], [0, 1]]
    """
    ids = np.asarray(segment_ids, dtype=np.intp)
    row_of = np.full(max(int(scene.segments.max()), int(ids.max(initial=0))) + 1, -1)
    row_of[ids] = np.arange(len(ids))  # segment ids are small ints
    row = np.where(scene.segments >= 0, row_of[np.maximum(scene.segments, 0)], -1)
    hit = row >= 0
    total = np.zeros((len(ids), scene.attributes.shape[1]))
    np.add.at(total, row[hit], scene.attributes[hit])
    count = np.bincount(row[hit], minlength=len(ids))[:, None]
    return ((count > 0) & (2 * total >= count)).astype(np.int8)


def scene_node_features(scene, hog_cell_size="auto"):
    """Node features, labels and geometry of one segmented scene (see NodeFeaturizer)."""
    if scene.segments is None:
        raise ValueError(f"scene {scene.name!r} has no segments; run SceneSegmenter first")
    valid = scene.segments >= 0
    if not valid.any():
        raise ValueError(f"scene {scene.name!r}: no point belongs to a segment")
    seg = scene.segments[valid]
    present = np.bincount(seg) > 0  # ids are small ints: no sort needed
    ids = np.flatnonzero(present)
    inv = (np.cumsum(present) - 1)[seg]
    S = len(ids)
    P = scene.points[valid]
    n = np.bincount(inv, minlength=S).astype(float)

    hsv = _hsv(scene.colors_or_default[valid])
    feats = [_per_segment_hist(inv, hsv[:, 0], _H_BINS, S),
             _per_segment_hist(inv, hsv[:, 1], _S_BINS, S),
             _per_segment_hist(inv, hsv[:, 2], _V_BINS, S)]
    hsv_mean = np.stack([np.bincount(inv, hsv[:, k], S) for k in range(3)], axis=1) / n[:, None]
    feats.append(hsv_mean)
    feats.append(_segment_hog(scene, inv, valid, S, hog_cell_size))

    centroid = np.stack([np.bincount(inv, P[:, k], S) for k in range(3)], axis=1) / n[:, None]
    D = P - centroid[inv]
    cov = np.empty((S, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(inv, D[:, a] * D[:, b], S) / n
    evals, evecs = np.linalg.eigh(cov)  # ascending
    l3, l2, l1 = evals[:, 0], evals[:, 1], evals[:, 2]
    scale = np.maximum(l1, 1e-12)
    shape = np.stack([(l1 - l2) / scale, (l2 - l3) / scale, l3 / scale], axis=1)
    normal = evecs[:, :, 0]

    # orient normals towards the camera that saw most of the segment
    view = np.full((S, 3), np.nan)
    floor = np.percentile(scene.points[:, 2], 1)
    if scene.camera_index is not None and scene.cameras is not None:
        cam = scene.camera_index[valid]
        V = len(scene.cameras)
        okc = cam >= 0
        votes = np.bincount(inv[okc] * V + cam[okc], minlength=S * V).reshape(S, V)
        seen = votes.sum(axis=1) > 0
        view[seen] = scene.cameras[np.argmax(votes[seen], axis=1), :3, 3]
    fallback = np.array([*scene.points[:, :2].mean(axis=0), floor + _DEFAULT_VIEW_HEIGHT])
    towards = np.where(np.isnan(view), fallback, view) - centroid
    normal = normal * np.where(np.sum(normal * towards, axis=1) < 0, -1.0, 1.0)[:, None]
    feats.append(shape)
    feats.append(normal[:, 2:3])
    feats.append(centroid[:, 2:3] - floor)

    order = np.argsort(inv, kind="stable")
    starts = np.searchsorted(inv[order], np.arange(S))
    Ps = P[order]
    zmin = np.minimum.reduceat(Ps[:, 2], starts)
    zmax = np.maximum.reduceat(Ps[:, 2], starts)
    # horizontal extent along the segment's main horizontal axis
    cxy = cov[:, :2, :2]
    _, v2 = np.linalg.eigh(cxy)
    axis = v2[:, :, 1]
    proj = np.einsum("nd,nd->n", Ps[:, :2], axis[inv[order]])
    hext = np.maximum.reduceat(proj, starts) - np.minimum.reduceat(proj, starts)
    feats.append(np.stack([zmax - zmin, hext], axis=1))
    feats.append(_boundary_distance(scene.points[:, :2], centroid[:, :2])[:, None])
    X = np.hstack(feats)

    labels = purity = None
    if scene.labels is not None:
        labels, purity = segment_labels(scene, return_purity=True)
        labels, purity = labels[ids], purity[ids]
    geometry = {
        "centroids": centroid, "normals": normal, "hsv_mean": hsv_mean, "view_origins": view,
        "points": Ps, "offsets": np.append(starts, len(Ps)),
    }
    if purity is not None:
        geometry["label_purity"] = purity
    return X, labels, ids, geometry


# auto_wrap_output_keys=None: the output is a list of scenes or graphs, not a table, so
# scikit-learn's set_output and transform_output="pandas" leave it alone
class NodeFeaturizer(VerboseDefaultMixin, TransformerMixin, BaseEstimator,
                     auto_wrap_output_keys=None):
    """Per-segment features N1-N9 of Koppula et al. (2011): Scene -> SceneGraph.

    For every segment (points with ``segments >= 0``) of a segmented scene:

    - N1: HSV histogram, 6 hue, 4 saturation and 4 value bins (14);
    - N2: mean HSV (3);
    - N3: the 31 Felzenszwalb HOG features averaged over the image cells the
      segment's points fall in, in the views that saw them (31);
    - N4: linearness ``(l1 - l2) / l1``, planarness ``(l2 - l3) / l1`` and
      scatter ``l3 / l1`` from the scatter-matrix eigenvalues
      ``l1 >= l2 >= l3`` (scale-free, so a flat patch has planarness near 1);
    - N6: vertical component of the segment normal, oriented towards the
      camera that saw most of it (towards a point 1.5 m above the middle of the
      floor when the scan has no cameras);
    - N7: centroid height above the floor (the 1st percentile of point
      heights);
    - N8: vertical extent and horizontal extent (along the segment's main
      horizontal axis);
    - N9: horizontal distance of the centroid from the scene's convex outline.

    A scan without colour gets the constant colour
    :data:`~sklearn_scenecrf.pointcloud.NO_COLOR`, one without images and pixels
    zero HOG features; both still run.

    The graphs carry the segments' majority labels (``labels``; purity in
    ``metadata["label_purity"]``), their ids (``segment_ids``), and the
    geometry that :class:`EdgeGraphBuilder` needs in ``metadata``.

    Parameters
    ----------
    hog_cell_size : int or "auto", default="auto"
        Cell size in pixels; ``"auto"`` is 8 pixels at 640 columns, scaled to
        the image width (at least 4).
    n_jobs : int, default=None
        Scenes featurised in parallel (joblib); a single scene is featurised
        in this process (a worker would get a pickled copy of it).
    verbose : int, default=0
        0: silent.  1 and more: a progress bar on stderr over the scenes
        (advancing as each finishes, also in parallel) and a log line on
        the ``sklearn_scenecrf`` logger when :meth:`transform` ends (see
        :ref:`progress`).  The graphs do not depend on it.

    Attributes
    ----------
    n_features_out_ : int
        Number of node features of the graphs, ``len(NODE_FEATURE_NAMES)``.

    Notes
    -----
    Time and memory grow linearly with the segmented points: one pass of
    bincounts over them (about 300 bytes of working memory per point), plus
    the HOG of every view.  The graphs keep the segments' points, sorted by
    segment, in ``metadata["points"]`` (24 bytes per point) for
    :class:`EdgeGraphBuilder`.  On a 5M-point scan (``benchmarks/scale.py``)
    this step takes about 6 s and peaks at 2.2 GB RSS, the segmented scan
    included.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene, NodeFeaturizer
    >>> rng = np.random.default_rng(0)
    >>> floor = np.c_[rng.random((200, 2)), np.zeros(200)]
    >>> wall = np.c_[rng.random(200), np.zeros(200), rng.random(200)]
    >>> scene = Scene(np.vstack([floor, wall]), segments=np.repeat([0, 1], 200))
    >>> g = NodeFeaturizer().fit_transform([scene])[0]
    >>> g.node_features.shape
    (2, 56)
    >>> names = NodeFeaturizer().get_feature_names_out().tolist()
    >>> round(float(g.node_features[0, names.index("normal_z")]), 3)
    1.0
    """

    _parameter_constraints = {
        "hog_cell_size": [Interval(Integral, 2, None, closed="left"), StrOptions({"auto"})],
        "n_jobs": N_JOBS,
        "verbose": ["verbose"],
    }

    def __init__(self, *, hog_cell_size="auto", n_jobs=None, verbose=0):
        self.hog_cell_size = hog_cell_size
        self.n_jobs = n_jobs
        self.verbose = verbose

    def __sklearn_tags__(self):
        return scene_tags(super().__sklearn_tags__())

    def fit(self, X, y=None):
        """Check the parameters (the featurizer learns nothing).

        Parameters
        ----------
        X : list of Scene
            Segmented scenes (``segments`` set).
        y : None
            Ignored.

        Returns
        -------
        self : NodeFeaturizer
        """
        self._validate_params()
        check_scenes(X)
        self.n_features_out_ = len(NODE_FEATURE_NAMES)
        return self

    def transform(self, X):
        """One SceneGraph (no edges yet) per scene.

        Parameters
        ----------
        X : list of Scene
            Segmented scenes.

        Returns
        -------
        graphs : list of SceneGraph
            One node per segment (points with ``segments >= 0``), in the
            order of ``segment_ids``; majority ``labels`` when the scene is
            labelled; the segments' geometry in ``metadata``.
        """
        check_is_fitted(self, "n_features_out_")
        scenes = check_scenes(X)
        t0 = time.perf_counter()
        with progress(self.verbose, desc="featurising scenes", total=len(scenes)) as bar:
            parts = map_items(scene_node_features, [(s, self.hog_cell_size) for s in scenes],
                              n_jobs=self.n_jobs, bar=bar)
        out = []
        for s, (F, labels, ids, geo) in zip(scenes, parts):
            attributes = None
            if s.attributes is not None:
                attributes = segment_attributes(s, ids)
                geo = {**geo, "attribute_names": list(s.attribute_names)}
            out.append(SceneGraph(F, labels=labels, attributes=attributes, scene_id=s.name,
                                  segment_ids=ids, metadata=geo))
        log(_logger, self.verbose, 1, "NodeFeaturizer: %d scenes, %d segments featurised in "
            "%.2f s", len(out), sum(g.n_nodes for g in out), time.perf_counter() - t0)
        return out

    def get_feature_names_out(self, input_features=None):
        """Names of the node features, in column order.

        Parameters
        ----------
        input_features : None
            Ignored.

        Returns
        -------
        names : ndarray of str
            :data:`NODE_FEATURE_NAMES`.
        """
        return np.asarray(NODE_FEATURE_NAMES, dtype=object)


def _closest_distances(points, offsets, lo, hi, pairs, radius):
    """Closest-point distance of every candidate segment pair (inf if > radius).

    One KD-tree per segment, queried with the points of its smaller partners
    that lie in its bounding box (``lo``, ``hi``) grown by ``radius`` (where
    any point closer than ``radius`` must be).  Every ``_PROBE_STEP``-th of
    them goes first: the nearest of those bounds the search for the rest,
    which makes the queries of touching segments cheap; the minimum is the
    same as with one search of all points.
    """
    S = len(offsets) - 1
    dist = np.full(len(pairs), np.inf)
    if not len(pairs):
        return dist
    # query the smaller segment's points against the larger one's tree
    size = np.diff(offsets)
    big = np.where(size[pairs[:, 0]] >= size[pairs[:, 1]], pairs[:, 0], pairs[:, 1])
    small = np.where(big == pairs[:, 0], pairs[:, 1], pairs[:, 0])
    order = np.argsort(big, kind="stable")
    bounds = np.searchsorted(big[order], np.arange(S + 1))
    for a in np.unique(big):
        tree = None
        for i in order[bounds[a]:bounds[a + 1]]:
            b = small[i]
            Q = points[offsets[b]:offsets[b + 1]]
            Q = Q[np.all((Q >= lo[a] - radius) & (Q <= hi[a] + radius), axis=1)]
            if not len(Q):
                continue
            if tree is None:
                # compact nodes make the queries into flat segments (walls,
                # floors) an order of magnitude slower; the answers are equal
                tree = cKDTree(points[offsets[a]:offsets[a + 1]], balanced_tree=False,
                               compact_nodes=False)
            best = tree.query(Q[::_PROBE_STEP], k=1, distance_upper_bound=radius)[0].min()
            if best > 0:
                bound = best if np.isfinite(best) else radius
                best = min(best, tree.query(Q, k=1, distance_upper_bound=bound)[0].min())
            dist[i] = best
    return dist


def close_segment_pairs(points, offsets, radius, segments=None):
    """Segment pairs whose closest points are nearer than ``radius``, and that distance.

    Parameters
    ----------
    points : ndarray of shape (n_points, 3)
        The points of all segments, segment after segment.
    offsets : ndarray of shape (n_segments + 1,)
        Segment ``s`` owns ``points[offsets[s]:offsets[s + 1]]`` (not empty).
    radius : float
    segments : ndarray of int, default=None
        Only pairs among these segments (default all).

    Returns
    -------
    pairs : ndarray of shape (n_pairs, 2), int
        ``(i, j)`` segment indices, ``i < j``; among ``segments``, positions
        into ``segments`` instead.
    distances : ndarray of shape (n_pairs,)
    """
    lo = np.minimum.reduceat(points, offsets[:-1], axis=0)
    hi = np.maximum.reduceat(points, offsets[:-1], axis=0)
    if segments is None:
        local = pairs = _box_pairs(lo, hi, radius)
    else:
        segments = np.asarray(segments, dtype=np.intp)
        local = _box_pairs(lo[segments], hi[segments], radius)
        pairs = segments[local]
    d = _closest_distances(points, offsets, lo, hi, pairs, radius)
    keep = d < radius
    return local[keep], d[keep]


def _box_pairs(lo, hi, reach, max_pairs=_MAX_BOX_PAIRS):
    """Segment pairs ``(i, j)``, ``i < j``, whose bounding boxes come within ``reach``.

    Sweep along x: in the order of the boxes' low x ends, box ``k`` can only
    be near the boxes that follow it and start before its high x end plus
    ``reach``; those candidates are tested in batches of at most
    ``max_pairs``, so memory does not grow with the square of the number of
    segments.  The pairs come sorted, as ``np.triu_indices`` would give them.
    """
    S = len(lo)
    order = np.argsort(lo[:, 0], kind="stable")
    stop = np.searchsorted(lo[order, 0], hi[order, 0] + reach, side="left")
    n_cand = np.maximum(stop - np.arange(1, S + 1), 0)
    ends = np.cumsum(n_cand)
    out = []
    first = 0
    while first < S:
        last = max(first + 1, int(np.searchsorted(ends, ends[first] - n_cand[first] + max_pairs,
                                                  side="right")))
        k = np.arange(first, min(last, S))
        run = np.cumsum(n_cand[k]) - n_cand[k]  # where each box's candidates start
        a = np.repeat(k, n_cand[k])  # positions in x order: box a, candidate b > a
        b = a + 1 + np.arange(len(a)) - np.repeat(run, n_cand[k])
        i = np.minimum(order[a], order[b])
        j = np.maximum(order[a], order[b])
        gap = np.maximum(0.0, np.maximum(lo[i] - hi[j], lo[j] - hi[i]))
        near = np.linalg.norm(gap, axis=1) < reach
        out.append(np.stack([i[near], j[near]], axis=1))
        first = min(last, S)
    pairs = np.concatenate(out) if out else np.empty((0, 2), np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _thin(points, offsets, resolution):
    """One point per occupied voxel of every segment (the points stay real points)."""
    S = len(offsets) - 1
    seg = np.repeat(np.arange(S), np.diff(offsets))
    key = voxel_keys(points, resolution, groups=seg)
    _, first = np.unique(key, return_index=True)
    kept = points[first]  # sorted by segment first
    return kept, np.searchsorted(seg[first], np.arange(S + 1))


def scene_edges(graph, context_range, resolution=None):
    """Directed edges and their E1-E8 features for one featurised graph."""
    geo = graph.metadata
    missing = {"centroids", "normals", "hsv_mean", "points", "offsets"} - set(geo)
    if missing:
        raise ValueError(f"graph {graph.scene_id!r} lacks the segment geometry "
                         f"{sorted(missing)}; build it with NodeFeaturizer")
    P, off = geo["points"], geo["offsets"]
    if resolution:
        P, off = _thin(P, off, resolution)
    S = len(off) - 1
    pairs, d = close_segment_pairs(P, off, context_range)
    edges = np.concatenate([pairs, pairs[:, ::-1]])
    dist = np.concatenate([d, d])
    a, b = edges[:, 0], edges[:, 1]
    c, nrm, hsv = geo["centroids"], geo["normals"], geo["hsv_mean"]
    dc = c[b] - c[a]
    ndot = np.einsum("ed,ed->e", nrm[a], nrm[b])
    plane_gap = np.abs(np.einsum("ed,ed->e", nrm[a], dc))
    coplanar = np.where(np.abs(ndot) > _PARALLEL_COS, np.exp(-plane_gap / _COPLANAR_SCALE), 0.0)
    length = np.maximum(np.linalg.norm(dc, axis=1), 1e-9)
    # (n_i - n_j) . (c_i - c_j) > 0: the two surfaces bend away, as faces of a box do
    convex = np.einsum("ed,ed->e", nrm[a] - nrm[b], -dc) / length
    assoc = np.column_stack([np.abs(hsv[a] - hsv[b]), coplanar, convex])
    view = geo.get("view_origins", np.full((S, 3), np.nan))
    ray = c[a] - np.nan_to_num(view[a])
    ray[:, 2] = 0.0
    rn = np.linalg.norm(ray, axis=1)
    behind = np.where(np.isnan(view[a, 0]) | (rn < 1e-9), 0.0,
                      np.einsum("ed,ed->e", dc, ray) / np.maximum(rn, 1e-9))
    nz = np.clip(nrm[:, 2], -1, 1)
    nonassoc = np.column_stack([
        np.linalg.norm(dc[:, :2], axis=1), c[a, 2] - c[b, 2], ndot,
        np.arccos(nz[a]) - np.arccos(nz[b]), dist, behind])
    return edges, {"associative": assoc, "non_associative": nonassoc}


# auto_wrap_output_keys=None: the output is a list of scenes or graphs, not a table, so
# scikit-learn's set_output and transform_output="pandas" leave it alone
class EdgeGraphBuilder(VerboseDefaultMixin, TransformerMixin, BaseEstimator,
                       auto_wrap_output_keys=None):
    """Context edges and their features E1-E8: SceneGraph -> SceneGraph.

    Two segments are joined (in both directions) when their closest points
    are less than ``context_range`` apart, found with per-segment KD-trees
    after a bounding-box test rather than over all pairs of points.  Every
    directed edge ``(i, j)`` gets

    - type ``"associative"``: E1 absolute difference of mean H, S and V; E2
      coplanarity (``exp(-d / 5 cm)`` of the distance ``d`` of ``j``'s
      centroid from ``i``'s plane when the normals are within 10 degrees,
      else 0) and convexity ``(n_i - n_j) . (c_i - c_j) / |c_i - c_j|``
      (positive where the surfaces bend away from each other);
    - type ``"non_associative"``: E3 horizontal distance of the centroids,
      E4 vertical displacement ``c_iz - c_jz``, E5 ``n_i . n_j``, E6
      ``arccos(n_iz) - arccos(n_jz)``, E7 closest-point distance, E8 how far
      ``j`` lies behind ``i`` along the horizontal ray from ``i``'s camera
      (0 without cameras).

    Parameters
    ----------
    context_range : float, default=0.6
        Metres between the closest points of two segments (the paper found
        about 0.3 m best for offices and 0.6 m for homes).
    resolution : float or None, default=0.02
        Closest points are searched among one point per ``resolution``-sized
        voxel of each segment, which makes million-point scans fast; the
        distance found exceeds the exact one by less than the voxel diagonal
        (``sqrt(3) * resolution``).  None: all points, exact.
    n_jobs : int, default=None
        Graphs processed in parallel (joblib); a single graph is processed
        in this process.
    verbose : int, default=0
        0: silent.  1 and more: a progress bar on stderr over the graphs
        (advancing as each finishes, also in parallel) and a log line on
        the ``sklearn_scenecrf`` logger when :meth:`transform` ends (see
        :ref:`progress`).  The graphs do not depend on it.

    Attributes
    ----------
    edge_feature_names_ : dict of str to list of str
        The names of the edge features of each type, in column order
        (:data:`EDGE_FEATURE_NAMES`).

    Notes
    -----
    Memory does not grow with the square of the number of segments:
    candidate pairs of segments come from a sweep over their bounding boxes
    along x and are tested in batches of at most 4M pairs, and each
    closest-point search holds one segment's KD-tree and the partners'
    points inside its grown box.  Working memory is then about the thinned
    points (``resolution`` is the knob: 2 cm voxels keep about a quarter of
    the points of a 5M-point simulated Kinect scan) and the edges.  On that
    scan (430 segments, ``benchmarks/scale.py``) this step takes about 3 s
    and peaks at 0.74 GB RSS, the graphs it reads included.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene, NodeFeaturizer, EdgeGraphBuilder
    >>> rng = np.random.default_rng(0)
    >>> a = np.c_[rng.random((100, 2)), np.zeros(100)]
    >>> b = a + [0, 0, 0.5]
    >>> g = NodeFeaturizer().fit_transform([Scene(np.vstack([a, b]),
    ...                                           segments=np.repeat([0, 1], 100))])
    >>> EdgeGraphBuilder(context_range=0.6).fit_transform(g)[0].edges.tolist()
    [[0, 1], [1, 0]]
    """

    _parameter_constraints = {
        "context_range": [Interval(Real, 0, None, closed="neither")],
        "resolution": [Interval(Real, 0, None, closed="neither"), None],
        "n_jobs": N_JOBS,
        "verbose": ["verbose"],
    }

    def __init__(self, *, context_range=0.6, resolution=0.02, n_jobs=None, verbose=0):
        self.context_range = context_range
        self.resolution = resolution
        self.n_jobs = n_jobs
        self.verbose = verbose

    def __sklearn_tags__(self):
        return scene_tags(super().__sklearn_tags__())

    def fit(self, X, y=None):
        """Check the parameters (nothing is learned).

        Parameters
        ----------
        X : list of SceneGraph
            Graphs from :class:`NodeFeaturizer`.
        y : None
            Ignored.

        Returns
        -------
        self : EdgeGraphBuilder
        """
        self._validate_params()
        check_graphs(X)
        self.edge_feature_names_ = {k: list(v) for k, v in EDGE_FEATURE_NAMES.items()}
        return self

    def transform(self, X):
        """Join the segments within ``context_range`` and compute E1-E8.

        Parameters
        ----------
        X : list of SceneGraph
            Graphs from :class:`NodeFeaturizer` (their ``metadata`` holds the
            segments' geometry).

        Returns
        -------
        graphs : list of SceneGraph
            The same nodes with directed ``edges`` (both directions of every
            pair) and ``edge_features`` of types ``"associative"`` and
            ``"non_associative"``.
        """
        check_is_fitted(self, "edge_feature_names_")
        graphs = check_graphs(X)
        t0 = time.perf_counter()
        with progress(self.verbose, desc="building context edges", total=len(graphs)) as bar:
            res = map_items(scene_edges, [(g, float(self.context_range), self.resolution)
                                          for g in graphs], n_jobs=self.n_jobs, bar=bar)
        out = [SceneGraph(g.node_features, edges=e, edge_features=f, labels=g.labels,
                          attributes=g.attributes, scene_id=g.scene_id,
                          segment_ids=g.segment_ids, metadata=g.metadata)
               for g, (e, f) in zip(graphs, res)]
        log(_logger, self.verbose, 1, "EdgeGraphBuilder: %d graphs, %d directed edges in "
            "%.2f s", len(out), sum(g.n_edges for g in out), time.perf_counter() - t0)
        return out
