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


_kernels = {}  # function -> its numba dispatcher


def kernel(fn):
    """``fn`` compiled by numba (``cache=True, nogil=True``: on first call, cached on
    disk; made once per process), or None where numba does not import."""
    numba = import_numba()
    if numba is None:
        return None
    k = _kernels.get(fn)
    if k is None:  # (two threads may both make it: the same function either way)
        k = _kernels[fn] = numba.njit(cache=True, nogil=True)(fn)
    return k


def compile_kernels(namespace, names):
    """Make the functions ``names`` of ``namespace`` (a module's globals) numba functions.

    All at once, so that kernels calling kernels by their global names get numba
    functions (``cache=True, nogil=True``; compiled on first call, cached on disk).
    A function already compiled elsewhere is compiled again from its Python source.
    Returns False (and changes nothing) where numba does not import.
    """
    numba = import_numba()
    if numba is None:
        return False
    for name in names:
        f = namespace[name]
        namespace[name] = numba.njit(cache=True, nogil=True)(getattr(f, "py_func", f))
    return True
