"""The estimator: :class:`ParsimoniousMRFClassifier`, and :func:`make_scene_pipeline`,
the one recipe from scans to labelled segments; model selection over scenes
(:func:`scene_scorer`, :func:`cross_val_predict_scenes`).
"""
from ._classifier import ParsimoniousMRFClassifier
from ._pipeline import SEGMENTER_PARAMS, make_scene_pipeline
from ._points import predict_points
from ._selection import cross_val_predict_scenes, scene_scorer

__all__ = [
    "ParsimoniousMRFClassifier",
    "make_scene_pipeline",
    "SEGMENTER_PARAMS",
    "predict_points",
    "scene_scorer",
    "cross_val_predict_scenes",
]
