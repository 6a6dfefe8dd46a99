"""``scenecrf view``: a labelled scan as one self-contained HTML page.

``scenecrf view labelled.ply`` reads a cloud written by ``scenecrf label`` or
:func:`~sklearn_scenecrf.pointcloud.write_labelled_scene` (its ``labels`` and
``segments`` fields, the class names of its header) and writes
``labelled.html`` beside it: :func:`~sklearn_scenecrf.plotting.view_scene`,
one trace a class, in the colours of the file.  ``--truth scan.ply`` (the
labelled scan that was labelled: the same points) or ``--truth FIELD`` (an
integer field of the file itself) adds ground truth beside the labels.

This module imports nothing heavy: plotly and the package's point-cloud code
are imported when the command runs, so ``scenecrf --version`` stays instant.
It follows the command line's conventions (see :mod:`sklearn_scenecrf.cli`):
one error line ``scenecrf view: error: ...`` and exit 2 for what the user can
fix, an output that is an input is refused before any work, and the page is
written atomically.
"""

import argparse
import sys
import traceback
from pathlib import Path

from ..utils._arguments import nonnegative_int, positive_float, positive_int
from ..utils._atomic import same_file

__all__ = ["add_view_command"]

_SCAN_EXTENSIONS = (".pcd", ".ply")
_PAGE_EXTENSIONS = (".html", ".htm")


class _ViewError(Exception):
    """A problem the user can fix: one line on stderr, exit ``code``."""

    def __init__(self, message, code=2):
        super().__init__(message)
        self.code = code


def add_view_command(add):
    """Register ``view`` with ``add(name, **kwargs) -> subparser`` (the common options set).

    Parameters
    ----------
    add : callable
        ``add(name, **kwargs)`` returns an :mod:`argparse` subparser that
        already has the options every command shares (``--debug``).

    Returns
    -------
    argparse.ArgumentParser
        The ``view`` subparser.
    """
    v = add(
        "view", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        help="write a labelled scan as an interactive HTML page",
        description="Write a labelled scan (a .ply/.pcd file from `scenecrf label` or "
                    "write_labelled_scene, with a 'labels' field and the class names in its "
                    "header) as one self-contained HTML page: the points in 3-D, one legend "
                    "entry a class (click to hide or show it), the same colours as the "
                    "labelled file and its PNG, hover for a point's class and segment.  The "
                    "page embeds plotly.js and opens offline in any browser.  With --truth, "
                    "ground truth and the file's labels are drawn side by side, their "
                    "cameras moving together.  A scan without labels is drawn in its own "
                    "colours.",
        epilog="example: scenecrf view labelled/scan_labelled.ply --truth scan.ply")
    v.add_argument("scan", metavar="LABELLED", help="a labelled .ply or .pcd file")
    v.add_argument("-o", "--out", default=None, metavar="PAGE",
                   help="HTML page to write (default: LABELLED with the suffix .html)")
    v.add_argument("--truth", default=None, metavar="FILE_OR_FIELD",
                   help="ground truth to draw beside the labels: a labelled .ply/.pcd scan "
                        "of the same points (e.g. the scan given to `scenecrf label`), or "
                        "the name of an integer field of LABELLED")
    v.add_argument("--max-points", type=positive_int, default=200_000, metavar="N",
                   help="draw at most N points (a random subset, the same in both scenes)")
    v.add_argument("--point-size", type=positive_float, default=2.0, metavar="PIXELS",
                   help="size of a point")
    v.add_argument("--title", default=None,
                   help="title of the page (default: the file's name)")
    v.add_argument("--random-state", type=nonnegative_int, default=0,
                   help="seed of the subset of points drawn")
    v.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    v.set_defaults(func=lambda args, parser: _run(args, v))
    return v


def _run(args, parser):
    """``cmd_view`` with its refusals as one error line and exit 2, as the CLI does."""
    try:
        return cmd_view(args)
    except _ViewError as exc:
        if getattr(args, "debug", False):
            traceback.print_exc()
        message = " ".join(str(exc).split())
        print(f"scenecrf view: error: {message}", file=sys.stderr, flush=True)
        return exc.code


def _read(path, what):
    """read_scene, its refusals as one-line errors naming the file."""
    from ..pointcloud import read_scene

    try:
        return read_scene(path)
    except FileNotFoundError:
        raise _ViewError(f"no such {what}: {path}") from None
    except (ValueError, TypeError) as exc:
        raise _ViewError(f"cannot read the {what}: {exc}") from None
    except OSError as exc:  # a directory, no permission
        raise _ViewError(f"cannot read the {what} {path}: {exc.strerror or exc}") from None


