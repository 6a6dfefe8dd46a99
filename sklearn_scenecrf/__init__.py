"""sklearn-scenecrf: label the segments of indoor 3D scenes with a parsimonious MRF.

A scikit-learn implementation of Koppula, Anand, Joachims and Saxena,
"Labeling 3D scenes for Personal Assistant Robots" (2011).
"""

from ._version import __version__
from .crf import Energy, InferenceResult
from .datasets import load_cornell, make_scene_graphs
from .features import (
                       EdgeGraphBuilder,
                       NodeFeaturizer,
                       QuantileStumpBinner,
                       SceneGraphBinner,
                       SceneGraphStacker,
)
from .graphs import SceneGraph
from .inference import (
                       INFERENCE_METHODS,
                       InferenceFallbackWarning,
                       InferenceTimeLimitWarning,
                       fallback_chain,
                       get_inference,
)
from .metrics import SCORERS, attribute_scores, bootstrap_intervals, fold_average, labelling_scores
from .model import ParsimoniousMRFClassifier, make_scene_pipeline
from .persistence import (
    ModelVersionError,
    UntrustedModelError,
    check_model_version,
    convert_model,
    load_model,
    read_model,
    save_model,
)
from .plotting import plot_confusion_matrix, plot_labelled_scene, plot_objects, point_labels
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
from .utils import _moved

_moved.install()

__all__ = [
    "__version__",
    "Scene",
    "SceneGraph",
    "SceneSegmenter",
    "NodeFeaturizer",
    "SceneGraphBinner",
    "QuantileStumpBinner",
    "SceneGraphStacker",
    "segment_labels",
    "segment_purity",
    "EdgeGraphBuilder",
    "ParsimoniousMRFClassifier",
    "make_scene_pipeline",
    "Energy",
    "InferenceResult",
    "get_inference",
    "INFERENCE_METHODS",
    "InferenceTimeLimitWarning",
    "InferenceFallbackWarning",
    "fallback_chain",
    "save_model",
    "load_model",
    "read_model",
    "convert_model",
    "UntrustedModelError",
    "check_model_version",
    "ModelVersionError",
    "labelling_scores",
    "attribute_scores",
    "fold_average",
    "bootstrap_intervals",
    "SCORERS",
    "read_scene",
    "write_scene",
    "write_labelled_scene",
    "make_indoor_scenes",
    "plot_labelled_scene",
    "plot_objects",
    "plot_confusion_matrix",
    "point_labels",
    "find_objects",
    "predict_segments",
    "LocatedObject",
    "SegmentPrediction",
    "make_scene_graphs",
    "load_cornell",
]
