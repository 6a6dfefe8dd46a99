"""Over-segmentation of point-cloud scenes into smooth, continuous surfaces.

The paper (Koppula et al. 2011, Sec. III) over-segments each stitched point
cloud "based on smoothness (i.e., difference in the local surface normals)
and continuity of surfaces (i.e., distance between the points)"; the
segments are the atomic units that the MRF labels.  :class:`SceneSegmenter`
implements that criterion as connected components of a radius graph whose
edges join points with similar normals that lie near each other's tangent
plane.  :func:`segment_labels` and :func:`segment_purity` measure how well
segments agree with ground-truth point labels.
"""

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from numbers import Integral, Real

import numpy as np
from joblib import effective_n_jobs
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils._param_validation import Interval

from ..utils._checks import N_JOBS
from ..utils._progress import VerboseDefaultMixin, log, map_items, progress
from ..utils._voxels import voxel_keys
from ._organised import _smallest_eigenvector  # one closed form for both segmenters
from ._scene import Scene, check_scenes

__all__ = ["SceneSegmenter", "segment_labels", "segment_purity"]

#: A point is a *core* point of a surface when at least this share of the
#: pairs it forms within ``radius`` pass the smoothness and continuity tests.
#: Only links between core points merge segments; the other points (creases,
#: corners, clutter, whose PCA normals are blurred) are attached to a core
#: segment afterwards, so a chain of slowly turning normals across a blurred
#: corner cannot join two faces.  0.8 keeps 5 mm-noise planes whole and
#: still cuts the creases where the normal turns by 45 degrees or more.
CORE_FRACTION = 0.8

#: Fewest points a scene must have (a plane needs three).
MIN_POINTS = 3

_CHUNK = 50_000  # points per normal-estimation chunk (bounds memory)
_PAIR_CHUNK = 250_000  # pairs per test chunk

_logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------
# geometry helpers
# ----------------------------------------------------------------------------
def _pca_normals(points, tree, k, radius, workers):
    """Normals by PCA over the ``k`` nearest neighbours within ``radius``.

    Returns the unit normals (unoriented) and the centroids of the
    neighbourhoods (the points the tangent planes pass through), both of
    shape ``(n, 3)``.
    """
    n = len(points)
    k = int(min(k, n))
    p32 = points.astype(np.float32)
    normals = np.empty((n, 3))
    centroids = np.empty((n, 3))

    def chunk(start):
        stop = min(start + _CHUNK, n)
        dist, idx = tree.query(points[start:stop], k=k, distance_upper_bound=radius)
        # a missing neighbour (index n) is replaced by the point itself and
        # given weight 0; offsets from the query point keep float32 precise
        found = np.isfinite(dist)
        idx = np.where(found, idx, np.arange(start, stop)[:, None])
        h = np.empty((stop - start, k, 4), np.float32)
        h[..., :3] = np.take(p32, idx, axis=0) - p32[start:stop, None, :]
        h[..., 3] = found
        m = np.matmul(h.transpose(0, 2, 1), h).astype(np.float64)  # sums in one go
        cnt = m[:, 3, 3]
        mean = m[:, :3, 3] / cnt[:, None]
        cov = m[:, :3, :3] / cnt[:, None, None] - mean[:, :, None] * mean[:, None, :]
        normals[start:stop] = _smallest_eigenvector(
            cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2])
        centroids[start:stop] = points[start:stop] + mean

    # chunks in threads (the queries and numpy release the GIL), each its own rows
    starts = range(0, n, _CHUNK)
    if workers > 1 and n > _CHUNK:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(chunk, starts))
    else:
        for start in starts:
            chunk(start)
    return normals, centroids


def _view_vectors(scene):
    """Unit vectors from each point towards the viewpoint that saw it.

    A point's viewpoint is the origin of its camera
    (``cameras[camera_index]``); points without one look towards a point
    1 m above the top of the scene, over its centroid.
    """
    p = scene.points
    centroid = p.mean(axis=0)
    fallback = np.array([centroid[0], centroid[1], p[:, 2].max() + 1.0])
    view = np.broadcast_to(fallback, p.shape).copy()
    if scene.camera_index is not None and scene.cameras is not None:
        has = scene.camera_index >= 0
        view[has] = scene.cameras[scene.camera_index[has], :3, 3]
    v = view - p
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def _orient(normals, view):
    """Flip the normals that point away from their view vectors."""
    flip = np.einsum("ij,ij->i", normals, view) < 0
    normals[flip] *= -1
    return normals


