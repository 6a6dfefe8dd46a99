"""Over-segmentation of point-cloud scenes into smooth, continuous surfaces.

The paper (Koppula et al. 2011, Sec. III) over-segments each stitched point
cloud "based on smoothness (i.e., difference in the local surface normals)
and continuity of surfaces (i.e., distance between the points)"; the
segments are the atomic units that the MRF labels.  :class:`SceneSegmenter`
implements that criterion as connected components of a radius graph whose
edges join points with similar normals that lie near each other's tangent
plane.  :func:`segment_labels` and :func:`segment_purity` measure how well
segments agree with ground-truth point labels.

Two implementations give the same segments: numba kernels over a grid of
cells (the pairs within the radius found again from cell columns, a few
blocks of them held at a time), and, where numba does not import, numpy and
scipy over k-d trees (the reference the tests compare the kernels with).
"""

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from joblib import effective_n_jobs
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils._param_validation import Interval, StrOptions

from ..utils._checks import AXES, N_JOBS
from ..utils._numba import compile_kernels, import_numba
from ..utils._progress import VerboseDefaultMixin, log, map_items, progress
from ..utils._tags import scene_tags
from ..utils._voxels import voxel_keys
from ._gravity import _align
from ._organised import _find, _grid_segments, _smallest_eigenvector  # shared with it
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
def _pca_normals(points, tree, k, radius, workers, grid=None):
    """Normals by PCA over the ``k`` nearest neighbours within ``radius``.

    Returns the unit normals (unoriented) and the centroids of the
    neighbourhoods (the points the tangent planes pass through), both of
    shape ``(n, 3)``.  The neighbours come from ``grid`` (:func:`_grid` of
    the points and ``radius``; made here when the compiled kernels are
    available and none is given, see :func:`_grid_normals`), else from
    ``tree`` (a k-d tree of the points, or ``None`` to build one); both find
    the same neighbours in the same order (nearest first), so the normals
    are the same.
    """
    n = len(points)
    k = int(min(k, n))
    if grid is None and _compiled():
        grid = _grid(points, radius)
    if grid is not None:
        normals, centroids = np.empty((n, 3)), np.empty((n, 3))
        normals[grid.perm], centroids[grid.perm] = _grid_normals(grid, k, radius, workers)
        return normals, centroids
    if tree is None:
        tree = cKDTree(points)
    p32 = points.astype(np.float32)
    normals, centroids = np.empty((n, 3)), np.empty((n, 3))

    def chunk(lo):
        hi = min(lo + _CHUNK, n)
        dist, idx = tree.query(points[lo:hi], k=k, distance_upper_bound=radius)
        # a missing neighbour is the point itself with weight 0; offsets from
        # the query point keep float32 precise
        found = np.isfinite(dist)
        idx = np.where(found, idx, np.arange(lo, hi)[:, None])
        h = np.empty((hi - lo, k, 4), np.float32)
        h[..., :3] = np.take(p32, idx, axis=0) - p32[lo:hi, None, :]
        h[..., 3] = found
        normals[lo:hi], centroids[lo:hi] = _pca_of_rows(h, points[lo:hi])

    _in_chunks(chunk, range(0, n, _CHUNK), workers)
    return normals, centroids


def _pca_of_rows(h, points):
    """Normals and centroids from rows of neighbour offsets (see :func:`_pca_normals`)."""
    m = np.matmul(h.transpose(0, 2, 1), h).astype(np.float64)  # sums in one go
    cnt = m[:, 3, 3]
    mean = m[:, :3, 3] / cnt[:, None]
    cov = m[:, :3, :3] / cnt[:, None, None] - mean[:, :, None] * mean[:, None, :]
    return (_smallest_eigenvector(cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1],
                                  cov[:, 1, 2], cov[:, 2, 2]),
            points + mean)


def _in_chunks(chunk, items, workers):
    """``chunk(item)`` for every item, in ``workers`` threads (they release the GIL)."""
    items = list(items)
    if workers > 1 and len(items) > 1:
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(chunk, items))
    else:
        for item in items:
            chunk(item)


def _grid_normals(grid, k, radius, workers):
    """:func:`_pca_normals` of ``grid.points``, in their order, by :func:`_knn_kernel`."""
    n = len(grid.perm)
    c32 = grid.points.astype(np.float32)
    normals, centroids = np.empty((n, 3)), np.empty((n, 3))
    local = threading.local()  # a buffer of rows per thread, used again

    def chunk(span):
        c0, c1 = span
        lo, hi = grid.start[c0], grid.start[c1]
        h = getattr(local, "h", None)
        if h is None or len(h) < hi - lo:
            h = local.h = np.empty((hi - lo, k, 4), np.float32)
        h = h[:hi - lo]
        _knn_kernel(c0, c1, grid.keys, grid.start, grid.offs, grid.points, c32,
                    radius * radius, grid.origin, grid.size, grid.axes, grid.most, h)
        normals[lo:hi], centroids[lo:hi] = _pca_of_rows(h, grid.points[lo:hi])

    # chunks of whole cells, of about _BLOCK points (small rows: few pages)
    bounds = np.r_[np.unique(np.searchsorted(grid.start, np.arange(0, n, _BLOCK))),
                   len(grid.keys)]
    _in_chunks(chunk, zip(bounds[:-1], bounds[1:]), workers)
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


def _view_sums(scene, inverse, n_out):
    """:func:`_view_vectors` summed per ``inverse`` (as :func:`_per_voxel_sum`), compiled.

    ``inverse`` None: one row per point.  The same sums, in the same order,
    without the arrays of the points' view vectors.
    """
    p = scene.points
    centroid = p.mean(axis=0)
    fallback = np.array([centroid[0], centroid[1], p[:, 2].max() + 1.0])
    if scene.camera_index is not None and scene.cameras is not None:
        cam = scene.camera_index
        origins = np.ascontiguousarray(scene.cameras[:, :3, 3], dtype=np.float64)
    else:
        cam, origins = np.full(1, -1, np.int64), np.zeros((1, 3))
    out = np.zeros((n_out, 3))
    _view_kernel(p, cam, len(cam) == len(p), origins, fallback,
                 np.zeros(1, np.int64) if inverse is None else inverse, inverse is not None,
                 out)
    return out


def _view_kernel(points, cam, has_cam, origins, fallback, inverse, voxels, out):
    for i in range(len(points)):
        c = cam[i] if has_cam else -1
        if c >= 0:
            vx, vy, vz = origins[c, 0], origins[c, 1], origins[c, 2]
        else:
            vx, vy, vz = fallback[0], fallback[1], fallback[2]
        dx = vx - points[i, 0]
        dy = vy - points[i, 1]
        dz = vz - points[i, 2]
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        if not norm > 0:
            norm = 1.0
        o = inverse[i] if voxels else i
        out[o, 0] += dx / norm
        out[o, 1] += dy / norm
        out[o, 2] += dz / norm


def _orient(normals, view):
    """Flip the normals that point away from their view vectors."""
    flip = np.einsum("ij,ij->i", normals, view) < 0
    normals[flip] *= -1
    return normals


