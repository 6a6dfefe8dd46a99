"""The joint feature map Psi(x, y) of the paper's Eq. 2 and its class-pair sets.

Weights are one flat vector laid out as blocks: the node block ``(K, d_n)``
first, then for every edge-feature type ``t`` a block ``(|T_t|, d_t)`` with one
weight vector per class pair ``(l, k)`` in ``T_t``.  A constant feature is
appended to the node features and to every edge-feature block, so each
potential has an offset (class priors, and label co-occurrence terms).
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._energy import Energy, canonical_edges

__all__ = ["PotentialBlock", "JointFeatureMap", "class_pair_mask", "POTENTIALS", "PAIR_SETS"]

POTENTIALS = ("parsimonious", "associative", "non_associative", "node_only")
PAIR_SETS = ("associative", "non_associative", "object_associative")


def class_pair_mask(kind, n_classes, object_parts=None):
    """Boolean (K, K) matrix of the class pairs ``T_t`` a feature type is used on.

    Parameters
    ----------
    kind : {"associative", "non_associative", "object_associative"}
        ``{(k, k)}``, all ``K**2`` ordered pairs, or the pairs of parts of one
        object (which include ``(k, k)`` for every class).
    n_classes : int
        ``K``.
    object_parts : list of list of int, default=None
        Class indices of the parts of each object (object-associative only).

    Returns
    -------
    mask : ndarray of shape (n_classes, n_classes), bool
        ``mask[l, k]``: the pair (segment ``i`` is ``l``, segment ``j`` is
        ``k``) has its own weights.

    Examples
    --------
    >>> from sklearn_scenecrf.crf import class_pair_mask
    >>> class_pair_mask("object_associative", 3, object_parts=[[0, 1]]).astype(int)
    array([[1, 1, 0],
           [1, 1, 0],
           [0, 0, 1]])
    >>> int(class_pair_mask("non_associative", 3).sum())
    9
    """
    if kind == "associative":
        return np.eye(n_classes, dtype=bool)
    if kind == "non_associative":
        return np.ones((n_classes, n_classes), dtype=bool)
    if kind == "object_associative":
        mask = np.eye(n_classes, dtype=bool)
        for o, parts in enumerate(object_parts or ()):
            parts = np.asarray(parts)
            if parts.ndim != 1 or (parts.size and parts.dtype.kind not in "iu"):
                raise TypeError(f"object_parts[{o}] must be a list of class indices, got "
                                f"{parts.tolist()!r}")
            # a negative index would wrap around to another class silently
            if parts.size and (parts.min() < 0 or parts.max() >= n_classes):
                raise ValueError(f"object_parts[{o}] = {parts.tolist()} holds classes "
                                 f"outside 0..{n_classes - 1}")
            parts = parts.astype(np.intp)
            mask[np.ix_(parts, parts)] = True
        return mask
    raise ValueError(f"unknown class-pair set {kind!r}; expected one of {PAIR_SETS}")


@dataclass
class PotentialBlock:
    """One edge potential: the feature types it reads and its class pairs.

    Parameters
    ----------
    name : str
    feature_types : tuple of str
        Edge-feature types concatenated into this potential's features.
    mask : ndarray of shape (n_classes, n_classes), bool
        Its class pairs ``T_t`` (:func:`class_pair_mask`).
    n_features : int
        Feature width, including the appended constant.

    Examples
    --------
    >>> from sklearn_scenecrf.crf import PotentialBlock, class_pair_mask
    >>> b = PotentialBlock("associative", ("associative",), class_pair_mask("associative", 4), 6)
    >>> b.n_pairs, b.size
    (4, 24)
    """

    name: str
    feature_types: tuple
    mask: np.ndarray
    n_features: int  # including the appended constant

    @property
    def n_pairs(self):
        return int(self.mask.sum())

    @property
    def size(self):
        return self.n_pairs * self.n_features


def _edge_block(graph, types, scale=1.0):
    # the constant (a class-pair co-occurrence prior) is left unscaled
    feats = [scale * graph.edge_features[t] for t in types]
    feats.append(np.ones((graph.n_edges, 1)))
    return np.hstack(feats)


class JointFeatureMap:
    """Psi(x, y) for a fixed class count, feature sizes and choice of potentials.

    Parameters
    ----------
    n_classes : int
    n_node_features : int
    edge_feature_sizes : dict of str to int
        Width of every edge-feature type present in the data.
    potentials : str or dict
        ``"parsimonious"`` (type ``"associative"`` on object-part pairs, every
        other type on all pairs), ``"associative"`` / ``"non_associative"``
        (all edge features concatenated, on ``{(k, k)}`` / all pairs),
        ``"node_only"``, or a dict mapping each edge-feature type to one of
        ``"associative"``, ``"non_associative"``, ``"object_associative"``.
    object_parts : list of list of int, default=None
        Class indices of the parts of every object.
    edge_scale : float, default=1.0
        Factor on every edge feature (not on the appended constant).  Under one
        ``1/2 ||w||^2`` it divides the penalty on the pairwise weights by
        ``edge_scale**2`` relative to the node weights.

    Attributes
    ----------
    blocks : list of PotentialBlock
        The edge potentials, in weight order.
    node_size : int
        Number of node weights, ``n_classes * (n_node_features + 1)``.
    size : int
        Number of weights in all.

    Examples
    --------
    The parsimonious layout for three classes of which two are parts of one
    object:

    >>> import numpy as np
    >>> from sklearn_scenecrf import make_scene_graphs
    >>> from sklearn_scenecrf.crf import JointFeatureMap
    >>> jfm = JointFeatureMap(3, 6, {"associative": 1, "non_associative": 2},
    ...                       "parsimonious", object_parts=[[0, 1]])
    >>> [(b.name, b.n_pairs, b.n_features) for b in jfm.blocks]
    [('associative', 5, 2), ('non_associative', 9, 3)]
    >>> jfm.node_size, jfm.size
    (21, 58)

    ``psi`` is the joint feature vector of a labelling, ``energy`` the
    scores that inference maximises; the score of a labelling is their
    product with the weights:

    >>> g = make_scene_graphs(1, n_object_types=1, objects_per_scene=(1, 1),
    ...                       random_state=0)[0]
    >>> jfm = JointFeatureMap(2, 6, {"associative": 1, "non_associative": 2})
    >>> prep = jfm.prepare(g)
    >>> Y = np.eye(2)  # node 0 is class 0, node 1 class 1
    >>> w = np.random.default_rng(0).normal(size=jfm.size)
    >>> bool(np.isclose(w @ jfm.psi(prep, Y), jfm.energy(prep, w).score(Y)))
    True
    """

    def __init__(self, n_classes, n_node_features, edge_feature_sizes,
                 potentials="parsimonious", object_parts=None, edge_scale=1.0):
        self.n_classes = int(n_classes)
        self.edge_scale = float(edge_scale)
        self.n_node_features = int(n_node_features) + 1
        K = self.n_classes
        types = sorted(edge_feature_sizes)
        blocks = []
        if not isinstance(potentials, dict) and potentials not in POTENTIALS:
            # checked first: without edge types the name would otherwise go unread
            raise ValueError(
                f"unknown potentials {potentials!r}; expected one of {POTENTIALS} "
                "or a dict of edge-feature type to class-pair set"
            )
        if isinstance(potentials, dict):
            unknown = set(potentials) - set(types)
            if unknown:
                raise ValueError(
                    f"potentials names edge-feature types {sorted(unknown)} that the "
                    f"graphs do not have (they have {types})"
                )
            for t, kind in sorted(potentials.items()):
                blocks.append(PotentialBlock(
                    t, (t,), class_pair_mask(kind, K, object_parts),
                    edge_feature_sizes[t] + 1))
        elif potentials == "node_only" or not types:
            pass
        elif potentials in ("associative", "non_associative"):
            blocks.append(PotentialBlock(
                potentials, tuple(types), class_pair_mask(potentials, K),
                sum(edge_feature_sizes[t] for t in types) + 1))
        elif potentials == "parsimonious":
            for t in types:
                kind = "object_associative" if t == "associative" else "non_associative"
                blocks.append(PotentialBlock(
                    t, (t,), class_pair_mask(kind, K, object_parts),
                    edge_feature_sizes[t] + 1))
        else:
            raise ValueError(
                f"unknown potentials {potentials!r}; expected one of {POTENTIALS} "
                "or a dict of edge-feature type to class-pair set"
            )
        self.blocks = blocks
        self.node_size = K * self.n_node_features
        self.size = self.node_size + sum(b.size for b in blocks)

    # -- per-scene preprocessing -------------------------------------------------
    def prepare(self, graph):
        """Arrays of one graph that every call below reuses."""
        X = np.hstack([graph.node_features, np.ones((graph.n_nodes, 1))])
        blocks = [_edge_block(graph, b.feature_types, self.edge_scale) for b in self.blocks]
        uniq, inv, swap, keep = canonical_edges(graph.edges)
        kept = np.flatnonzero(keep)
        fwd, bwd = kept[~swap], kept[swap]
        # the common case, every pair given at most once each way: the
        # canonical scores are two scatters (see energy(canonical=True))
        once = (len(np.unique(inv[~swap])) == len(fwd)
                and len(np.unique(inv[swap])) == len(bwd))
        # the directed edges of each canonical pair, grouped (for psi)
        count = np.bincount(inv, minlength=len(uniq))
        return {
            "X": X, "F": blocks, "edges": graph.edges, "canon": uniq,
            "inv": inv, "swap": swap, "keep": keep,
            "merge": (fwd, inv[~swap], bwd, inv[swap]) if once else None,
            "by_pair": (np.argsort(inv, kind="stable"), np.cumsum(count) - count, count),
        }

    def split(self, w):
        """Views of the flat weight vector: node (K, d_n) and one per block."""
        K = self.n_classes
        parts = [w[: self.node_size].reshape(K, self.n_node_features)]
        start = self.node_size
        for b in self.blocks:
            parts.append(w[start:start + b.size].reshape(b.n_pairs, b.n_features))
            start += b.size
        return parts

    def energy(self, prep, w, unary_extra=None, canonical=False):
        """The scene's :class:`Energy` under weights ``w``.

        On the graph's directed edges, or with ``canonical=True`` the same
        as ``energy(...).canonical()``, merged through index arrays kept
        from :meth:`prepare` (the learner's rounds need it every time).
        """
        K = self.n_classes
        parts = self.split(w)
        unary = prep["X"] @ parts[0].T
        if unary_extra is not None:
            unary = unary + unary_extra
        if not self.blocks:
            return Energy(unary, np.empty((0, 2), dtype=np.intp), np.empty((0, K, K)))
        n_edges = len(prep["edges"])
        terms = list(zip(self.blocks, prep["F"], parts[1:]))
        # a block on every class pair (non-associative) is the start: no
        # zeros and scatter of the (n_edges, K^2) scores
        full = [j for j, (b, _, _) in enumerate(terms) if b.mask.all()]
        if full:
            _, F, W = terms.pop(full[0])
            pair = F @ W.T
        else:
            pair = np.zeros((n_edges, K * K))
        for b, F, W in terms:
            pair[:, b.mask.ravel()] += F @ W.T
        pair = pair.reshape(n_edges, K, K)
        if not canonical:
            return Energy(unary, prep["edges"], pair)
        if prep.get("merge") is None:
            return Energy(unary, prep["edges"], pair).canonical()
        fwd, to_f, bwd, to_b = prep["merge"]
        merged = np.zeros((len(prep["canon"]), K, K))
        merged[to_f] = pair[fwd]
        merged[to_b] += pair[bwd].transpose(0, 2, 1)
        return Energy(unary, prep["canon"], merged)

    def directed_Z(self, prep, Y, Z=None):
        """Pairwise indicators per directed edge, from canonical Z or from Y."""
        edges = prep["edges"]
        if Z is None:
            return Y[edges[:, 0], :, None] * Y[edges[:, 1], None, :]
        K = self.n_classes
        out = np.empty((len(edges), K, K))
        Zk = Z[prep["inv"]]
        out[prep["keep"]] = np.where(prep["swap"][:, None, None], Zk.transpose(0, 2, 1), Zk)
        loops = ~prep["keep"]
        if loops.any():
            out[loops] = Y[edges[loops, 0], :, None] * np.eye(K)
        return out

    def _directed_nonzeros(self, prep, Y, Z):
        """Nonzero pairwise indicators per directed edge: ``(edge, l, k, value)``.

        The sparse form of :meth:`directed_Z`: a labelling switches on one
        class pair per edge, a relaxed one of the learner (most indicators
        fixed at 0) well under one per cent of them.  Scene graphs have no
        self loops, so every edge is one of the canonical pairs.
        """
        if Z is None:
            Zd = self.directed_Z(prep, Y)
            d, l_, k_ = np.nonzero(Zd)
            return d, l_, k_, Zd[d, l_, k_]
        kept = np.flatnonzero(prep["keep"])
        K = self.n_classes
        flat = np.flatnonzero(Z)  # 1.6 times faster than a 3-D nonzero here
        val = Z.ravel()[flat]
        c, lk = np.divmod(flat, K * K)
        zl, zk = np.divmod(lk, K)
        # the directed edges of every canonical pair (one or both directions)
        order, ptr, cnt = prep["by_pair"]
        reps = cnt[c]
        offs = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
        di = order[np.repeat(ptr[c], reps) + offs]  # index among the kept edges
        l_, k_, v = np.repeat(zl, reps), np.repeat(zk, reps), np.repeat(val, reps)
        sw = prep["swap"][di]
        l_, k_ = np.where(sw, k_, l_), np.where(sw, l_, k_)
        d = kept[di]
        return d, l_, k_, v

    def psi(self, prep, Y, Z=None):
        """Flat joint feature vector for indicators ``Y`` (and canonical ``Z``)."""
        out = [(Y.T @ prep["X"]).ravel()]
        if self.blocks:
            d, l_, k_, v = self._directed_nonzeros(prep, Y, Z)
            n_edges = len(prep["edges"])
            for b, F in zip(self.blocks, prep["F"]):
                # sum over edges of Z_e[pair] * F_e, through the few nonzeros
                sel = np.flatnonzero(b.mask[l_, k_])
                row = (np.cumsum(b.mask.ravel()) - 1)[l_[sel] * self.n_classes + k_[sel]]
                # CSR straight from the row counts: scipy's COO route costs
                # more than the product at these sizes
                order = np.argsort(row, kind="stable")
                indptr = np.zeros(b.n_pairs + 1, dtype=np.intp)
                np.cumsum(np.bincount(row, minlength=b.n_pairs), out=indptr[1:])
                S = sp.csr_array((v[sel][order], d[sel][order], indptr),
                                 shape=(b.n_pairs, n_edges))
                out.append(np.asarray(S @ F).ravel())
        return np.concatenate(out)