def _unit(v):
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def _voxelize(points, voxel_size):
    """Voxel of every point; the voxels' centroids, point counts, first points."""
    keys = voxel_keys(points, voxel_size)
    _, first, inverse, counts = np.unique(keys, return_index=True, return_inverse=True,
                                          return_counts=True)
    inverse = inverse.reshape(-1)
    centroids = np.stack([np.bincount(inverse, weights=points[:, d]) for d in range(3)],
                         axis=1) / counts[:, None]
    return inverse, centroids, counts, first


def _per_voxel_sum(inverse, values, n_voxels):
    return np.stack([np.bincount(inverse, weights=values[:, d], minlength=n_voxels)
                     for d in range(values.shape[1])], axis=1)


# ----------------------------------------------------------------------------
# the graph criterion
# ----------------------------------------------------------------------------
def _link_test(feat, pairs, cos_threshold, distance_threshold):
    """Which pairs pass the smoothness and continuity tests (float32 rows)."""
    ok = np.empty(len(pairs), bool)
    for start in range(0, len(pairs), _PAIR_CHUNK):
        chunk = pairs[start:start + _PAIR_CHUNK]
        a = np.take(feat, chunk[:, 0], axis=0)
        b = np.take(feat, chunk[:, 1], axis=0)
        d = b[:, 3:] - a[:, 3:]
        ok[start:start + _PAIR_CHUNK] = (
            (np.abs(np.einsum("ij,ij->i", a[:, :3], b[:, :3])) >= cos_threshold)
            & (np.abs(np.einsum("ij,ij->i", a[:, :3], d)) <= distance_threshold)
            & (np.abs(np.einsum("ij,ij->i", b[:, :3], d)) <= distance_threshold))
    return ok


class _Forest:
    """Connected components of links that arrive in batches, in bounded memory.

    Links are buffered; when the buffer exceeds ``budget`` they are merged
    with the components found so far (each point's edge to the smallest
    point of its component) and dropped, so at most ``budget + n`` edges are
    ever held, however many links the radius graph has.
    """

    def __init__(self, n, budget):
        self.n, self.budget = n, budget
        self.buffer, self.size = [], 0
        self.labels = np.arange(n)
        self.root = np.arange(n)  # smallest point of each point's component

    def add(self, links):
        if len(links):
            self.buffer.append(links)
            self.size += len(links)
            if self.size > self.budget:
                self._merge()

    def _merge(self):
        moved = np.flatnonzero(self.root != np.arange(self.n))
        tree_edges = np.stack([moved, self.root[moved]], axis=1).astype(self.buffer[0].dtype)
        links = np.concatenate(self.buffer + [tree_edges])
        self.buffer, self.size = [], 0
        graph = coo_matrix((np.ones(len(links), np.int8), (links[:, 0], links[:, 1])),
                           shape=(self.n, self.n)).tocsr()
        n_comp, self.labels = connected_components(graph, directed=False)
        first = np.empty(n_comp, np.int64)
        first[self.labels[::-1]] = np.arange(self.n)[::-1]
        self.root = first[self.labels]

    def components(self):
        if self.buffer:
            self._merge()
        return self.labels


def _improve(best_off, best_q, p, q, off):
    """Keep, per point ``p``, the candidate ``q`` of smallest (offset, index)."""
    if not len(p):
        return
    order = np.lexsort((q, off, p))
    first = order[np.r_[True, p[order][1:] != p[order][:-1]]]
    p, q, off = p[first], q[first], off[first]
    better = (off < best_off[p]) | ((off == best_off[p]) & (q < best_q[p]))
    best_off[p[better]] = off[better]
    best_q[p[better]] = q[better]


def _buffer_budget(n):
    """Pairs the link and Dijkstra buffers hold before they are compacted."""
    return max(4 * n, 1 << 22)


def _unfinished(pairs, done):
    """The pairs with at least one end not done."""
    return pairs[~(done[pairs[:, 0]] & done[pairs[:, 1]])]


def _blocks(points, tree, chunk_size):
    """Block bounds (contiguous runs of the k-d tree order) and a tree per block."""
    n = len(points)
    if chunk_size is None or chunk_size >= n:
        return np.array([0, n]), [tree]
    bounds = np.r_[np.arange(0, n, chunk_size), n]
    return bounds, [cKDTree(points[s:e]) for s, e in zip(bounds[:-1], bounds[1:])]


