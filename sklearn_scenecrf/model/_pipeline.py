"""The one recipe from scans to labelled segments."""

from sklearn.pipeline import Pipeline

from ..features import EdgeGraphBuilder, NodeFeaturizer, SceneGraphBinner
from ..pointcloud import SceneSegmenter
from ._classifier import ParsimoniousMRFClassifier

__all__ = ["make_scene_pipeline", "SEGMENTER_PARAMS"]

#: The segmenter's settings in the recipe.  The simulated views are 160 x 120,
#: so points are sparser than in a full-resolution Kinect frame: a wider
#: neighbourhood keeps surfaces whole, and ``min_size`` gives about 35 segments
#: a scene, as in the paper's scans.
SEGMENTER_PARAMS = {"radius": 0.06, "distance_threshold": 0.02, "angle_threshold": 20,
                    "voxel_size": 0.015, "min_size": 200}

_STEPS = ("segment", "nodes", "edges", "bins", "mrf")


def make_scene_pipeline(*, n_jobs=None, memory=None, verbose=False, **overrides):
    """Build the pipeline from scans to labelled segments, with any step overridden.

    The steps, by name: ``"segment"`` (:class:`~sklearn_scenecrf.SceneSegmenter`
    with :data:`SEGMENTER_PARAMS`), ``"nodes"``
    (:class:`~sklearn_scenecrf.NodeFeaturizer`), ``"edges"``
    (:class:`~sklearn_scenecrf.EdgeGraphBuilder`), ``"bins"``
    (:class:`~sklearn_scenecrf.SceneGraphBinner`) and ``"mrf"``
    (:class:`~sklearn_scenecrf.ParsimoniousMRFClassifier`), each at its
    defaults otherwise.  ``pipeline[:3]`` is the front end (scans to scene
    graphs), ``pipeline[3:]`` the model on scene graphs.

    Parameters
    ----------
    n_jobs : int, default=None
        Given to every step that has ``n_jobs``.
    memory, verbose
        As for :class:`sklearn.pipeline.Pipeline`.
    **overrides
        ``step__param=value`` sets a parameter of a step, as
        :meth:`~sklearn.pipeline.Pipeline.set_params` does (e.g.
        ``mrf__C=0.1``, ``edges__context_range=0.6``); ``step=estimator``
        replaces a step, ``step="passthrough"`` leaves it out.

    Returns
    -------
    pipeline : sklearn.pipeline.Pipeline

    Raises
    ------
    TypeError
        For an override that names no step.
    ValueError
        For a parameter a step does not have.

    Examples
    --------
    >>> from sklearn_scenecrf import make_scene_pipeline
    >>> pipe = make_scene_pipeline(mrf__C=0.1, edges__context_range=0.6)
    >>> [name for name, _ in pipe.steps]
    ['segment', 'nodes', 'edges', 'bins', 'mrf']
    >>> pipe.named_steps["mrf"].C
    0.1
    """
    steps = {"segment": SceneSegmenter(**SEGMENTER_PARAMS, n_jobs=n_jobs),
             "nodes": NodeFeaturizer(n_jobs=n_jobs),
             "edges": EdgeGraphBuilder(n_jobs=n_jobs),
             "bins": SceneGraphBinner(),
             "mrf": ParsimoniousMRFClassifier(n_jobs=n_jobs)}
    params = {}
    for key, value in overrides.items():
        step = key.partition("__")[0]
        if step not in steps:
            raise TypeError(f"make_scene_pipeline() got {key!r}, which names no step; the "
                            f"steps are {', '.join(_STEPS)}")
        if "__" in key:
            params[key] = value
        else:
            steps[key] = value
    pipeline = Pipeline([(name, steps[name]) for name in _STEPS], memory=memory,
                        verbose=verbose)
    return pipeline.set_params(**params)
