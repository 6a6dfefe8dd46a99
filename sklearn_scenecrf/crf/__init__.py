"""The Markov random field: a scene's labelling problem (:class:`Energy`), the joint
feature map of the node, associative, non-associative and object-associative
potentials, and the attribute (multi-label) mode.
"""
from ._attributes import ATTRIBUTES, HOME_ATTRIBUTES, OFFICE_ATTRIBUTES, attribute_matrix
from ._energy import Energy, InferenceResult, canonical_edges, single_change_scores
from ._potentials import PAIR_SETS, POTENTIALS, JointFeatureMap, PotentialBlock, class_pair_mask

__all__ = [
    "ATTRIBUTES",
    "OFFICE_ATTRIBUTES",
    "HOME_ATTRIBUTES",
    "attribute_matrix",
    "Energy",
    "InferenceResult",
    "canonical_edges",
    "single_change_scores",
    "PotentialBlock",
    "JointFeatureMap",
    "class_pair_mask",
    "POTENTIALS",
    "PAIR_SETS",
]
