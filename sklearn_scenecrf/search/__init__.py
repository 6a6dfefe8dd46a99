"""Finding objects in a labelled scan, as the paper's robot does.
"""
from ._objects import (
                       LocatedObject,
                       SegmentPrediction,
                       find_objects,
                       local_margins,
                       predict_segments,
)

__all__ = [
    "find_objects",
    "predict_segments",
    "local_margins",
    "LocatedObject",
    "SegmentPrediction",
]
