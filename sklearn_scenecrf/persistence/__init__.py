"""Model files that record the package version, classes and feature names, refuse an
incompatible release, and load without running code from the file.
"""
from ._model_files import (
                           FORMAT_VERSION,
                           MODEL_FORMAT,
                           TRUSTED_TYPES,
                           ModelVersionError,
                           UntrustedModelError,
                           check_model_version,
                           convert_model,
                           load_model,
                           read_model,
                           save_model,
)

__all__ = [
    "save_model",
    "load_model",
    "read_model",
    "convert_model",
    "check_model_version",
    "ModelVersionError",
    "UntrustedModelError",
    "MODEL_FORMAT",
    "FORMAT_VERSION",
    "TRUSTED_TYPES",
]