def _dot3(a, b):
    """Row-wise dot products of the first 3 columns, summed left to right.

    Written out rather than through :func:`numpy.einsum`, whose order of
    summation depends on the platform, so that the compiled kernels, which
    sum in this order, give the same bits.
    """
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _unit(v):
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(norm > 0, norm, 1.0)


def _voxelize(points, voxel_size):
    """Voxel of every point; the voxels' centroids, point counts, first points.

    Voxels in the order of their keys (:func:`~sklearn_scenecrf.utils._voxels.voxel_keys`);
    the compiled kernels give the same arrays as numpy's ``unique`` and
    ``bincount``.
    """
    if _compiled():
        lo = points.min(axis=0)
        dims = np.floor((points.max(axis=0) - lo) / voxel_size) + 1
        if np.all(np.isfinite(dims)) and np.prod(dims) < 2.0 ** 62:
            keys = np.empty(len(points), np.int64)
            _voxel_keys_kernel(points, lo, voxel_size, dims.astype(np.int64), keys)
            perm = np.argsort(keys, kind="stable")
            inverse = np.empty(len(points), np.int64)
            n_vox = _voxel_kernel(keys, perm, inverse)
            first, counts, sums = (np.empty(n_vox, np.int64), np.zeros(n_vox, np.int64),
                                   np.zeros((n_vox, 3)))
            _voxel_sums_kernel(perm, inverse, points, first, counts, sums)
            return inverse, sums / counts[:, None], counts, first
    keys = voxel_keys(points, voxel_size)
    _, first, inverse, counts = np.unique(keys, return_index=True, return_inverse=True,
                                          return_counts=True)
    inverse = inverse.reshape(-1)
    centroids = np.stack([np.bincount(inverse, weights=points[:, d]) for d in range(3)],
                         axis=1) / counts[:, None]
    return inverse, centroids, counts, first


def _voxel_keys_kernel(points, lo, size, dims, keys):
    """:func:`~sklearn_scenecrf.utils._voxels.voxel_keys` (a grid that fits one int64)."""
    for i in range(len(points)):
        k = 0
        for d in range(3):
            k = k * dims[d] + np.int64(np.floor((points[i, d] - lo[d]) / size))
        keys[i] = k


def _voxel_kernel(keys, perm, inverse):
    """The voxel of every point (``perm`` sorts ``keys`` stably); the number of voxels."""
    v = -1
    for t in range(len(perm)):
        i = perm[t]
        if t == 0 or keys[i] != keys[perm[t - 1]]:
            v += 1
        inverse[i] = v
    return v + 1


def _voxel_sums_kernel(perm, inverse, points, first, counts, sums):
    """Per voxel: its first point and its count (as ``numpy.unique`` gives them), and
    the sums of its points, added in the points' order (as ``numpy.bincount`` does)."""
    for t in range(len(perm)):
        i = perm[t]
        v = inverse[i]
        if counts[v] == 0:
            first[v] = i
        counts[v] += 1
    for i in range(len(points)):
        for d in range(3):
            sums[inverse[i], d] += points[i, d]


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
        # float32 throughout: the thresholds are compared as float32 too
        ok[start:start + _PAIR_CHUNK] = (
            (np.abs(_dot3(a, b)) >= np.float32(cos_threshold))
            & (np.abs(_dot3(a, d)) <= np.float32(distance_threshold))
            & (np.abs(_dot3(b, d)) <= np.float32(distance_threshold)))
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
        off = np.abs(_dot3(normals[q], points[p] - anchors[q]))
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
        return pairs[_dot3(d, d) <= np.float32(color_threshold ** 2)]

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
    # 1. a non-core point next to core points takes the segment of the core
    #    point on whose tangent plane it lies best (creases: the face it is on)
    seg = np.where(core, comp, -1)
    has = best_q >= 0
    seg[has] = comp[best_q[has]]
    return _attach_rest(points, seg, np.concatenate(rest))


def _attach_rest(points, seg, rest):
    """Steps 2 and 3 of :func:`_components`: the points without a segment yet.

    ``seg`` has the segments of the core points and of the points they
    claimed (``-1`` elsewhere); ``rest`` holds at least the linked pairs with
    an end not in a segment (others are dropped here).  Each point without a
    segment joins the nearest point with one along these links (multi-source
    Dijkstra, pairs in one order so that ties break alike), and points that
    reach none form components of their own, with ids above ``n``.
    """
    n = len(seg)
    done = seg >= 0
    if done.all():
        return seg
    rest = _unfinished(rest, done).astype(np.int64)
    rest = rest[np.lexsort((rest[:, 1], rest[:, 0]))]
    if done.any() and len(rest):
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


# ----------------------------------------------------------------------------
# the compiled path: a grid of cells instead of k-d trees, few pairs held
# ----------------------------------------------------------------------------
#: Use the compiled kernels where numba imports (tests switch it off to run
#: the numpy path on the same scenes).
_USE_COMPILED = True

#: Most points per block of the compiled sweep over the pairs (see
#: :func:`_components_compiled`; ``chunk_size`` may ask for fewer), and per
#: chunk of the compiled normals: the pairs of a few blocks are held at once.
_BLOCK = 8192

#: Entries of a buffer of kept pairs, and of the buffer of links left (tests
#: make them tiny, so that the kernels stop and resume often).
_ROOM = 1 << 20

_KERNEL_NAMES = (
    "_find", "_union", "_columns", "_sort_below", "_gap", "_pca_row", "_linked", "_heap_up",
    "_heap_pop", "_extent_kernel", "_most_kernel", "_knn_kernel", "_pairs_kernel",
    "_attach_kernel", "_rest_kernel", "_roots_kernel", "_links_kernel", "_dijkstra_kernel",
    "_left_kernel", "_view_kernel", "_voxel_keys_kernel", "_voxel_kernel", "_voxel_sums_kernel",
    "_factorize_kernel")
_loaded = False
_lock = threading.Lock()


def _compiled():
    """Whether the compiled path runs: numba imports and :data:`_USE_COMPILED`.

    The first call makes every kernel a numba function (``cache=True,
    nogil=True``; compiled on first use, cached on disk), all at once so that
    kernels calling kernels see numba functions.
    """
    global _loaded
    if not _loaded:
        with _lock:
            if not _loaded:
                compile_kernels(globals(), _KERNEL_NAMES)  # (_find is _organised's)
                _loaded = True
    return _USE_COMPILED and import_numba() is not None


class _Grid(NamedTuple):
    """Cubic cells of half the radius over points, for the compiled kernels.

    ``perm`` lists the points cell by cell, cells in the order of their keys
    (by the longest axis, then the next); the kernels work on these
    *positions*.
    Cell ``c`` has key ``keys[c]`` and holds positions ``start[c]:start[c +
    1]``; ``points`` are the coordinates in ``perm`` order.  The cells within
    two of a cell along every axis form 25 *columns* (the cells of one
    offset along the first two axes, 5 consecutive keys, so consecutive
    positions): a
    kernel finds the first cell with a key of at least ``keys[c] + offs[j]``
    (:func:`_columns`) to bound them.  ``most`` is the largest number of
    points in the 25 columns of a cell; the cells have edge ``size`` from
    the corner ``origin``, and the keys take the axes in the order ``axes``.
    """

    perm: np.ndarray
    keys: np.ndarray
    start: np.ndarray
    offs: np.ndarray
    points: np.ndarray
    most: int
    origin: np.ndarray
    size: float
    axes: np.ndarray


