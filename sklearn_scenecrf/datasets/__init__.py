"""Built-in synthetic data and readers for the Cornell features."""

from ._cornell import (
    CORNELL_EDGE_FEATURES,
    EDGE_FEATURE_SETS,
    PAPER_EDGE_FEATURES,
    default_data_dir,
    load_cornell,
    paper_edge_features,
    read_fold_file,
    read_label_map,
    read_label_names,
    read_object_map,
    read_raw_node_features,
    read_svmstruct_scene,
    with_edge_features,
)
from ._synthetic import make_scene_graphs

__all__ = [
    "make_scene_graphs", "load_cornell", "read_svmstruct_scene", "read_fold_file",
    "read_raw_node_features", "read_label_names", "read_label_map", "read_object_map",
    "default_data_dir", "paper_edge_features", "CORNELL_EDGE_FEATURES", "PAPER_EDGE_FEATURES",
    "EDGE_FEATURE_SETS", "with_edge_features",
]
