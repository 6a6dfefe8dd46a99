"""Point clouds: the :class:`Scene` dataclass, PCD/PLY readers and writers, simulated
Kinect captures of offices and homes, and the over-segmentation into segments.
"""
from ._io import (
                  SUPPORTED_EXTENSIONS,
                  UNLABELLED_COLOR,
                  class_colors,
                  read_scene,
                  write_labelled_scene,
                  write_scene,
)
from ._scene import NO_COLOR, Scene, check_scenes
from ._segmentation import SceneSegmenter, segment_labels, segment_purity
from ._simulate import (
                  HOME_CLASSES,
                  HOME_OBJECT_PARTS,
                  OFFICE_CLASSES,
                  OFFICE_OBJECT_PARTS,
                  make_indoor_scenes,
)

__all__ = [
    "read_scene",
    "write_scene",
    "write_labelled_scene",
    "class_colors",
    "SUPPORTED_EXTENSIONS",
    "UNLABELLED_COLOR",
    "Scene",
    "NO_COLOR",
    "check_scenes",
    "SceneSegmenter",
    "segment_labels",
    "segment_purity",
    "make_indoor_scenes",
    "OFFICE_CLASSES",
    "HOME_CLASSES",
    "OFFICE_OBJECT_PARTS",
    "HOME_OBJECT_PARTS",
]
