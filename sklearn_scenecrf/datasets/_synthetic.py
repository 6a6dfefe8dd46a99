"""Synthetic scene graphs whose classes can only be told apart with context."""

import numbers

import numpy as np
from sklearn.utils import check_random_state

from ..graphs import SceneGraph

__all__ = ["make_scene_graphs"]


def make_scene_graphs(n_scenes=20, *, n_object_types=2, objects_per_scene=(2, 5),
                      n_node_features=6, noise=0.5, random_state=None,
                      return_object_parts=False):
    """Random scenes of two-part objects where context is needed to label them.

    Every object of type ``t`` has a ``top`` and a ``base`` segment (classes
    ``"obj<t>_top"`` and ``"obj<t>_base"``).  Base segments of different
    types look different; *top segments of all types look the same*, so a
    node-only model cannot beat chance among them.  Context tells them apart:
    a top is joined to its own base by an edge whose ``"associative"``
    features say "similar surface" and whose ``"non_associative"`` features
    say "above"; edges between different objects carry no such signal.

    Parameters
    ----------
    n_scenes : int, default=20
    n_object_types : int, default=2
    objects_per_scene : (int, int), default=(2, 5)
        Inclusive range of the number of objects in a scene.
    n_node_features : int, default=6
    noise : float, default=0.5
        Standard deviation of the node-feature noise (base means are 2 apart).
    random_state : int, RandomState instance or None, default=None
    return_object_parts : bool, default=False
        Also return the object-part groups, for ``object_parts=``.

    Returns
    -------
    graphs : list of SceneGraph
        Labels are class names, edges run in both directions.
    object_parts : list of list of str
        Only when ``return_object_parts=True``.

    Examples
    --------
    >>> from sklearn_scenecrf import make_scene_graphs
    >>> graphs = make_scene_graphs(n_scenes=3, random_state=0)
    >>> sorted(graphs[0].edge_features)
    ['associative', 'non_associative']
    """
    for name, v in (("n_scenes", n_scenes), ("n_object_types", n_object_types),
                    ("n_node_features", n_node_features)):
        if not isinstance(v, numbers.Integral) or isinstance(v, bool):
            raise TypeError(f"{name} must be an int, got {type(v).__name__}")
        if v < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    try:
        lo, hi = objects_per_scene
        ok = all(isinstance(v, numbers.Integral) for v in (lo, hi)) and 1 <= lo <= hi
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"objects_per_scene must be (lo, hi) ints with 1 <= lo <= hi, got "
                         f"{objects_per_scene!r}")
    if not isinstance(noise, numbers.Real) or not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
    rng = check_random_state(random_state)
    names = [f"obj{t}_{p}" for t in range(n_object_types) for p in ("top", "base")]
    base_means = 2.0 * rng.standard_normal((n_object_types, n_node_features))
    top_mean = np.zeros(n_node_features)
    graphs = []
    for s in range(n_scenes):
        n_obj = rng.randint(lo, hi + 1)
        types = rng.randint(0, n_object_types, size=n_obj)
        # nodes 2o (top) and 2o+1 (base) of object o
        means = np.empty((2 * n_obj, n_node_features))
        means[0::2] = top_mean
        means[1::2] = base_means[types]
        X = means + noise * rng.standard_normal(means.shape)
        labels = np.empty(2 * n_obj, dtype=object)
        labels[0::2] = [names[2 * t] for t in types]
        labels[1::2] = [names[2 * t + 1] for t in types]
        obj = np.repeat(np.arange(n_obj), 2)
        is_top = np.tile([True, False], n_obj)
        # every pair of segments is in context range; edges in both directions
        i, j = np.nonzero(~np.eye(2 * n_obj, dtype=bool))
        same = obj[i] == obj[j]
        assoc = np.where(same, 1.0, 0.0) + 0.3 * rng.standard_normal(len(i))
        dz = np.where(same, np.where(is_top[i], 0.5, -0.5), 0.0)
        dz = dz + 0.1 * rng.standard_normal(len(i))
        dist = np.where(same, 0.1, 1.0) + 0.2 * rng.random(len(i))
        graphs.append(SceneGraph(
            X, np.column_stack([i, j]),
            {"associative": assoc[:, None],
             "non_associative": np.column_stack([dz, dist])},
            labels=labels.astype(str), scene_id=f"synthetic-{s}",
            segment_ids=np.arange(2 * n_obj),
        ))
    if return_object_parts:
        return graphs, [[names[2 * t], names[2 * t + 1]] for t in range(n_object_types)]
    return graphs
