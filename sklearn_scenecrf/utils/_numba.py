"""numba, imported once per process, or None where it does not import."""

_numba = None  # the module once imported, False when it cannot be


def import_numba():
    """numba, or None when it does not import (tried once per process)."""
    global _numba
    if _numba is None:
        try:
            import numba
        except ImportError:  # the pure-Python references are used instead
            numba = False
        _numba = numba
    return _numba or None
