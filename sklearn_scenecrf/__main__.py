"""``python -m sklearn_scenecrf``: the ``scenecrf`` command line (see :mod:`sklearn_scenecrf.cli`).

``demo`` is the README's main job; ``train``, ``label``, ``find``,
``simulate`` and ``reproduce`` work on scans, models and the Cornell data.
``scenecrf COMMAND --help`` describes each.
"""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
