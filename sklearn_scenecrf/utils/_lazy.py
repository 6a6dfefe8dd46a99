"""Names a subpackage exports but imports only when first asked for."""

import importlib
import sys


def lazy_getattr(package, names):
    """A module ``__getattr__`` for ``package`` that imports ``names`` on first use.

    ``names`` maps a name to the private module of ``package`` that defines it
    (importing that module costs, e.g. numba); the value is kept in the
    package's namespace, so the next lookup does not come here.
    """
    def __getattr__(name):
        if name in names:
            value = getattr(importlib.import_module(f".{names[name]}", package), name)
            setattr(sys.modules[package], name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