def _truth_field(scene, name, scan_path):
    """Per-point labels from an integer field of the file (Cornell's ``label``: 0 unlabelled)."""
    import numpy as np

    fields = scene.metadata.get("extra_fields") or {}
    if name not in fields:
        known = ", ".join(sorted(fields)) or "none"
        raise _ViewError(f"--truth {name}: no such file, nor a field of {scan_path} (its "
                         f"other fields: {known})")
    values = np.asarray(fields[name])
    if values.dtype.kind == "f" and np.all(values == np.round(values)):
        values = values.astype(np.int64)
    if values.dtype.kind not in "iu":
        raise _ViewError(f"--truth {name}: the field holds {values.dtype} values, not "
                         "integer labels")
    values = values.astype(np.int64)
    if name == "label":  # the Cornell / PCL / ScanNet convention read_scene follows
        values = np.where(values == 0, -1, values)
    return np.where(values < 0, -1, values)


def _truth_file(scene, path, scan_path):
    """The labels of a scan of the same points as ``scene``."""
    import numpy as np

    truth = _read(path, "truth scan")
    if truth.labels is None or not truth.labelled.any():
        raise _ViewError(f"--truth {path}: the scan has no per-point labels (a 'labels' or "
                         "'label' field)")
    if truth.n_points != scene.n_points:
        raise _ViewError(f"--truth {path} has {truth.n_points} points but {scan_path} has "
                         f"{scene.n_points}: give the scan {scan_path} was labelled from")
    if not np.allclose(truth.points, scene.points, rtol=0, atol=1e-6):
        worst = int(np.argmax(np.abs(truth.points - scene.points).max(axis=1)))
        raise _ViewError(f"--truth {path} holds other points than {scan_path} (point {worst} "
                         "differs): give the scan it was labelled from, in its order")
    return truth.labels


def cmd_view(args):
    """Run ``scenecrf view`` (see the module docstring); returns the exit code."""
    scan_path = Path(args.scan)
    out = Path(args.out) if args.out else scan_path.with_suffix(".html")
    truth_path = None
    if args.truth is not None and (Path(args.truth).exists() or
                                   Path(args.truth).suffix.lower() in _SCAN_EXTENSIONS):
        truth_path = Path(args.truth)
    # refused before any work: the page over an input, or a page that is no page
    for what, src in [("labelled scan", scan_path), ("truth scan", truth_path)]:
        if src is not None and same_file(out, src):
            raise _ViewError(f"refusing to write the page {out} over the {what} {src}, an "
                             "input of this command; write it elsewhere (-o PAGE)")
    if out.is_dir():
        raise _ViewError(f"the page {out} is a directory; give a file name")
    if out.suffix.lower() not in _PAGE_EXTENSIONS:
        raise _ViewError(f"the page {out} must end in .html or .htm")
    if not out.parent.is_dir():
        raise _ViewError(f"cannot write the page {out}: directory {out.parent} does not exist")
    if truth_path is not None and not truth_path.exists():
        raise _ViewError(f"no such truth scan: {truth_path}")

    scene = _read(scan_path, "labelled scan")
    truth = None
    if args.truth is not None:
        if scene.labels is None:
            raise _ViewError(f"{scan_path} has no labels to draw beside the truth (no "
                             "'labels' or 'label' field)")
        truth = (_truth_file(scene, truth_path, scan_path) if truth_path is not None
                 else _truth_field(scene, args.truth, scan_path))

    from ..plotting import view_scene  # imports plotly

    title = args.title if args.title is not None else scan_path.name
    try:
        view_scene(scene, out, true_labels=truth, max_points=args.max_points,
                   point_size=args.point_size, title=title, random_state=args.random_state)
    except OSError as exc:
        code = 2 if isinstance(exc, (FileNotFoundError, PermissionError, IsADirectoryError,
                                     NotADirectoryError)) else 1
        raise _ViewError(f"cannot write the page {out}: {exc.strerror or exc}",
                         code=code) from None
    except (ValueError, TypeError) as exc:  # labels the viewer refuses
        raise _ViewError(f"cannot draw {scan_path}: {exc}") from None
    if not args.quiet:
        drawn = min(scene.n_points, args.max_points)
        what = "labels" if scene.labels is not None else "colours"
        beside = f" beside the truth of {args.truth}" if truth is not None else ""
        print(f"wrote {out}: {drawn} of {scene.n_points} points, by their {what}{beside}")
    return 0
