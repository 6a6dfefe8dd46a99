"""From segmented scenes to scene graphs: node features N1-N9 (with HOG), context edges
with features E1-E8, the authors' binning, and stacking.
"""
from ._binning import QuantileStumpBinner, SceneGraphBinner
from ._featurizers import (
                           EDGE_FEATURE_NAMES,
                           NODE_FEATURE_NAMES,
                           EdgeGraphBuilder,
                           NodeFeaturizer,
                           close_segment_pairs,
                           segment_attributes,
)
from ._hog import N_HOG, felzenszwalb_hog
from ._stacking import SceneGraphStacker

__all__ = [
    "QuantileStumpBinner",
    "SceneGraphBinner",
    "NodeFeaturizer",
    "EdgeGraphBuilder",
    "NODE_FEATURE_NAMES",
    "EDGE_FEATURE_NAMES",
    "close_segment_pairs",
    "segment_attributes",
    "felzenszwalb_hog",
    "N_HOG",
    "SceneGraphStacker",
]
