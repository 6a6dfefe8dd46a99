"""Model files that record the package version, classes and feature names, and refuse
an incompatible release.
"""
from ._model_files import (
                           FORMAT_VERSION,
                           MODEL_FORMAT,
                           ModelVersionError,
                           check_model_version,
                           load_model,
                           save_model,
)

__all__ = [
    "save_model",
    "load_model",
    "check_model_version",
    "ModelVersionError",
    "MODEL_FORMAT",
    "FORMAT_VERSION",
]
