"""The estimator: :class:`ParsimoniousMRFClassifier`, and :func:`make_scene_pipeline`,
the one recipe from scans to labelled segments.
"""
from ._classifier import ParsimoniousMRFClassifier
from ._pipeline import SEGMENTER_PARAMS, make_scene_pipeline

__all__ = [
    "ParsimoniousMRFClassifier",
    "make_scene_pipeline",
    "SEGMENTER_PARAMS",
]