def _components(points, normals, anchors, tree, radius, cos_threshold,
                distance_threshold, chunk_size=None, workers=1, colors=None,
                color_threshold=None):
    """Segment id (arbitrary order) of every point.

    Pairs closer than ``radius`` are *linked* when their normals differ by
    less than the angle (``|n_i . n_j| >= cos_threshold``) and each point
    lies within ``distance_threshold`` of the other's tangent plane (the
    plane through its ``anchor`` with its normal).  Core points (see
    :data:`CORE_FRACTION`) joined by links form the segments.  A non-core
    point within ``radius`` of core points joins the segment of the one
    whose tangent plane it lies closest to (if within the threshold); the
    remaining points join the nearest of those along links (multi-source
    Dijkstra), and points that reach none form components of their own.

    The points must be in k-d tree order (``tree`` built on them).  The
    radius graph is never held whole: the points are cut into blocks of
    ``chunk_size`` consecutive points (compact boxes in tree order), and
    block ``a`` enumerates its pairs with itself and with every later block
    whose box lies within ``radius``.  Once block ``a`` is done its points'
    counts are complete, so their core status is known and every pair whose
    later end lies in a finished block is consumed at once: core links go to
    a :class:`_Forest`, core/non-core pairs to a running best per non-core
    point, and only the linked pairs that touch a non-core point are kept
    (for the Dijkstra step).  Pairs into later blocks wait in those blocks'
    queues.  The result does not depend on ``chunk_size`` (None: one block).

    With ``colors``, pairs whose colours differ by more than
    ``color_threshold`` (Euclidean RGB distance) are no neighbours at all:
    a dark keyboard on a light desk is its own surface even where it is too
    thin for the plane test to see it.
    """
    n = len(points)
    idx = np.int32 if n < 2 ** 31 else np.int64
    bounds, trees = _blocks(points, tree, chunk_size)
    n_blocks = len(trees)
    lo = np.array([t.mins for t in trees])
    hi = np.array([t.maxes for t in trees])
    origin = anchors[0]
    feat = np.hstack([normals, anchors - origin]).astype(np.float32)
    n_all = np.zeros(n, np.int64)
    n_ok = np.zeros(n, np.int64)
    core = np.zeros(n, bool)
    best_off = np.full(n, np.inf)
    best_q = np.full(n, -1, np.int64)
    budget = _buffer_budget(n)
    forest = _Forest(n, budget)
    rest, n_rest, rest_limit = [], 0, budget  # linked pairs that touch a non-core point
    waiting = [[] for _ in range(n_blocks)]

    def count(pairs, ok, end, b):
        """Pairs and linked pairs per point of block ``b`` (ends ``end`` there)."""
        s, e = bounds[b], bounds[b + 1]
        return np.bincount(2 * (pairs[:, end] - s) + ok, minlength=2 * (e - s)).reshape(-1, 2)

    def add_counts(b, both):
        s, e = bounds[b], bounds[b + 1]
        n_all[s:e] += both[:, 0] + both[:, 1]
        n_ok[s:e] += both[:, 1]

    def consume(pairs, ok):
        ci, cj = core[pairs[:, 0]], core[pairs[:, 1]]
        both = ci & cj
        forest.add(pairs[ok & both])
        cross = ci != cj
        mixed, first_is_core = pairs[cross], ci[cross]
        q = np.where(first_is_core, mixed[:, 0], mixed[:, 1]).astype(np.int64)
        p = np.where(first_is_core, mixed[:, 1], mixed[:, 0]).astype(np.int64)
        off = np.abs(np.einsum("ij,ij->i", normals[q], points[p] - anchors[q]))
        near = off <= distance_threshold
        _improve(best_off, best_q, p[near], q[near], off[near])
        nonlocal n_rest, rest_limit
        rest.append(pairs[ok & ~both])
        n_rest += len(rest[-1])
        if n_rest > rest_limit:  # drop the pairs whose ends both have a segment by now
            rest[:] = [_unfinished(np.concatenate(rest), core | (best_q >= 0))]
            n_rest = len(rest[0])
            rest_limit = max(budget, 2 * n_rest)

    def alike(pairs):
        if colors is None:
            return pairs
        d = colors[pairs[:, 0]] - colors[pairs[:, 1]]
        return pairs[np.einsum("ij,ij->i", d, d) <= color_threshold ** 2]

    def pairs_of(a):
        """Block a's pairs (own, then with each later block within reach), tested."""
        s = bounds[a]
        own = alike(trees[a].query_pairs(radius, output_type="ndarray").astype(idx) + idx(s))
        ok = _link_test(feat, own, cos_threshold, distance_threshold)
        found = [(a, own, ok, count(own, ok, 0, a) + count(own, ok, 1, a))]
        # later blocks whose boxes come within radius (a hair more, for rounding)
        gap = np.maximum(0.0, np.maximum(lo[a + 1:] - hi[a], lo[a] - hi[a + 1:]))
        for b in a + 1 + np.flatnonzero(np.linalg.norm(gap, axis=1) <= radius * (1 + 1e-9)):
            m = trees[a].sparse_distance_matrix(trees[b], radius, output_type="ndarray")
            if len(m):
                pairs = np.empty((len(m), 2), idx)
                pairs[:, 0] = m["i"] + s
                pairs[:, 1] = m["j"] + bounds[b]
                pairs = alike(pairs)
                ok = _link_test(feat, pairs, cos_threshold, distance_threshold)
                found.append((b, pairs, ok, (count(pairs, ok, 0, a), count(pairs, ok, 1, b))))
        return found

    # the k-d tree queries and numpy release the GIL: threads find the pairs
    # of the next blocks while this one is used up (in block order, so the
    # result does not depend on the threads)
    pool = ThreadPoolExecutor(workers) if workers > 1 and n_blocks > 1 else None
    ahead = {}

    def block(a):
        if pool is None:
            return pairs_of(a)
        for b in range(a, min(a + workers + 1, n_blocks)):
            if b not in ahead:
                ahead[b] = pool.submit(pairs_of, b)
        return ahead.pop(a).result()

    try:
        for a in range(n_blocks):
            s, e = bounds[a], bounds[a + 1]
            (_, own, own_ok, own_counts), *across = block(a)
            add_counts(a, own_counts)
            for b, _, _, (at_a, at_b) in across:
                add_counts(a, at_a)
                add_counts(b, at_b)
            # block a has met all its pairs: its core points are known
            core[s:e] = (n_all[s:e] > 0) & (n_ok[s:e] >= CORE_FRACTION * n_all[s:e])
            consume(own, own_ok)
            del own, own_ok
            for pairs, ok in waiting[a]:
                consume(pairs, ok)
            waiting[a] = None
            for b, pairs, ok, _ in across:
                waiting[b].append((pairs, ok))
            del across
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)

    comp = forest.components()
    seg = np.where(core, comp, -1)
    if core.all():
        return seg

    # 1. a non-core point next to core points takes the segment of the core
    #    point on whose tangent plane it lies best (creases: the face it is on)
    has = best_q >= 0
    seg[has] = comp[best_q[has]]

    # 2. the rest: the nearest assigned point along links
    done = seg >= 0
    rest = _unfinished(np.concatenate(rest), done).astype(np.int64)
    # one order whatever the blocks, so that ties in Dijkstra break alike
    rest = rest[np.lexsort((rest[:, 1], rest[:, 0]))]
    if done.any() and not done.all() and len(rest):
        ii, jj = rest[:, 0], rest[:, 1]
        length = np.maximum(np.linalg.norm(points[ii] - points[jj], axis=1), 1e-12)
        graph = coo_matrix((length, (ii, jj)), shape=(n, n)).tocsr()
        _, _, src = dijkstra(graph, directed=False, indices=np.flatnonzero(done),
                             min_only=True, return_predecessors=True)
        reached = (src >= 0) & ~done
        seg[reached] = seg[src[reached]]

    # 3. points that reach no core point: components of their own
    left = seg < 0
    if left.any():
        keep = left[rest[:, 0]] & left[rest[:, 1]]
        graph = coo_matrix((np.ones(int(keep.sum()), np.int8),
                            (rest[keep, 0], rest[keep, 1])), shape=(n, n)).tocsr()
        _, other = connected_components(graph, directed=False)
        seg[left] = n + other[left]  # ids above every core component
    return seg


