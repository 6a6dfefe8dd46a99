"""make_scene_pipeline: the one recipe, and its overrides."""

import pytest
from sklearn.base import clone
from sklearn.pipeline import Pipeline

from sklearn_scenecrf import (
    EdgeGraphBuilder,
    NodeFeaturizer,
    ParsimoniousMRFClassifier,
    SceneGraphBinner,
    SceneSegmenter,
    make_scene_pipeline,
)
from sklearn_scenecrf.model import SEGMENTER_PARAMS


def test_the_recipe():
    pipe = make_scene_pipeline()
    assert isinstance(pipe, Pipeline)
    assert [n for n, _ in pipe.steps] == ["segment", "nodes", "edges", "bins", "mrf"]
    kinds = (SceneSegmenter, NodeFeaturizer, EdgeGraphBuilder, SceneGraphBinner,
             ParsimoniousMRFClassifier)
    assert all(type(est) is kind for (_, est), kind in zip(pipe.steps, kinds))
    seg = pipe.named_steps["segment"].get_params()
    assert {k: seg[k] for k in SEGMENTER_PARAMS} == SEGMENTER_PARAMS
    # every other setting is the step's own default
    assert pipe.named_steps["mrf"].get_params() == ParsimoniousMRFClassifier().get_params()


def test_each_call_builds_new_steps():
    a, b = make_scene_pipeline(), make_scene_pipeline()
    assert all(x is not y for (_, x), (_, y) in zip(a.steps, b.steps))
    a.set_params(mrf__C=5.0)
    assert b.named_steps["mrf"].C == 1.0


def test_overrides_set_replace_and_drop_steps():
    clf = ParsimoniousMRFClassifier(potentials="associative")
    pipe = make_scene_pipeline(n_jobs=2, mrf__C=0.1, edges__context_range=0.6, mrf=clf,
                               bins="passthrough", memory=None, verbose=False)
    assert pipe.named_steps["mrf"] is clf and clf.C == 0.1  # replaced, then set
    assert pipe.named_steps["edges"].context_range == 0.6
    assert pipe.named_steps["bins"] == "passthrough"
    assert pipe.named_steps["segment"].n_jobs == 2
    assert pipe.named_steps["nodes"].n_jobs == 2
    assert clone(pipe).get_params()["edges__context_range"] == 0.6


def test_a_bad_override_is_named():
    with pytest.raises(TypeError, match="'colour'.*names no step"):
        make_scene_pipeline(colour=0.1)
    with pytest.raises(ValueError, match="C_value"):
        make_scene_pipeline(mrf__C_value=0.1)


def test_slices_are_the_front_end_and_the_model():
    pipe = make_scene_pipeline()
    front, model = pipe[:3], pipe[3:]
    assert [n for n, _ in front.steps] == ["segment", "nodes", "edges"]
    assert [n for n, _ in model.steps] == ["bins", "mrf"]
    assert front.named_steps["segment"] is pipe.named_steps["segment"]
