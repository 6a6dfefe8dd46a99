"""Point clouds: the :class:`Scene` dataclass, readers and writers of point files (PCD,
PLY, XYZ/PTS/TXT, ``.npy``, LAS/LAZ, S3DIS rooms), simulated Kinect captures of offices
and homes, organised RGB-D frames (a scene's pixel grid) and their grid segmentation, the
direction of gravity and the rotation that puts up along +z, and the
over-segmentation into segments.
"""
from ._gravity import align_to_gravity, estimate_up
from ._io import SUPPORTED_EXTENSIONS, read_scene, write_labelled_scene, write_scene
from ._organised import (
                  OrganisedFrame,
                  frame_from_rgbd,
                  organised_normals,
                  read_organised,
                  segment_organised,
)
from ._scene import NO_COLOR, UNLABELLED_COLOR, Scene, check_scenes, class_colors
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
    "OrganisedFrame",
    "read_organised",
    "frame_from_rgbd",
    "organised_normals",
    "segment_organised",
    "estimate_up",
    "align_to_gravity",
    "OFFICE_CLASSES",
    "HOME_CLASSES",
    "OFFICE_OBJECT_PARTS",
    "HOME_OBJECT_PARTS",
]