def _relabel(seg, weights, min_size):
    """Ids 0..S-1 by decreasing size (ties: first point); small ones -> -1."""
    uniq, first, inverse = np.unique(seg, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    sizes = np.bincount(inverse, weights=weights, minlength=len(uniq))
    order = np.lexsort((first, -sizes))
    big = sizes[order] >= min_size
    new = np.full(len(uniq), -1, np.int64)
    new[order[big]] = np.arange(int(big.sum()))
    return new[inverse]


# ----------------------------------------------------------------------------
# the estimator
# ----------------------------------------------------------------------------
def _check_scenes(X):
    X = check_scenes(X)
    for k, s in enumerate(X):
        if s.n_points < MIN_POINTS:
            raise ValueError(f"X[{k}] has {s.n_points} points; segmenting needs at "
                             f"least {MIN_POINTS}")
    return X


# auto_wrap_output_keys=None: the output is a list of scenes or graphs, not a table, so
# scikit-learn's set_output and transform_output="pandas" leave it alone
class SceneSegmenter(VerboseDefaultMixin, TransformerMixin, BaseEstimator,
                     auto_wrap_output_keys=None):
    """Over-segment scenes into smooth, continuous surface patches.

    The paper's criterion (Koppula et al. 2011, Sec. III): segments are
    split where the surface normals change (smoothness) or the surface is
    interrupted (continuity).  Two points within ``radius`` of each other
    are *linked* when their normals differ by less than ``angle_threshold``
    and each lies within ``distance_threshold`` of the other's tangent
    plane.  A point with at least 80% (:data:`CORE_FRACTION`) of its
    neighbours linked to it is a *core* point, and the segments are the
    connected components of the links between core points.  Every other
    point (on creases, corners and clutter, where PCA normals are blurred)
    then joins the segment of the nearby core point on whose tangent plane
    it lies best, or else the segment nearest to it along links.  Without
    the core rule a chain of slowly turning blurred normals would join two
    faces across a corner.  Segments are numbered ``0..S-1`` by decreasing
    size (ties: by first point).

    The estimator is stateless: :meth:`fit` only validates the parameters.

    Parameters
    ----------
    radius : float, default=0.03
        Neighbour radius in metres of the link graph, and the largest
        neighbourhood of normal estimation.  It must exceed the point
        spacing (and ``voxel_size``); gaps wider than it split segments.
        The time grows with the number of neighbours within it.
    angle_threshold : float, default=15
        Largest angle in degrees between the normals of linked points
        (smoothness).  Normals are compared unoriented (``|n_i . n_j|``).
    distance_threshold : float, default=0.01
        Largest distance in metres of a point from its neighbour's tangent
        plane (continuity), the plane fitted to the neighbour's
        neighbourhood (or through the neighbour, for normals given with the
        scene).  It separates parallel surfaces such as a book on a table;
        keep it at two or more times the depth noise.
    min_size : int, default=50
        Segments with fewer points (points of the input scene, also with
        ``voxel_size``) are dropped: their points get segment ``-1``.  They
        are not merged into a neighbour, which would break the criterion.
    voxel_size : float, default=None
        If set, the scene is first reduced to the centroids of its occupied
        cubic voxels of this edge length in metres, these are segmented, and
        every point takes the segment of its voxel.  This is what makes scans
        of a million points fast; about ``radius / 2`` (0.015 m for the
        default radius) suits 10,000-20,000 points per square metre.  It
        must be smaller than ``radius``.
    normal_neighbors : int, default=30
        Most neighbours (the nearest ones within ``radius``) of the PCA that
        estimates the normals when a scene has none.  Fewer make normals
        noisier: 20 is too few for 5 mm noise at 20,000 points per square
        metre.
    color_threshold : float, default=None
        If set, neighbours whose colours (RGB in [0, 1]; voxel means with
        ``voxel_size``) lie farther apart than this Euclidean distance are
        not linked, as in PCL's colour-based region growing.  Thin objects
        lying on a surface of another colour (a keyboard on a desk, paper
        on a table) then become segments of their own, where the plane test
        alone cannot tell them from the surface; 0.15 suits the simulated
        scans.  Ignored for scans without colour.  ``None``: geometry only.
    chunk_size : int or None, default=100_000
        Points (voxels, with ``voxel_size``) per block of the neighbour
        search.  The radius graph is enumerated one block of consecutive
        points in k-d tree order at a time, and each pair is used up as soon
        as both its ends are classified, so the pairs within ``radius`` are
        never all held (see Notes).  A block's working memory is about
        ``50 * chunk_size * k`` bytes for ``k`` neighbours within ``radius``
        per point, and ``n_jobs + 1`` blocks are in flight.  ``None``: one
        block, the whole graph at once (about 45 bytes per pair).  The
        segments do not depend on it.
    n_jobs : int, default=None
        Several scenes are segmented in parallel (joblib, one thread each);
        a single scene uses that many threads for the normals and for the
        blocks of the neighbour search (``None``: 1, ``-1``: all cores).
        The result does not depend on it.
    verbose : int, default=0
        0: silent.  1 and more: a progress bar on stderr over the scenes
        (advancing as each finishes, also in parallel) and a log line on
        the ``sklearn_scenecrf`` logger when :meth:`transform` ends (see
        :ref:`progress`).  The result does not depend on it.

    Attributes
    ----------
    is_fitted_ : bool
        True after :meth:`fit` (there is nothing to learn).

    See Also
    --------
    segment_labels : Majority ground-truth label of every segment.
    segment_purity : How well segments agree with ground-truth labels.

    Notes
    -----
    Everything is vectorised over points and pairs (k-d tree queries,
    sparse connected components, one multi-source Dijkstra); the time grows
    with the number of pairs within ``radius``.  With the defaults, creases
    where the normal turns by 60 degrees or more (walls, box faces, table
    tops) are cut reliably and by 45 degrees nearly always; gentler creases
    (30 degrees) are bridged by the normals PCA blurs along them, and
    smoothly curved surfaces (a cylinder of radius 0.3 m) stay whole.

    Missing normals are estimated by PCA over the neighbourhood and oriented
    towards the origin of the camera that saw each point (``cameras`` and
    ``camera_index``), or towards a point 1 m above the top of the scene
    over its centroid for points without a camera; the scenes returned get
    these normals.  With ``voxel_size`` every point gets the normal of its
    voxel, oriented towards the mean view direction of the voxel's points.
    Normals already in a scene are used as they are (and averaged within
    voxels).  The defaults suit indoor scans with 1-5 mm depth noise and
    5,000-20,000 points per square metre; for noisier scans raise
    ``distance_threshold``, ``angle_threshold`` and ``normal_neighbors``
    together.

    Memory.  The pairs within ``radius`` are many: 25-50 per point for the
    defaults on simulated Kinect scans (1M-1.25M points a room), 60 per
    voxel for the README's settings (``radius=0.06, voxel_size=0.015``),
    and 225 per point for ``radius=0.06`` without voxels (1.1 billion on
    5M points: 18 GB as index pairs alone, about 45 bytes a pair when the
    whole graph is processed at once).  They are never held together:
    per block, only the pairs into later blocks wait (those across block
    boundaries), links between core points are merged into connected
    components whenever ``4 * n`` of them are buffered, and of the rest
    only the linked pairs next to points that no core point claims are
    kept.  What remains grows linearly with the points: about 650 bytes per
    point without ``voxel_size`` and about 350 bytes per point of the scan
    with ``voxel_size=0.015``, on top of the input scene.  Measured with
    ``benchmarks/scale.py`` on a 5M-point scan (four simulated office rooms
    of 1.25M points side by side), ``n_jobs=2``: peak RSS 2.5 GB in 30 s
    with the README's settings and 4.0 GB in 93 s with the defaults, the
    input scan (0.76 GB) included; before the search was chunked, 4.4 GB
    and 9.5 GB.  The knobs: ``voxel_size`` bounds the density, hence the
    points searched and the pairs per point (they grow as ``(radius /
    voxel_size) ** 2``); ``chunk_size`` bounds a block's working memory; a
    smaller ``radius`` has fewer pairs.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.pointcloud import SceneSegmenter
    >>> rng = np.random.default_rng(0)
    >>> floor = np.c_[rng.uniform(0, 1, (4000, 2)), np.zeros(4000)]
    >>> wall = np.c_[rng.uniform(0, 1, 4000), np.zeros(4000), rng.uniform(0, 1, 4000)]
    >>> scene = Scene(np.r_[floor, wall] + rng.normal(0, 0.002, (8000, 3)))
    >>> out = SceneSegmenter().fit_transform([scene])
    >>> int(out[0].segments.max()) + 1
    2
    """

    _parameter_constraints = {
        "radius": [Interval(Real, 0, None, closed="neither")],
        "angle_threshold": [Interval(Real, 0, 90, closed="right")],
        "distance_threshold": [Interval(Real, 0, None, closed="neither")],
        "min_size": [Interval(Integral, 1, None, closed="left")],
        "voxel_size": [Interval(Real, 0, None, closed="neither"), None],
        "normal_neighbors": [Interval(Integral, MIN_POINTS, None, closed="left")],
        "color_threshold": [Interval(Real, 0, None, closed="neither"), None],
        "chunk_size": [Interval(Integral, 1, None, closed="left"), None],
        "n_jobs": N_JOBS,
        "verbose": ["verbose"],
    }

    def __init__(self, *, radius=0.03, angle_threshold=15, distance_threshold=0.01,
                 min_size=50, voxel_size=None, normal_neighbors=30, color_threshold=None,
                 chunk_size=100_000, n_jobs=None, verbose=0):
        self.radius = radius
        self.angle_threshold = angle_threshold
        self.distance_threshold = distance_threshold
        self.min_size = min_size
        self.voxel_size = voxel_size
        self.normal_neighbors = normal_neighbors
        self.color_threshold = color_threshold
        self.chunk_size = chunk_size
        self.n_jobs = n_jobs
        self.verbose = verbose

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # X is a list of Scene
        tags.input_tags.sparse = False
        tags.target_tags.required = False  # y is ignored
        tags.transformer_tags.preserves_dtype = []  # scenes out, not arrays
        tags.requires_fit = False  # stateless: transform works unfitted
        return tags

    def _check_params(self):
        self._validate_params()
        if self.voxel_size is not None and self.voxel_size >= self.radius:
            raise ValueError(f"voxel_size={self.voxel_size} must be smaller than "
                             f"radius={self.radius}, or voxels have no neighbours")

    def fit(self, X, y=None):
        """Validate the parameters (the segmenter learns nothing).

        Parameters
        ----------
        X : list of Scene
        y : None
            Ignored.

        Returns
        -------
        self : SceneSegmenter
        """
        self._check_params()
        _check_scenes(X)
        self.is_fitted_ = True
        return self

    def transform(self, X):
        """Segment every scene.

        Parameters
        ----------
        X : list of Scene

        Returns
        -------
        scenes : list of Scene
            Copies of the scenes with ``segments`` set (``-1`` for points in
            segments smaller than ``min_size``) and, where they were missing,
            ``normals``.
        """
        self._check_params()
        scenes = _check_scenes(X)
        n_jobs = effective_n_jobs(self.n_jobs)
        t0 = time.perf_counter()
        with progress(self.verbose, desc="segmenting scenes", total=len(scenes)) as bar:
            if len(scenes) > 1 and n_jobs > 1:  # scenes in parallel, one thread each
                out = map_items(self._segment, [(s, 1) for s in scenes], n_jobs=self.n_jobs,
                                bar=bar)
            else:
                out = []
                for s in scenes:
                    out.append(self._segment(s, n_jobs))
                    bar.update(1)
        if self.verbose:
            log(_logger, self.verbose, 1, "SceneSegmenter: %d scenes, %d segments in %.2f s",
                len(out), sum(int(s.segments.max()) + 1 for s in out),
                time.perf_counter() - t0)
        return out

    def _segment(self, scene, workers):
        points = scene.points
        view = _view_vectors(scene)
        given = None if scene.normals is None else _unit(scene.normals)
        if self.voxel_size is None:
            inverse, pts, weights, vview = None, points, None, view
        else:  # segment the voxel centroids
            inverse, pts, weights, first = _voxelize(points, float(self.voxel_size))
            vview = _per_voxel_sum(inverse, view, len(pts))
            if given is not None:  # align signs within a voxel, then average
                ref = given[first][inverse]
                sign = np.where(np.einsum("ij,ij->i", given, ref) < 0, -1.0, 1.0)
                given = _unit(_per_voxel_sum(inverse, given * sign[:, None], len(pts)))

        # work in the k-d tree's leaf order: neighbours are then close in
        # memory, which makes the gathers over neighbours several times faster
        order = cKDTree(pts).indices
        pts_s = pts[order]
        tree = cKDTree(pts_s)
        if given is not None:
            nrm_s, anchors = given[order], pts_s
        else:
            nrm_s, anchors = _pca_normals(pts_s, tree, self.normal_neighbors,
                                          float(self.radius), workers)
            nrm_s = _orient(nrm_s, vview[order])
        cos_t = float(np.cos(np.deg2rad(self.angle_threshold)))
        colors = None
        if self.color_threshold is not None and scene.has_colors:
            colors = scene.colors if inverse is None else (
                _per_voxel_sum(inverse, scene.colors, len(pts)) / weights[:, None])
            colors = colors[order].astype(np.float32)
        seg_s = _components(pts_s, nrm_s, anchors, tree, float(self.radius), cos_t,
                            float(self.distance_threshold), self.chunk_size, workers,
                            colors, self.color_threshold)
        seg = np.empty_like(seg_s)
        seg[order] = seg_s
        seg = _relabel(seg, weights, self.min_size)

        changes = {"segments": seg if inverse is None else seg[inverse]}
        if given is None:
            nrm = np.empty_like(nrm_s)
            nrm[order] = nrm_s
            changes["normals"] = nrm if inverse is None else nrm[inverse]
        return scene.replace(**changes)


# ----------------------------------------------------------------------------
# agreement with ground truth
# ----------------------------------------------------------------------------
def _segment_label_counts(scene):
    """Per segment: majority label code, its count and the labelled count."""
    if scene.segments is None:
        raise ValueError("the scene has no segments; run SceneSegmenter first")
    if scene.labels is None:
        raise ValueError("the scene has no labels")
    seg = scene.segments
    n_seg = int(seg.max()) + 1 if len(seg) else 0
    mask = scene.labelled & (seg >= 0)
    labels = scene.labels[mask]
    # unique without return_inverse hashes; sorting millions of strings is slow
    classes = np.unique(labels)
    code = np.searchsorted(classes, labels)
    K = max(len(classes), 1)
    pair = seg[mask] * K + code
    if n_seg * K <= 4 * len(pair) + 1024:  # a dense table is cheaper than a sort
        count = np.bincount(pair, minlength=n_seg * K)
        upair = np.flatnonzero(count)
        count = count[upair]
    else:
        upair, count = np.unique(pair, return_counts=True)
    pseg, pcode = np.divmod(upair, K)
    # majority per segment: largest count, ties to the first class in sort order
    order = np.lexsort((pcode, -count, pseg))
    first = np.ones(len(order), bool)
    first[1:] = pseg[order][1:] != pseg[order][:-1]
    best = order[first]
    major = np.full(n_seg, -1, np.int64)
    major[pseg[best]] = pcode[best]
    top = np.zeros(n_seg)
    top[pseg[best]] = count[best]
    total = np.bincount(seg[mask], minlength=n_seg).astype(float)
    return classes, major, top, total


def segment_labels(scene, return_purity=False):
    """Majority ground-truth label of every segment.

    Unlabelled points (``""`` for string labels, ``-1`` for integer ones)
    and points in no segment are ignored.  Ties go to the label that sorts
    first.

    Parameters
    ----------
    scene : Scene
        With ``segments`` and ``labels``.
    return_purity : bool, default=False
        Also return the purity of every segment: the share of its labelled
        points that carry the majority label (NaN for a segment with no
        labelled point).

    Returns
    -------
    labels : ndarray of shape (n_segments,)
        Indexed by segment id ``0..S-1`` (``S = segments.max() + 1``); ``""``
        or ``-1`` for segments without a labelled point.
    purity : ndarray of shape (n_segments,)
        Only with ``return_purity=True``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.pointcloud import segment_labels
    >>> s = Scene(np.zeros((5, 3)), segments=[0, 0, 0, 1, -1],
    ...           labels=["wall", "wall", "floor", "", "floor"])
    >>> labels, purity = segment_labels(s, return_purity=True)
    >>> labels.tolist(), purity.round(2).tolist()
    (['wall', ''], [0.67, nan])
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    classes, major, top, total = _segment_label_counts(scene)
    if scene.labels.dtype.kind in "US":
        out = np.full(len(major), "", dtype=scene.labels.dtype)
    else:
        out = np.full(len(major), -1, dtype=scene.labels.dtype)
    has = major >= 0
    out[has] = classes[major[has]]
    if not return_purity:
        return out
    with np.errstate(invalid="ignore", divide="ignore"):
        purity = np.where(total > 0, top / np.where(total > 0, total, 1), np.nan)
    return out, purity


def segment_purity(scene):
    """Point-weighted mean purity of the labelled segments.

    The share of the labelled, segmented points whose label is the majority
    label of their segment (points in no segment and unlabelled points are
    left out).

    Parameters
    ----------
    scene : Scene
        With ``segments`` and ``labels``.

    Returns
    -------
    purity : float
        In ``[0, 1]``; NaN when no segmented point is labelled.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene
    >>> from sklearn_scenecrf.pointcloud import segment_purity
    >>> s = Scene(np.zeros((4, 3)), segments=[0, 0, 0, 1], labels=[1, 1, 2, 2])
    >>> round(segment_purity(s), 2)
    0.75
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    _, _, top, total = _segment_label_counts(scene)
    n = total.sum()
    return float(top.sum() / n) if n > 0 else float("nan")