#: Layout of ``_Grid.offs``: the 25 columns (offsets ``dx, dy`` of -2..2 along
#: the first two axes, ``j = 5 (dx + 2) + dy + 2``) from their first cell
#: (offset -2 along the third), then to their last (+2), then the 9 inner
#: columns (``dx, dy`` of -1..1, in the same order) from -1 and to +1.
_COL_LO, _COL_HI, _IN_LO, _IN_HI = 0, 25, 50, 59
_INNER = np.array([5 * (dx + 2) + dy + 2 for dx in (-1, 0, 1) for dy in (-1, 0, 1)])


def _grid(points, radius):
    """A :class:`_Grid` with cells a hair wider than ``radius / 2``, or None.

    Two points within ``radius`` of each other lie at most two cells apart
    along every axis.  None when the cells' keys do not fit one int64 (more
    than about ``2 ** 20`` cells a side).
    """
    n = len(points)
    origin, size = points.min(axis=0), radius / 2 * (1 + 1e-6)
    top = np.floor((points.max(axis=0) - origin) / size)
    dims = top + 5  # two spare cells on either side: offsets never wrap
    if not np.all(np.isfinite(dims)) or np.prod(dims) >= 2.0 ** 62:
        return None
    # the longest axis first: the fewer points a cell of it holds, the fewer
    # pairs the sweep of :func:`_components_compiled` holds at once
    axes = np.argsort(-dims, kind="stable")
    dims = dims[axes].astype(np.int64)
    key = np.empty(n, np.int64)
    _extent_kernel(points, origin, size, axes, dims, key)
    perm = np.argsort(key, kind="stable")
    skey = key[perm]
    first = np.flatnonzero(np.r_[True, skey[1:] != skey[:-1]])
    keys = skey[first]
    start = np.r_[first, n].astype(np.int64)
    col = np.array([(dx * dims[1] + dy) * dims[2] for dx in range(-2, 3)
                    for dy in range(-2, 3)])
    offs = np.r_[col - 2, col + 3, col[_INNER] - 1, col[_INNER] + 2].astype(np.int64)
    most = int(_most_kernel(keys, start, offs))
    return _Grid(perm, keys, start, offs, np.ascontiguousarray(points[perm]), most, origin,
                 size, axes.astype(np.int64))


def _extent_kernel(points, origin, size, axes, dims, key):
    """The key of every point's cell, axes in the order ``axes`` (as :func:`_grid`)."""
    for i in range(len(points)):
        k = 0
        for t in range(3):
            d = axes[t]
            k = k * dims[t] + np.int64(np.floor((points[i, d] - origin[d]) / size)) + 2
        key[i] = k


def _most_kernel(keys, start, offs):
    """The most points in the 25 columns of a cell."""
    ptr = np.full(len(offs), -1, np.int64)
    bound = np.empty(len(offs), np.int64)
    most = 0
    for c in range(len(keys)):
        _columns(c, keys, start, offs, ptr, bound)
        m = 0
        for j in range(25):
            m += bound[_COL_HI + j] - bound[_COL_LO + j]
        most = max(most, m)
    return most


def _columns(c, keys, start, offs, ptr, bound):
    """Position bounds ``bound`` of cell ``c``'s columns (see :class:`_Grid`).

    ``ptr`` holds, per offset, the first cell with a key at least
    ``keys[c'] + offs[j]`` for the previous cell ``c'`` (or ``-1`` at the
    first call): the cells come in increasing order, so each pointer only
    moves forward.
    """
    nc = len(keys)
    for j in range(len(offs)):
        target = keys[c] + offs[j]
        p = ptr[j]
        if p < 0:
            p = np.searchsorted(keys, target)
        while p < nc and keys[p] < target:
            p += 1
        ptr[j] = p
        bound[j] = start[p]


def _union(parent, a, b):
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


def _sort_below(d, ix, m, k, top, od, oi, cnt):
    """The ``k`` smallest of ``d[:m]`` (all in ``[0, top)``), ascending, into ``od``/``oi``.

    ``ix`` goes alongside; ties keep their order (a stable sort).  A counting
    sort into ``2 m`` buckets of equal width (at most ``len(cnt) - 1``), of
    the buckets that hold the ``k`` smallest only, then an insertion sort,
    which has little to do.  Returns how many were sorted (at least
    ``min(k, m)``).
    """
    nb = max(1, min(2 * m, len(cnt) - 1))
    for i in range(nb + 1):
        cnt[i] = 0
    scale = nb / top
    for i in range(m):
        cnt[min(int(d[i] * scale), nb - 1) + 1] += 1
    last = nb  # the buckets before ``last`` hold at least k
    for i in range(nb):
        cnt[i + 1] += cnt[i]
        if cnt[i + 1] >= k and last == nb:
            last = i + 1
    for i in range(m):
        bucket = min(int(d[i] * scale), nb - 1)
        if bucket < last:
            j = cnt[bucket]
            cnt[bucket] = j + 1
            od[j] = d[i]
            oi[j] = ix[i]
    got = cnt[last - 1]  # (the buckets have moved up by one: now their ends)
    for i in range(1, got):
        v, w = od[i], oi[i]
        j = i
        while j > 0 and od[j - 1] > v:
            od[j] = od[j - 1]
            oi[j] = oi[j - 1]
            j -= 1
        od[j] = v
        oi[j] = w
    return got


