"""The one recipe from scans to labelled segments."""

from numbers import Integral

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


def make_scene_pipeline(*, n_jobs=None, memory=None, verbose=0, **overrides):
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
    memory : str, joblib.Memory or None, default=None
        As for :class:`sklearn.pipeline.Pipeline`: where the fitted
        transformers are cached.
    verbose : int, default=0
        Given to the steps the recipe builds (a step given in ``overrides``
        is used as it is; ``step__verbose=`` sets one step's): 0 is silent;
        1 shows progress bars on stderr over the scenes of the segmenter,
        the featurizer, the edge builder and inference, and over the rounds
        of learning, and a log line at the end of each; 2 also logs every
        learning round (see :ref:`progress`).  From 1 on the pipeline
        itself also prints each step's time to stdout, as
        :class:`~sklearn.pipeline.Pipeline` does with ``verbose=True``.
        ``True`` and ``False`` stand for 1 and 0.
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
        For a parameter a step does not have, or a ``verbose`` that is not
        an integer >= 0.

    Examples
    --------
    >>> from sklearn_scenecrf import make_scene_pipeline
    >>> pipe = make_scene_pipeline(mrf__C=0.1, edges__context_range=0.6)
    >>> [name for name, _ in pipe.steps]
    ['segment', 'nodes', 'edges', 'bins', 'mrf']
    >>> pipe.named_steps["mrf"].C
    0.1
    """
    if not isinstance(verbose, Integral) or verbose < 0:
        raise ValueError(f"verbose must be an integer >= 0, got {verbose!r}")
    verbose = int(verbose)
    steps = {"segment": SceneSegmenter(**SEGMENTER_PARAMS, n_jobs=n_jobs, verbose=verbose),
             "nodes": NodeFeaturizer(n_jobs=n_jobs, verbose=verbose),
             "edges": EdgeGraphBuilder(n_jobs=n_jobs, verbose=verbose),
             "bins": SceneGraphBinner(),  # milliseconds a scene: no progress to show
             "mrf": ParsimoniousMRFClassifier(n_jobs=n_jobs, verbose=verbose)}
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
                        verbose=verbose >= 1)
    return pipeline.set_params(**params)
