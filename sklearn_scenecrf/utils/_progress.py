"""What ``verbose`` shows: tqdm progress bars on stderr and log lines, nothing at 0.

Every estimator with a long loop takes ``verbose`` (an int, default 0):

- 0: nothing is written and nothing is logged;
- 1: a tqdm bar on ``sys.stderr`` over the loop (scenes segmented or
  featurised, learning rounds with the current gap and its target), and one
  INFO line on the package's logger when the loop ends;
- 2: also an INFO line per learning round.

The bars stay on when stderr is no terminal (a log file, a captured stream):
``verbose >= 1`` asks for them.  There they are redrawn at most every
:data:`NON_TTY_INTERVAL` seconds, so that a log keeps a line every few
seconds rather than ten a second; in a notebook ``tqdm.auto`` draws widgets.
The log lines go to loggers under ``logging.getLogger("sklearn_scenecrf")``
(one per module), which print nothing unless logging is configured, e.g.
``logging.basicConfig(level=logging.INFO)``.
"""

import contextlib
import logging
import sys

from sklearn.utils.parallel import Parallel, delayed

__all__ = ["NON_TTY_INTERVAL", "VerboseDefaultMixin", "advance", "log",
           "map_items", "progress"]

#: Seconds between two redraws of a bar when stderr is not a terminal.
NON_TTY_INTERVAL = 5.0


class VerboseDefaultMixin:
    """Gives an estimator pickled before it had ``verbose`` the default, 0, on loading.

    Put it first among the bases: its ``__setstate__`` hands on to
    :class:`~sklearn.base.BaseEstimator`'s.
    """

    def __setstate__(self, state):
        state = dict(state)
        state.setdefault("verbose", 0)
        super().__setstate__(state)


class _Silent:
    """What :func:`progress` returns at ``verbose=0``: a bar that shows nothing."""

    def update(self, n=1):
        """Do nothing."""

    def set_postfix(self, ordered_dict=None, refresh=True, **values):
        """Do nothing."""

    def close(self):
        """Do nothing."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _isatty(stream):
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress(verbose, *, desc, total=None, unit="scenes"):
    """A progress bar on ``sys.stderr`` when ``verbose >= 1``, else a silent stand-in.

    Parameters
    ----------
    verbose : int
        The estimator's ``verbose``.
    desc : str
        The bar's description (what is counted, e.g. ``"segmenting scenes"``).
    total : int, default=None
        Items expected; None for loops whose length is not known (learning
        rounds, which stop on a gap): the bar then counts without a percentage.
    unit : str, default="scenes"
        What is counted, plural (shown as ``"20/20 scenes"``, ``"12 rounds"``).

    Returns
    -------
    bar : tqdm.tqdm or _Silent
        Use it as a context manager; ``update(n)``, ``set_postfix(**values)``
        and ``close()`` work on both.
    """
    if not verbose or verbose < 1:
        return _Silent()
    from tqdm.auto import tqdm  # imported only when shown

    stream = sys.stderr
    # a terminal or a notebook's widget redraws in place; a log file gets a new line
    live = _isatty(stream) or tqdm.__module__.startswith("tqdm.notebook")
    return tqdm(total=total, desc=desc, unit=f" {unit}", file=stream, leave=True,
                dynamic_ncols=True, disable=False,
                mininterval=0.1 if live else NON_TTY_INTERVAL)


def advance(bar, n=1, **values):
    """Show ``values`` (numbers, to 3 significant digits, in this order) and advance by ``n``."""
    bar.set_postfix({k: f"{v:.3g}" for k, v in values.items()}, refresh=False)
    bar.update(n)


@contextlib.contextmanager
def log_records_to(stream, *, fmt=None):
    """The package's INFO log records (and above) also written to ``stream`` meanwhile."""
    logger = logging.getLogger("sklearn_scenecrf")
    handler, level = logging.StreamHandler(stream), logger.level
    if fmt is not None:
        handler.setFormatter(logging.Formatter(fmt))
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def log(logger, verbose, level, message, *args):
    """``logger.info(message, *args)`` when ``verbose >= level``; nothing otherwise."""
    if verbose and verbose >= level:
        logger.info(message, *args)


def _numbered(fn, i, args):
    return i, fn(*args)


def map_items(fn, args, *, n_jobs, bar=None, sizes=None):
    """``[fn(*a) for a in args]``, in parallel through joblib, advancing ``bar`` per item.

    One item runs in this process (a worker pool would cost its start-up and
    a pickled copy of a scene that may hold millions of points); more go to
    :class:`sklearn.utils.parallel.Parallel` (``n_jobs``, and the backend of
    any ``joblib.parallel_config``).  With a shown bar the results are
    collected as they finish, so that it advances per finished item whatever
    the order; they are returned in the order of ``args`` all the same.

    Parameters
    ----------
    fn : callable
    args : list of tuple
    n_jobs : int or None
    bar : object from :func:`progress`, default=None
    sizes : list of int, default=None
        How far each finished item advances the bar (e.g. the scenes in a
        chunk); default 1 each.

    Returns
    -------
    results : list
    """
    args = list(args)
    bar = _Silent() if bar is None else bar
    sizes = [1] * len(args) if sizes is None else list(sizes)
    if len(args) < 2:
        out = []
        for a, n in zip(args, sizes):
            out.append(fn(*a))
            bar.update(n)
        return out
    if isinstance(bar, _Silent):
        return Parallel(n_jobs=n_jobs)(delayed(fn)(*a) for a in args)
    try:
        parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
    except ValueError:  # a backend that cannot stream results (multiprocessing)
        out = Parallel(n_jobs=n_jobs)(delayed(fn)(*a) for a in args)
        bar.update(sum(sizes))
        return out
    out = [None] * len(args)
    for i, res in parallel(delayed(_numbered)(fn, i, a) for i, a in enumerate(args)):
        out[i] = res
        bar.update(sizes[i])
    return out