def _knn_kernel(c0, c1, keys, start, offs, cp, c32, r2, origin, size, axes, most, h):
    """PCA rows of the ``k`` nearest points closer than ``sqrt(r2)``, cells ``c0:c1``.

    The neighbours are those of ``cKDTree.query(k, distance_upper_bound)``:
    nearest first, the point itself included, squared distances summed as
    the k-d tree sums them.  Row ``a - start[c0]`` of ``h`` gets, for
    position ``a``, the float32 offsets of its neighbours (``c32``) and a
    1, or zeros where fewer than ``k`` are found (as :func:`_pca_normals`
    builds them).  The inner columns (the 27 cells around ``a``'s) hold
    every point closer to ``a`` than its distance to their boundary: when
    ``k`` of them are, the other cells are not searched; else only those
    that may hold points closer than the ``k``-th nearest of the inner ones.
    """
    k = h.shape[1]
    dd = np.empty(most)  # the candidates, closer than the radius or the bound
    di = np.empty(most, np.int64)
    od, oi = np.empty(most), np.empty(most, np.int64)  # sorted
    cnt = np.empty(2 * most + 1, np.int64)
    ptr = np.full(len(offs), -1, np.int64)
    bound = np.empty(len(offs), np.int64)
    f = np.empty(3)  # where a lies in its cell, along the grid's axes
    row0 = start[c0]
    for c in range(c0, c1):
        _columns(c, keys, start, offs, ptr, bound)
        for a in range(start[c], start[c + 1]):
            x, y, z = cp[a, 0], cp[a, 1], cp[a, 2]
            g = 2.0  # the distance to the inner columns' boundary, in cells
            for t in range(3):
                d = axes[t]
                ft = (cp[a, d] - origin[d]) / size
                ft -= np.floor(ft)
                f[t] = ft
                g = min(g, ft + 1.0, 2.0 - ft)
            g2 = (g * size * (1 - 1e-9)) ** 2
            m = 0
            mn = 0
            for i in range(9):
                for b in range(bound[_IN_LO + i], bound[_IN_HI + i]):
                    dx = cp[b, 0] - x  # branch-free: write, then count
                    dy = cp[b, 1] - y
                    dz = cp[b, 2] - z
                    d2 = dx * dx + dy * dy + dz * dz
                    dd[m] = d2
                    di[m] = b
                    m += d2 < r2
                    mn += d2 < g2
            top = r2
            if m >= k:
                _sort_below(dd, di, m, k, r2, od, oi, cnt)
                if mn >= k:  # the k nearest are all inner
                    _pca_row(h, a - row0, a, oi, k, c32)
                    continue
                top = od[k - 1]  # no farther point can be among the k nearest
            # the other cells that may hold points closer than top: the outer
            # columns and the outer ends of the inner ones (beyond +-1 cell)
            i = 0
            for j in range(25):
                g0 = _gap(j // 5 - 2, f[0])
                g1 = _gap(j % 5 - 2, f[1])
                inner = i < 9 and j == _INNER[i]
                for part in range(2 if inner else 1):
                    if inner:
                        lo = bound[_COL_LO + j] if part == 0 else bound[_IN_HI + i]
                        hi = bound[_IN_LO + i] if part == 0 else bound[_COL_HI + j]
                        gz = _gap(-2 if part == 0 else 2, f[2])
                    else:
                        lo, hi, gz = bound[_COL_LO + j], bound[_COL_HI + j], 0.0
                    if (g0 * g0 + g1 * g1 + gz * gz) * size * size * (1 - 1e-9) >= top:
                        continue
                    for b in range(lo, hi):
                        dx = cp[b, 0] - x
                        dy = cp[b, 1] - y
                        dz = cp[b, 2] - z
                        d2 = dx * dx + dy * dy + dz * dz
                        dd[m] = d2
                        di[m] = b
                        m += d2 < top
                i += inner
            _sort_below(dd, di, m, k, r2, od, oi, cnt)
            _pca_row(h, a - row0, a, oi, min(k, m), c32)


def _gap(d, f):
    """Distance in cells from a point at ``f`` (in ``[0, 1)``) of its cell to the
    cell ``d`` away along that axis."""
    if d > 0:
        return d - f
    if d < 0:
        return f - d - 1.0
    return 0.0


def _pca_row(h, row, a, nbr, kk, c32):
    """Row ``row`` of :func:`_knn_kernel`: the ``kk`` neighbours ``nbr`` of ``a``."""
    for j in range(h.shape[1]):
        if j < kk:
            b = nbr[j]
            for d in range(3):
                h[row, j, d] = c32[b, d] - c32[a, d]
            h[row, j, 3] = 1.0
        else:
            for d in range(4):
                h[row, j, d] = 0.0


def _linked(feat, a, b, cos_t, dist_t):
    """:func:`_link_test` of one pair (float32 rows and thresholds; symmetric)."""
    a0, a1, a2 = feat[a, 0], feat[a, 1], feat[a, 2]
    b0, b1, b2 = feat[b, 0], feat[b, 1], feat[b, 2]
    d0 = feat[b, 3] - feat[a, 3]
    d1 = feat[b, 4] - feat[a, 4]
    d2 = feat[b, 5] - feat[a, 5]
    return ((abs(a0 * b0 + a1 * b1 + a2 * b2) >= cos_t)
            & (abs(a0 * d0 + a1 * d1 + a2 * d2) <= dist_t)
            & (abs(b0 * d0 + b1 * d1 + b2 * d2) <= dist_t))


def _pairs_kernel(c0, c1, keys, start, offs, cp, feat, col, use_col, r2, col_t, cos_t, dist_t,
                  most, n_all, n_ok, nnb, out):
    """The pairs met from the cells ``c0:c1``, counted and kept.

    A pair is met once, from its first position ``a``: its ends are within
    the radius (the squared distance summed as scipy's k-d tree sums it,
    ``<= r2``) and, with colours, alike (``<= col_t``, float32).  Both ends
    count it in ``n_all`` and, when linked (:func:`_linked`), in ``n_ok``;
    ``out`` gets them in order (``b``, or ``-b - 1`` when linked; ``nnb[a]``
    of them for ``a``).  Returns their number and the cell reached: ``c1``,
    or the first cell whose pairs did not fit (not counted; call again from
    there with more room).
    """
    buf = np.empty(most, np.int64)
    ptr = np.full(len(offs), -1, np.int64)
    bound = np.empty(len(offs), np.int64)
    k = 0
    for c in range(c0, c1):
        _columns(c, keys, start, offs, ptr, bound)
        if k + (start[c + 1] - start[c]) * most > len(out):
            # a bound of the cell's pairs; the exact number when it may not fit
            need = 0
            for a in range(start[c], start[c + 1]):
                need += bound[_COL_HI + 24] - a
            if k + need > len(out):
                return k, c
        for a in range(start[c], start[c + 1]):
            x, y, z = cp[a, 0], cp[a, 1], cp[a, 2]
            ca = a if use_col else 0
            r, gr, bl = col[ca, 0], col[ca, 1], col[ca, 2]
            m = 0
            for j in range(12, 25):  # the own column from a on, the 12 after it
                b0 = a + 1 if j == 12 else bound[_COL_LO + j]
                for b in range(b0, bound[_COL_HI + j]):
                    dx = cp[b, 0] - x  # branch-free: write, then count
                    dy = cp[b, 1] - y
                    dz = cp[b, 2] - z
                    ok = dx * dx + dy * dy + dz * dz <= r2
                    if use_col:
                        e0 = r - col[b, 0]
                        e1 = gr - col[b, 1]
                        e2 = bl - col[b, 2]
                        ok = ok & (e0 * e0 + e1 * e1 + e2 * e2 <= col_t)
                    buf[m] = b
                    m += ok
            nk = 0
            for t in range(m):
                b = buf[t]
                ok = _linked(feat, a, b, cos_t, dist_t)
                nk += ok
                n_all[b] += 1
                n_ok[b] += ok
                out[k + t] = -b - 1 if ok else b
            n_all[a] += m
            n_ok[a] += nk
            nnb[a] = m
            k += m
    return k, c1


def _attach_kernel(lo, hi, nnb, pairs, cp, core, nrm, anc, index, off_t, best_off, best_q,
                   parent):
    """Core links into ``parent`` (union-find), core candidates into the non-core bests.

    Over the pairs :func:`_pairs_kernel` kept for the positions ``lo:hi``: a
    linked pair of core points joins their components; a pair of a core
    point ``q`` and a non-core one ``p`` within ``off_t`` of ``q``'s tangent
    plane (float64, as :func:`_components`) offers ``q`` to ``p``, whose
    ``best_q`` keeps the offer of smallest distance ``best_off``, ties to
    the smallest ``index[q]`` (-1: none yet).
    """
    k = 0
    for a in range(lo, hi):
        ca = core[a]
        for t in range(k, k + nnb[a]):
            e = pairs[t]
            linked = e < 0
            b = -e - 1 if linked else e
            cb = core[b]
            if ca and cb:
                if linked:
                    _union(parent, a, b)
                continue
            if not (ca or cb):
                continue
            q, p = (a, b) if ca else (b, a)
            off = abs(nrm[q, 0] * (cp[p, 0] - anc[q, 0]) + nrm[q, 1] * (cp[p, 1] - anc[q, 1])
                      + nrm[q, 2] * (cp[p, 2] - anc[q, 2]))
            if off <= off_t:
                old = best_q[p]
                if (old < 0 or off < best_off[p]
                        or (off == best_off[p] and index[q] < index[old])):
                    best_off[p] = off
                    best_q[p] = q
        k += nnb[a]


def _rest_kernel(lo, hi, nnb, pairs, cp, done, init_d, init_u, out, n_out):
    """The links of the points not done, over the pairs kept for positions ``lo:hi``.

    Writes into ``out`` the second ends of the linked pairs of two points not
    done (in order; ``n_out[a]`` of them for the first end ``a``) and returns
    their number, the position reached (``hi``, or the first whose pairs
    might not fit) and the pairs read.  A link from a
    point done, ``u``, to one not done, ``v``, offers ``v`` the start
    ``init_d[v]``, ``init_u[v]``: the shortest such link (its length as
    :func:`_attach_rest` measures it), ties to the smallest ``u``.
    """
    k = 0
    j = 0
    for a in range(lo, hi):
        if j + nnb[a] > len(out):
            return j, a, k
        da = done[a]
        for t in range(k, k + nnb[a]):
            e = pairs[t]
            if e >= 0:  # not linked
                continue
            b = -e - 1
            db = done[b]
            if da and db:
                continue
            if da or db:
                u, v = (a, b) if da else (b, a)
                dx = cp[v, 0] - cp[u, 0]
                dy = cp[v, 1] - cp[u, 1]
                dz = cp[v, 2] - cp[u, 2]
                w = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
                if w < init_d[v] or (w == init_d[v] and u < init_u[v]):
                    init_d[v] = w
                    init_u[v] = u
                continue
            out[j] = b
            n_out[a] += 1
            j += 1
        k += nnb[a]
    return j, hi, k


def _roots_kernel(parent):
    out = np.empty(len(parent), np.int64)
    for x in range(len(parent)):
        out[x] = _find(parent, x)
    return out


def _heap_up(hd, hn, where, i, d, v):
    """Put ``(d, v)`` at slot ``i`` of the indexed min-heap and sift it up."""
    while i > 0:
        up = (i - 1) // 2
        if hd[up] <= d:
            break
        hd[i] = hd[up]
        hn[i] = hn[up]
        where[hn[i]] = i
        i = up
    hd[i] = d
    hn[i] = v
    where[v] = i


def _heap_pop(hd, hn, where, size):
    """Remove the smallest entry (read it at ``hd[0], hn[0]`` first); the new size."""
    where[hn[0]] = -1
    size -= 1
    if size == 0:
        return 0
    d, v = hd[size], hn[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and hd[child + 1] < hd[child]:
            child += 1
        if hd[child] >= d:
            break
        hd[i] = hd[child]
        hn[i] = hn[child]
        where[hn[i]] = i
        i = child
    hd[i] = d
    hn[i] = v
    where[v] = i
    return size


def _links_kernel(fwd, n_fwd, fs, bs, back, parent):
    """Both ways of the links ``(a, fwd[fs[a]:fs[a + 1]])`` (``n_fwd[a]`` of them).

    Fills ``fs`` (where each point's links from it start), ``bs`` and
    ``back`` (the links to it) and the union-find ``parent`` of the links'
    components.
    """
    n = len(n_fwd)
    for a in range(n):
        fs[a + 1] = fs[a] + n_fwd[a]
    for t in range(len(fwd)):
        bs[fwd[t] + 1] += 1
    for v in range(n):
        bs[v + 1] += bs[v]
    fill = bs[:-1].copy()
    for a in range(n):
        for t in range(fs[a], fs[a + 1]):
            b = fwd[t]
            back[fill[b]] = a
            fill[b] += 1
            _union(parent, a, b)


def _dijkstra_kernel(seg, fwd, fs, back, bs, cp, init_d, init_u, group, g, size_g, out, dist,
                     where):
    """Step 2 of :func:`_components` for the points of group ``g`` (whole components).

    Every point without a segment (``seg < 0``) takes in ``out`` the segment of
    the nearest point with one along links (multi-source Dijkstra from the
    starts ``init_d``, ``init_u``, lengths ``max(|p - q|, 1e-12)`` as
    :func:`_attach_rest` sums them); ``dist``, ``where`` are shared by the
    groups, which touch disjoint points (``size_g`` of them in group ``g``).
    """
    n = len(seg)
    hd = np.empty(size_g)  # an indexed heap: each point at most once (decrease-key)
    hn = np.empty(size_g, np.int64)
    size = 0
    for v in range(n):
        if init_u[v] >= 0 and group[v] == g:
            out[v] = seg[init_u[v]]
            dist[v] = init_d[v]
            _heap_up(hd, hn, where, size, dist[v], v)
            size += 1
    while size > 0:
        du, u = hd[0], hn[0]
        size = _heap_pop(hd, hn, where, size)
        x, y, z = cp[u, 0], cp[u, 1], cp[u, 2]
        for t in range(fs[u], fs[u + 1] + bs[u + 1] - bs[u]):
            v = fwd[t] if t < fs[u + 1] else back[bs[u] + t - fs[u + 1]]
            dx = x - cp[v, 0]  # the length as for the starts (sign aside)
            dy = y - cp[v, 1]
            dz = z - cp[v, 2]
            nd = du + max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
            if nd < dist[v]:
                dist[v] = nd
                out[v] = out[u]
                if where[v] < 0:
                    _heap_up(hd, hn, where, size, nd, v)
                    size += 1
                else:
                    _heap_up(hd, hn, where, where[v], nd, v)


def _left_kernel(out, fwd, fs):
    """Step 3 of :func:`_components`: ids ``n + root`` for the points no segment reached."""
    n = len(out)
    parent = np.arange(n)
    for a in range(n):
        for t in range(fs[a], fs[a + 1]):
            if out[a] < 0 and out[fwd[t]] < 0:
                _union(parent, a, fwd[t])
    for v in range(n):
        if out[v] < 0:
            out[v] = n + _find(parent, v)


def _spread(seg, fwd, n_fwd, cp, init_d, init_u, workers):
    """Steps 2 and 3 of :func:`_components`, given the links of the points not done.

    The links between points without a segment (``seg < 0``) are ``(a, b)``
    for the ``n_fwd[a]`` ends ``b`` in ``fwd`` of each ``a`` in turn, and
    ``init_d``, ``init_u`` their shortest links to points with one (see
    :func:`_rest_kernel`).  Each point without a segment takes that of the
    nearest point with one along links (:func:`_dijkstra_kernel`, the
    components of the links in ``workers`` groups of about equal size, one
    thread each); the points that reach none get ids ``n + root`` of their
    components.
    """
    n = len(seg)
    fs, bs = np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64)
    back, parent = np.empty(len(fwd), fwd.dtype), np.arange(n, dtype=fwd.dtype)
    _links_kernel(fwd, n_fwd, fs, bs, back, parent)
    root = _roots_kernel(parent)
    group = np.zeros(n, np.int64)
    if workers > 1:  # the 64 largest components to the least loaded group, then in turn
        comps, size = np.unique(root[seg < 0], return_counts=True)
        rank = np.lexsort((comps, -size))
        to = np.arange(len(comps)) % workers
        load = np.zeros(workers, np.int64)
        for c in rank[:64]:
            to[c] = np.argmin(load)
            load[to[c]] += size[c]
        group[comps] = to
        group = group[root]
    out, dist, where = seg.copy(), np.full(n, np.inf), np.full(n, -1, np.int64)
    sizes = np.bincount(group[seg < 0], minlength=workers)
    _in_chunks(lambda g: _dijkstra_kernel(seg, fwd, fs, back, bs, cp, init_d, init_u, group, g,
                                          sizes[g], out, dist, where), range(workers), workers)
    _left_kernel(out, fwd, fs)
    return out


class _Sweep:
    """The state of :func:`_components_compiled`'s sweep over blocks of cells."""

    def __init__(self, grid, common, n, workers, idx):
        self.grid, self.common, self.n, self.idx = grid, common, n, idx
        self.nnb = np.zeros(n, idx)
        self.counts = [(np.zeros(n, idx), np.zeros(n, idx)) for _ in range(workers)]
        self.free, self.lock, self.local, self.ids = [], threading.Lock(), threading.local(), 0
        self.room = _ROOM

    def buffer(self, want):
        with self.lock:
            for i, b in enumerate(self.free):
                if len(b) >= want:
                    return self.free.pop(i)
        return np.empty(max(want, self.room), self.idx)

    def release(self, pieces):
        with self.lock:
            self.free.extend(buf for _, _, buf, _ in pieces)

    def pairs(self, c0, c1):
        """The pairs of the cells ``c0:c1``, counted into this thread's arrays."""
        w = getattr(self.local, "w", None)
        if w is None:
            with self.lock:
                w = self.local.w = self.ids
                self.ids += 1
        start, pieces, want = self.grid.start, [], self.room
        while c0 < c1:
            buf = self.buffer(want)
            m, reached = _pairs_kernel(c0, c1, *self.common, *self.counts[w], self.nnb, buf)
            if reached == c0:  # not one cell fits: room for its most pairs
                self.release([(0, 0, buf, 0)])
                want = (start[c0 + 1] - start[c0]) * self.grid.most
                continue
            pieces.append((start[c0], start[reached], buf, m))
            c0, want = reached, self.room
        return pieces


def _components_compiled(grid, normals, anchors, origin, index, radius, cos_threshold,
                         distance_threshold, workers=1, colors=None, color_threshold=None,
                         block=_BLOCK):
    """:func:`_components` of ``grid.points`` by the compiled kernels, in their order.

    ``normals``, ``anchors`` and ``colors`` are in the grid's order too;
    ``origin`` is the point the float32 anchors are taken from (as
    :func:`_components` takes its first anchor) and ``index[q]`` the rank of
    point ``q`` in :func:`_components`' order (it breaks ties of the best
    core neighbours alike).

    One sweep finds the pairs within ``radius`` block by block (about
    ``block`` points each, in the grid's order, in ``workers`` threads),
    counts them and keeps them only until they are used: once the sweep has
    passed all the partners of a block's points, their core status is known
    and the block's pairs join the core links (union-find) and offer the
    non-core points their core neighbours; once that is done for the
    partners too, the pairs give the links of the points still without a
    segment, which a compiled multi-source Dijkstra follows.  So only the
    pairs of a few blocks are held, in buffers used again.  The same
    segments as :func:`_components` (exact ties of floating-point distances
    aside), whatever ``workers`` and ``block``.
    """
    n = len(grid.perm)
    keys, start, cp = grid.keys, grid.start, grid.points
    feat = np.empty((n, 6), np.float32)  # as np.hstack([...]).astype(np.float32)
    feat[:, :3] = normals
    feat[:, 3:] = anchors - origin
    use_col = colors is not None
    col = (np.ascontiguousarray(colors, dtype=np.float32) if use_col
           else np.zeros((1, 3), np.float32))
    common = (keys, start, grid.offs, cp, feat, col, use_col, float(radius) ** 2,
              np.float32(color_threshold ** 2 if use_col else 0.0),
              np.float32(cos_threshold), np.float32(distance_threshold), grid.most)
    idx = np.int32 if n < 2 ** 31 else np.int64
    # blocks of whole cells; block k's pairs reach no farther than block need[k]
    bcell = np.r_[np.unique(np.searchsorted(start, np.arange(0, n, max(1, block)))),
                  len(keys)]
    bpos = start[bcell]
    n_blocks = len(bcell) - 1
    reach = start[np.searchsorted(keys, keys[bcell[1:] - 1] + grid.offs[_COL_HI + 24])]
    need = np.maximum(np.searchsorted(bpos, reach - 1, side="right") - 1, np.arange(n_blocks))
    lag = int((need - np.arange(n_blocks)).max())
    workers = max(1, min(workers, 4))
    sweep = _Sweep(grid, common, n, workers, idx)

    nrm, anc = np.ascontiguousarray(normals), np.ascontiguousarray(anchors)
    off_t = float(distance_threshold)
    core = np.zeros(n, bool)
    done = np.zeros(n, bool)
    best_off, best_q = np.full(n, np.inf), np.full(n, -1, idx)
    parent = np.arange(n, dtype=idx)
    init_d, init_u = np.full(n, np.inf), np.full(n, -1, idx)
    rest, n_rest, out = [], np.zeros(n, idx), np.empty(max(_ROOM, grid.most), idx)
    pieces, a_next, a_ready, b_next, c_next = {}, 0, 0, 0, 0
    pool = ThreadPoolExecutor(workers) if workers > 1 and n_blocks > 1 else None
    try:
        while c_next < n_blocks:
            # 1. the sweep runs ahead (a few blocks at most: bounded memory)
            while a_next < n_blocks and a_next <= c_next + 2 * lag + workers + 1:
                task = (sweep.pairs, bcell[a_next], bcell[a_next + 1])
                pieces[a_next] = pool.submit(*task) if pool is not None else task[0](*task[1:])
                a_next += 1
            # 2. the core status of the blocks whose pairs have all been met
            target = need[b_next] if b_next < n_blocks else n_blocks - 1
            while a_ready <= target:
                if pool is not None:
                    pieces[a_ready] = pieces[a_ready].result()
                lo, hi = bpos[a_ready], bpos[a_ready + 1]
                n_all = sum(c[0][lo:hi] for c in sweep.counts)
                n_ok = sum(c[1][lo:hi] for c in sweep.counts)
                core[lo:hi] = (n_all > 0) & (n_ok >= CORE_FRACTION * n_all)
                a_ready += 1
            # 3. core links and offers over a block whose partners' status is known
            if b_next < n_blocks:
                for lo, hi, buf, m in pieces[b_next]:
                    _attach_kernel(lo, hi, sweep.nnb, buf[:m], cp, core, nrm, anc, index, off_t,
                                   best_off, best_q, parent)
                lo, hi = bpos[b_next], bpos[b_next + 1]
                done[lo:hi] = core[lo:hi] | (best_q[lo:hi] >= 0)
                b_next += 1
            # 4. the links of the points not done, where the partners' are known
            while c_next < b_next and need[c_next] < b_next:
                for lo, hi, buf, m in pieces[c_next]:
                    pairs = buf[:m]
                    while lo < hi:
                        j, lo, used = _rest_kernel(lo, hi, sweep.nnb, pairs, cp, done, init_d,
                                                   init_u, out, n_rest)
                        rest.append(out[:j].copy())
                        pairs = pairs[used:]
                sweep.release(pieces.pop(c_next))
                c_next += 1
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)

    comp = _roots_kernel(parent)
    seg = np.where(core, comp, -1)
    has = best_q >= 0
    seg[has] = comp[best_q[has]]
    if done.all():
        return seg
    # what the spread does not need goes before it comes: the sweep's buffers
    # and the features, then the pieces of the links once they are one array
    sweep = common = feat = col = pieces = comp = parent = best_off = best_q = None
    links = np.concatenate(rest) if rest else out[:0]
    rest = out = None
    return _spread(seg, links, n_rest, cp, init_d, init_u, workers)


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
        Most points (voxels, with ``voxel_size``) per block of the neighbour
        search.  The radius graph is enumerated one block of consecutive
        points at a time, and each pair is used up as soon as both its ends
        are classified, so the pairs within ``radius`` are never all held
        (see Notes).  The compiled search takes blocks of at most 8,192
        points.  Without numba, blocks of ``chunk_size`` points in k-d tree
        order: a block's working memory is then about ``50 * chunk_size *
        k`` bytes for ``k`` neighbours within ``radius`` per point, and
        ``n_jobs + 1`` blocks are in flight.  ``None``: one block, the whole
        graph at once.  The segments do not depend on it.
    up : "auto", str or array-like of shape (3,), default="z"
        The scans' up direction: the scenes returned are rotated so that it
        is ``+z``, which the height features take as up
        (:func:`~sklearn_scenecrf.pointcloud.align_to_gravity`, after
        segmenting; the segments do not depend on it).  ``"auto"`` estimates
        it for each scene (the normal of the dominant supporting plane, with
        the scene's cameras as a prior:
        :func:`~sklearn_scenecrf.pointcloud.estimate_up`); an axis name
        (``"z"``, ``"-y"``, ...) or a vector gives it.  With ``"z"`` nothing
        is rotated, but a UserWarning says when a scene's geometry puts up
        more than 30 degrees away (a tilted scan, a frame in camera
        coordinates).  ``metadata["gravity_rotation"]`` of each scene
        returned holds the rotation.
    grid : bool, default=True
        Segment a scene that has a pixel grid (``grid_shape``: an organised
        frame, :meth:`Scene.from_rgbd`) on its grid: normals from pixel
        windows and region growing over 8-neighbours with a depth-step test
        (:func:`~sklearn_scenecrf.pointcloud.segment_organised`, with this
        segmenter's ``radius``, ``angle_threshold``, ``distance_threshold``,
        ``min_size`` and ``color_threshold``; ``voxel_size``,
        ``normal_neighbors`` and ``chunk_size`` are not used), which takes a
        fraction of a second for a 640 x 480 frame.  False: every scene as
        a cloud.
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
    The neighbour search (over a grid of cubic cells of half the radius),
    the normals' neighbourhoods, the region growing and the multi-source
    Dijkstra are numba kernels, compiled once and cached on disk.  Without
    numba, numpy and scipy (k-d trees, sparse connected components, scipy's
    Dijkstra) give the same segments and normals, up to exact ties of
    floating-point distances.  The time grows with the number of pairs
    within ``radius``.  With the defaults, creases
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
    5M points: 18 GB as index pairs alone).  They are never held together.
    The compiled search keeps a block's pairs (4 bytes each) only until it
    has passed the partners of the block's points twice (first their core
    status is known, then whether they have a segment), so the pairs of a
    few blocks at a time, in buffers used again; what grows with the
    points is a few hundred bytes per point (voxel, with ``voxel_size``),
    and 4 bytes for each link among the points no core point claims.
    Without numba, per block only the pairs into later blocks wait (those
    across block boundaries), links between core points are merged into
    connected components whenever ``4 * n`` of them are buffered, and of
    the rest only the linked pairs next to points that no core point claims
    are kept.  The knobs: ``voxel_size`` bounds the density, hence the
    points searched and the pairs per point (they grow as ``(radius /
    voxel_size) ** 2``); a smaller ``radius`` has fewer pairs.  Measured
    times and peaks: :ref:`frontend-speed`.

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
        "up": [StrOptions({"auto", *AXES}), "array-like"],
        "grid": ["boolean"],
        "n_jobs": N_JOBS,
        "verbose": ["verbose"],
    }

    def __init__(self, *, radius=0.03, angle_threshold=15, distance_threshold=0.01,
                 min_size=50, voxel_size=None, normal_neighbors=30, color_threshold=None,
                 chunk_size=100_000, up="z", grid=True, n_jobs=None, verbose=0):
        self.radius = radius
        self.angle_threshold = angle_threshold
        self.distance_threshold = distance_threshold
        self.min_size = min_size
        self.voxel_size = voxel_size
        self.normal_neighbors = normal_neighbors
        self.color_threshold = color_threshold
        self.chunk_size = chunk_size
        self.up = up
        self.grid = grid
        self.n_jobs = n_jobs
        self.verbose = verbose

    def __setstate__(self, state):
        # segmenters saved before ``up`` and ``grid`` existed behave as they did
        state = {"up": "z", "grid": True, **state}
        super().__setstate__(state)

    def __sklearn_tags__(self):
        tags = scene_tags(super().__sklearn_tags__())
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
        grid = bool(self.grid and scene.grid_shape is not None)
        if grid:
            seg, nrm = _grid_segments(
                scene, radius=float(self.radius), angle_threshold=float(self.angle_threshold),
                min_size=int(self.min_size), distance_threshold=float(self.distance_threshold),
                color_threshold=self.color_threshold if scene.has_colors else None)
            out = scene.replace(segments=seg, **({} if scene.normals is not None
                                                 else {"normals": nrm}))
        else:
            out = self._segment_cloud(scene, workers)
        up = self.up if isinstance(self.up, str) else np.asarray(self.up, dtype=float)
        aligned = _align(out, up, warn_angle=30.0, stacklevel=2,
                         advice="SceneSegmenter(up='auto') (or up= the right axis) aligns it")
        if scene.normals is None and not grid and aligned.points is not out.points:
            # normals estimated here that no camera saw were turned towards a point
            # above the scene before its up was known: towards the one above it now
            # (the segments do not depend on the normals' signs)
            has = (np.zeros(scene.n_points, bool) if aligned.camera_index is None
                   or aligned.cameras is None else aligned.camera_index >= 0)
            if not has.all():
                normals = aligned.normals.copy()
                free = ~has
                normals[free] = _orient(normals[free], _view_vectors(aligned)[free])
                aligned = aligned.replace(normals=normals)
        return aligned

    def _segment_cloud(self, scene, workers):
        """Segments (and missing normals) of a scene without a grid."""
        points = scene.points
        given = None if scene.normals is None else _unit(scene.normals)
        if self.voxel_size is None:
            inverse, pts, weights = None, points, None
        else:  # segment the voxel centroids
            inverse, pts, weights, first = _voxelize(points, float(self.voxel_size))
            if given is not None:  # align signs within a voxel, then average
                ref = given[first][inverse]
                sign = np.where(np.einsum("ij,ij->i", given, ref) < 0, -1.0, 1.0)
                given = _unit(_per_voxel_sum(inverse, given * sign[:, None], len(pts)))
        # the k-d tree's leaf order: the numpy path works in it (neighbours are
        # then close in memory), and both paths break ties by it
        order = cKDTree(pts).indices
        # the compiled path searches a grid of cells, in the grid's order
        grid = _grid(pts, float(self.radius)) if _compiled() else None
        if grid is None:
            seg, nrm = self._segment_numpy(scene, pts, inverse, weights, given, order, workers)
        else:
            seg, nrm = self._segment_grid(scene, grid, inverse, weights, given, order, workers)
        seg = _relabel(seg, weights, self.min_size)
        changes = {"segments": seg if inverse is None else seg[inverse]}
        if given is None:
            changes["normals"] = nrm if inverse is None else nrm[inverse]
        return scene.replace(**changes)

    def _colors(self, scene, inverse, weights, n):
        """The scan's colours (voxel means) as float32, or None when not used."""
        if self.color_threshold is None or not scene.has_colors:
            return None
        return (scene.colors if inverse is None else
                _per_voxel_sum(inverse, scene.colors, n) / weights[:, None])

    def _segment_grid(self, scene, grid, inverse, weights, given, order, workers):
        """Segments and (estimated) normals of the points by the compiled kernels."""
        perm = grid.perm
        n = len(perm)
        if given is not None:
            nrm, anchors = given[perm], grid.points
        else:
            nrm, anchors = _grid_normals(grid, int(min(self.normal_neighbors, n)),
                                         float(self.radius), workers)
            nrm = _orient(nrm, _view_sums(scene, inverse, n)[perm])
        rank = np.empty(n, np.int64)  # the points' places in the k-d tree order
        rank[order] = np.arange(n)
        index = rank[perm]
        colors = self._colors(scene, inverse, weights, n)
        seg_g = _components_compiled(
            grid, nrm, anchors, anchors[np.argmin(index)], index, float(self.radius),
            float(np.cos(np.deg2rad(self.angle_threshold))), float(self.distance_threshold),
            workers, None if colors is None else colors[perm].astype(np.float32),
            self.color_threshold, n if self.chunk_size is None else min(self.chunk_size, _BLOCK))
        seg = np.empty_like(seg_g)
        seg[perm] = seg_g
        if given is not None:
            return seg, None
        out = np.empty_like(nrm)
        out[perm] = nrm
        return seg, out

    def _segment_numpy(self, scene, pts, inverse, weights, given, order, workers):
        """Segments and (estimated) normals of the points, numpy only (no numba)."""
        view = _view_vectors(scene)
        vview = view if inverse is None else _per_voxel_sum(inverse, view, len(pts))
        pts_s = pts[order]
        tree = cKDTree(pts_s)
        if given is not None:
            nrm_s, anchors = given[order], pts_s
        else:
            nrm_s, anchors = _pca_normals(pts_s, tree, self.normal_neighbors,
                                          float(self.radius), workers)
            nrm_s = _orient(nrm_s, vview[order])
        colors = self._colors(scene, inverse, weights, len(pts))
        seg_s = _components(pts_s, nrm_s, anchors, tree, float(self.radius),
                            float(np.cos(np.deg2rad(self.angle_threshold))),
                            float(self.distance_threshold), self.chunk_size, workers,
                            None if colors is None else colors[order].astype(np.float32),
                            self.color_threshold)
        seg = np.empty_like(seg_s)
        seg[order] = seg_s
        if given is not None:
            return seg, None
        nrm = np.empty_like(nrm_s)
        nrm[order] = nrm_s
        return seg, nrm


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
    classes, code = _label_codes(scene.labels[mask])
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


