"""``python -m sklearn_scenecrf``: the ``scenecrf`` command line (see :mod:`sklearn_scenecrf.cli`).

``demo`` is the README's main job; ``train``, ``label``, ``find``,
``simulate`` and ``reproduce`` work on scans, models and the Cornell data.
``scenecrf COMMAND --help`` describes each.

``scenecrf --version`` answers before numpy, scikit-learn and the rest are
imported (the package's public names load on first use), so it is instant.
"""

import sys

from ._version import __version__


def _asks_version(argv):
    """Whether ``--version`` comes among the options before the subcommand."""
    for arg in argv:
        if arg == "--version":
            return True
        if arg in ("--", "-h", "--help") or not arg.startswith("-"):
            return False
    return False


def main(argv=None):
    """Run ``scenecrf`` (:func:`sklearn_scenecrf.cli.main`); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if _asks_version(argv):
        # what argparse's version action prints, without importing the command line
        print(f"sklearn-scenecrf {__version__}")
        return 0
    from .cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
