"""sklearn-scenecrf: label the segments of indoor 3D scenes with a parsimonious MRF.

A scikit-learn implementation of Koppula, Anand, Joachims and Saxena,
"Labeling 3D scenes for Personal Assistant Robots" (2011).
"""

import importlib
import typing

from ._version import __version__
from .utils import _moved
from .utils._lazy import lazy_getattr

if typing.TYPE_CHECKING:  # the lazy names below, for type checkers and IDEs
    from .crf import Energy, InferenceResult
    from .datasets import load_cornell, make_scene_graphs
    from .features import (
        EdgeGraphBuilder,
        NodeFeaturizer,
        QuantileStumpBinner,
        SceneGraphBinner,
        SceneGraphStacker,
    )
    from .graphs import SceneGraph, point_labels
    from .inference import (
        INFERENCE_METHODS,
        InferenceFallbackWarning,
        InferenceTimeLimitWarning,
        fallback_chain,
        get_inference,
    )
    from .metrics import (
        SCORERS,
        attribute_scores,
        bootstrap_intervals,
        fold_average,
        labelling_scores,
        point_scores,
    )
    from .model import (
        ParsimoniousMRFClassifier,
        cross_val_predict_scenes,
        make_scene_pipeline,
        predict_points,
        scene_scorer,
    )
    from .persistence import (
        ModelVersionError,
        UntrustedModelError,
        check_model_version,
        convert_model,
        load_model,
        read_model,
        save_model,
    )
    from .plotting import (
        class_palette,
        plot_confusion_matrix,
        plot_labelled_scene,
        plot_objects,
        view_scene,
    )
    from .pointcloud import (
        Scene,
        SceneSegmenter,
        make_indoor_scenes,
        read_scene,
        segment_labels,
        segment_purity,
        write_labelled_scene,
        write_scene,
    )
    from .search import LocatedObject, SegmentPrediction, find_objects, predict_segments

# The public names are imported on first use (module ``__getattr__``, PEP 562, as
# scipy does): ``import sklearn_scenecrf`` stays cheap, so ``scenecrf --version``
# needs no numpy, scikit-learn, open3d or numba.
_LAZY = {
    "Energy": "crf",
    "InferenceResult": "crf",
    "load_cornell": "datasets",
    "make_scene_graphs": "datasets",
    "EdgeGraphBuilder": "features",
    "NodeFeaturizer": "features",
    "QuantileStumpBinner": "features",
    "SceneGraphBinner": "features",
    "SceneGraphStacker": "features",
    "SceneGraph": "graphs",
    "INFERENCE_METHODS": "inference",
    "InferenceFallbackWarning": "inference",
    "InferenceTimeLimitWarning": "inference",
    "fallback_chain": "inference",
    "get_inference": "inference",
    "SCORERS": "metrics",
    "attribute_scores": "metrics",
    "bootstrap_intervals": "metrics",
    "fold_average": "metrics",
    "labelling_scores": "metrics",
    "point_scores": "metrics",
    "ParsimoniousMRFClassifier": "model",
    "make_scene_pipeline": "model",
    "scene_scorer": "model",
    "predict_points": "model",
    "cross_val_predict_scenes": "model",
    "ModelVersionError": "persistence",
    "UntrustedModelError": "persistence",
    "check_model_version": "persistence",
    "convert_model": "persistence",
    "load_model": "persistence",
    "read_model": "persistence",
    "save_model": "persistence",
    "plot_confusion_matrix": "plotting",
    "plot_labelled_scene": "plotting",
    "plot_objects": "plotting",
    "point_labels": "graphs",
    "view_scene": "plotting",
    "class_palette": "plotting",
    "Scene": "pointcloud",
    "SceneSegmenter": "pointcloud",
    "make_indoor_scenes": "pointcloud",
    "read_scene": "pointcloud",
    "segment_labels": "pointcloud",
    "segment_purity": "pointcloud",
    "write_labelled_scene": "pointcloud",
    "write_scene": "pointcloud",
    "LocatedObject": "search",
    "SegmentPrediction": "search",
    "find_objects": "search",
    "predict_segments": "search",
}
_SUBPACKAGES = ("cli", "crf", "datasets", "experiments", "features", "graphs", "inference",
                "learning", "metrics", "model", "persistence", "plotting", "pointcloud",
                "search", "utils")

_moved.install()

# every lazy name is public (tests/test_layout.py checks the TYPE_CHECKING imports agree)
__all__ = ["__version__", *_LAZY]


_public_name = lazy_getattr(__name__, _LAZY)  # kept in globals() once looked up


def __getattr__(name):
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    return _public_name(name)


def __dir__():
    return sorted(set(globals()) | set(__all__) | set(_SUBPACKAGES))
