"""The ``scenecrf`` command line: ``demo``, ``train``, ``label``, ``view``, ``find``,
``simulate``, ``reproduce`` and ``convert-model``.
"""
from ._commands import MODEL_FORMAT, CLIError, Progress, build_parser, load_model, main, save_model

__all__ = [
    "main",
    "build_parser",
    "save_model",
    "load_model",
    "Progress",
    "CLIError",
    "MODEL_FORMAT",
]