def _label_codes(labels):
    """The sorted distinct labels and each label's index among them."""
    if labels.dtype.kind == "U" and labels.ndim == 1 and len(labels) and _compiled():
        # the code points of each string as a row; a small hash table of rows
        rows = np.ascontiguousarray(labels).view(np.uint32).reshape(len(labels), -1)
        code, first = np.empty(len(labels), np.int64), np.empty(4096, np.int64)
        n_cls = _factorize_kernel(rows, np.full(8192, -1, np.int64), first, code)
        if n_cls >= 0:
            classes = labels[first[:n_cls]]
            order = np.argsort(classes, kind="stable")
            rank = np.empty(n_cls, np.int64)
            rank[order] = np.arange(n_cls)
            return classes[order], rank[code]
    # unique without return_inverse hashes; sorting millions of strings is slow
    classes = np.unique(labels)
    return classes, np.searchsorted(classes, labels)


def _factorize_kernel(rows, table, first, code):
    """Index of each distinct row (in order of first occurrence) into ``code``.

    ``first`` gets the first occurrence of each; ``table`` is an open-addressing
    hash table (-1: empty) with room for ``len(first)`` distinct rows.  Returns
    their number, or -1 when there are more.
    """
    mask = len(table) - 1
    n_cls = 0
    for i in range(len(rows)):
        if i > 0 and code[i - 1] >= 0:  # runs of one label are common
            j = first[code[i - 1]]
            same = True
            for t in range(rows.shape[1]):
                if rows[j, t] != rows[i, t]:
                    same = False
                    break
            if same:
                code[i] = code[i - 1]
                continue
        h = np.uint64(1469598103934665603)
        for t in range(rows.shape[1]):
            h = (h ^ np.uint64(rows[i, t])) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(mask))
        while True:
            c = table[slot]
            if c < 0:
                if n_cls == len(first):
                    return -1
                table[slot] = n_cls
                first[n_cls] = i
                code[i] = n_cls
                n_cls += 1
                break
            j = first[c]
            same = True
            for t in range(rows.shape[1]):
                if rows[j, t] != rows[i, t]:
                    same = False
                    break
            if same:
                code[i] = c
                break
            slot = (slot + 1) & mask
    return n_cls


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
