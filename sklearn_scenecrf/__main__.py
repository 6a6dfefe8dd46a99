"""``python -m sklearn_scenecrf``: the ``scenecrf`` command line (see :mod:`sklearn_scenecrf.cli`).

``demo`` is the README's main job; ``train``, ``label``, ``find``,
``simulate`` and ``reproduce`` work on scans, models and the Cornell data.
``scenecrf COMMAND --help`` describes each.
"""

import sys

# the demo's building blocks stay importable from here (benchmarks use them)
from .cli import _cross_validate, _features, _model, _segmenter, _table, demo, main  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
