"""Progress of the per-scene steps: a bar per scene, also in parallel, and the same graphs."""

import pickle
import re
import time

import numpy as np
import pytest
from joblib import parallel_config

from sklearn_scenecrf import EdgeGraphBuilder, NodeFeaturizer, SceneSegmenter, make_indoor_scenes
from sklearn_scenecrf.utils import _progress


@pytest.fixture(scope="module")
def segmented():
    scenes = make_indoor_scenes(4, kind="office", image_size=(48, 36), n_views=2,
                                random_state=1)
    return SceneSegmenter(radius=0.06, voxel_size=0.015, min_size=20).fit_transform(scenes)


def _states(err, desc):
    return [line for line in re.split(r"[\r\n]", err) if line.startswith(desc + ":")]


def _same(a, b):
    """The same graphs, array by array (a worker's copy may differ in strides only)."""
    def arrays(g):
        return [g.node_features, g.edges, *g.edge_features.values(), g.labels]

    return len(a) == len(b) and all(
        list(x.edge_features) == list(y.edge_features)
        and all(np.array_equal(u, v) for u, v in zip(arrays(x), arrays(y)))
        for x, y in zip(a, b))


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_featurizer_and_edges_count_every_scene(segmented, capfd, n_jobs):
    ref = EdgeGraphBuilder(context_range=0.3).fit_transform(
        NodeFeaturizer().fit_transform(segmented))
    assert capfd.readouterr() == ("", "")
    nodes = NodeFeaturizer(n_jobs=n_jobs, verbose=1).fit_transform(segmented)
    graphs = EdgeGraphBuilder(context_range=0.3, n_jobs=n_jobs, verbose=1).fit_transform(nodes)
    err = capfd.readouterr().err
    for desc in ("featurising scenes", "building context edges"):
        states = _states(err, desc)
        assert states[0].startswith(f"{desc}:   0%") and " 4/4 " in states[-1]
    assert _same(graphs, ref)


def _first_is_slow(i):
    time.sleep(0.5 if i == 0 else 0.0)
    return i


def test_map_items_advances_per_finished_item_and_keeps_the_order():
    class Bar:
        def __init__(self):
            self.steps = []

        def update(self, n=1):
            self.steps.append(n)

    bar = Bar()
    # item 0 finishes last: the others arrive first, and come back in their place
    out = _progress.map_items(_first_is_slow, [(k,) for k in range(6)], n_jobs=2, bar=bar,
                              sizes=[1, 2, 3, 1, 2, 3])
    assert out == list(range(6))
    assert bar.steps[-1] == 1  # item 0's step came last: the bar followed the finishing
    assert sorted(bar.steps) == [1, 1, 2, 2, 3, 3]  # one step per item, by its size
    # a backend that cannot stream results: all at once, the same results
    bar = Bar()
    with parallel_config(backend="multiprocessing", n_jobs=2):
        out = _progress.map_items(pow, [(3, k) for k in range(4)], n_jobs=2, bar=bar)
    assert out == [3 ** k for k in range(4)] and bar.steps == [4]


def test_silent_at_0_and_on_at_1_without_a_terminal(capfd):
    assert isinstance(_progress.progress(0, desc="x"), _progress._Silent)
    with _progress.progress(1, desc="counting", total=3) as bar:
        # captured stderr is no terminal: the bar stays on, redrawn seldom
        assert bar.mininterval == _progress.NON_TTY_INTERVAL
        for _ in range(3):
            _progress.advance(bar, gap=0.012345, target=1e-3)
    last = _states(capfd.readouterr().err, "counting")[-1]
    assert "3/3" in last and "gap=0.0123, target=0.001" in last


def test_models_pickled_before_verbose_load_with_0():
    for est in (NodeFeaturizer(), EdgeGraphBuilder(), SceneSegmenter()):
        state = est.__getstate__()
        del state["verbose"]
        old = type(est).__new__(type(est))
        old.__setstate__(state)
        assert old.verbose == 0
        assert pickle.loads(pickle.dumps(old)).get_params()["verbose"] == 0
