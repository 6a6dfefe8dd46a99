"""The ``scenecrf`` command line (also ``python -m sklearn_scenecrf``).

Subcommands:

- ``demo``: the README's main job.  Simulates office and home scans
  (ray-cast RGB-D views of furnished rooms), runs the front end
  (segmentation, node features, context edges), 4-fold cross-validates the
  node-only, associative, non-associative and parsimonious models, prints
  the micro/macro table and writes a labelled ``.ply`` and a PNG of ground
  truth beside prediction for one held-out scene per kind.  With
  ``--data DIR`` it also runs the models on the real Cornell home features.
- ``train``: labelled scans (``.pcd``/``.ply`` files, or simulated ones) ->
  a model file.
- ``label``: a model and a scan -> a ``.ply`` coloured by class, a CSV of the
  segments, and a summary.
- ``view``: a labelled ``.ply``/``.pcd`` -> one self-contained HTML page.
- ``find``: a model, a scan and a class -> the objects of that class found
  (centroid, extent, score).
- ``simulate``: write simulated labelled scans as ``.ply`` files.
- ``reproduce``: Table 1 of the paper on the Cornell data.
- ``convert-model``: rewrite a model file of the legacy pickle format in the
  current one (with ``--trusted``: reading a pickle runs code from it).

Exit codes: 0 success; 2 the command cannot run as asked: bad arguments
(including an unknown class name or a parameter the estimators refuse), a
missing, unreadable, damaged or untrusted input file, an output that would
overwrite an input, an output that cannot be written; 1 a failure during
the run (a bug, a full disk, ...); 130 interrupted.  Every error is one line
on stderr, ``scenecrf COMMAND: error: ...``; ``--debug`` (or its alias
``--traceback``) also prints the Python traceback.  Progress goes to stderr,
results to stdout.

Nothing is lost: before any work, a command refuses (exit 2) an output path
that is one of its input files (the same path once resolved, or the same
file through a symbolic or hard link), and the CLI's own tables (CSV,
JSON) and labelled clouds are written atomically: the old file stays until
the new one is whole.
"""

import argparse
import contextlib
import csv
import hashlib
import json
import os
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np
from sklearn.model_selection import GroupKFold

from .._version import __version__
from ..metrics import fold_average, labelling_scores
from ..model import ParsimoniousMRFClassifier, make_scene_pipeline
from ..persistence import (
    MODEL_FORMAT,  # the ``format`` entry of every model file
    UntrustedModelError,
    convert_model,
    read_model,
)
from ..persistence import save_model as _save_model
from ..utils._arguments import (
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    up_direction,
)
from ..utils._atomic import atomic_open, atomic_path, atomic_write_text, same_file

__all__ = ["main", "build_parser", "save_model", "load_model", "Progress", "CLIError",
           "MODEL_FORMAT"]

MODELS = ("node_only", "associative", "non_associative", "parsimonious")

_CONTEXT_RANGE = {"office": 0.3, "home": 0.6}  # the paper's best context ranges


def _kind_parts(kind):
    """The simulator's object-part map of a kind of room."""
    from ..pointcloud import HOME_OBJECT_PARTS, OFFICE_OBJECT_PARTS

    return {"office": OFFICE_OBJECT_PARTS, "home": HOME_OBJECT_PARTS}[kind]
#: what ``label`` writes its labelled cloud as (the formats with named per-point fields)
_LABELLED_EXTENSIONS = (".pcd", ".ply")

#: ``train --simulate`` and ``simulate`` draw their scans from different streams of
#: one ``--random-state`` (spawn keys of a numpy SeedSequence), so that, whatever the
#: seeds, the scans ``simulate`` writes were never trained on by ``train --simulate``
_SIMULATION_STREAMS = {"train": 1, "simulate": 2}


def _simulation_rng(random_state, purpose):
    """The random generator of the scans simulated by ``purpose`` (train, simulate)."""
    seq = np.random.SeedSequence(random_state, spawn_key=(_SIMULATION_STREAMS[purpose],))
    return np.random.default_rng(seq)


def _scan_hash(scene):
    """A fingerprint of a scan's points (float64, as read from a .ply/.pcd file): the
    model file keeps those of its training scans so that `label` can tell one."""
    points = np.ascontiguousarray(scene.points, dtype=np.float64)
    digest = hashlib.sha256(str(points.shape).encode())
    digest.update(points.tobytes())
    return digest.hexdigest()


def _warn_if_trained_on(record, scan, scan_path, progress):
    """A note (stderr, even when quiet) if the scan is one the model was trained on."""
    if _scan_hash(scan) in set(record.get("training_scan_hashes") or ()):
        progress.note(f"{scan_path} is one of the scans this model was trained on: how well "
                      "it is labelled says nothing of how well new scans will be")
        return True
    return False


class CLIError(Exception):
    """A problem the user can fix: printed as one line, exit ``code`` (default 2)."""

    def __init__(self, message, code=2):
        super().__init__(message)
        self.code = code


# -- progress -----------------------------------------------------------------------
class Progress:
    """Numbered stages with a percentage, on stderr (nothing when ``quiet``).

    On a terminal a stage's line is rewritten in place; in a log file every
    step of at least 10 % gets its own line.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> progress = Progress(n_stages=1, stream=out)
    >>> with progress.stage("segmenting", total=2) as st:
    ...     st.advance(); st.advance()
    >>> print(out.getvalue().splitlines()[-1][:30])
    [1/1] segmenting: done, 2/2 in
    """

    def __init__(self, n_stages=None, quiet=False, stream=None):
        self.n_stages = n_stages
        self.quiet = quiet
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._index = 0

    def log(self, msg):
        if not self.quiet:
            print(msg, file=self.stream, flush=True)

    def note(self, msg):
        """A warning worth reading: shown even when quiet."""
        print(f"note: {msg}", file=self.stream, flush=True)

    def stage(self, name, total=None):
        self._index += 1
        tag = f"[{self._index}/{self.n_stages}] " if self.n_stages else ""
        return _Stage(self, tag + name, total)


class _Stage:
    def __init__(self, progress, name, total):
        self.p, self.name, self.total = progress, name, total
        self.done, self.note, self._shown = 0, "", -1

    def __enter__(self):
        self.t0 = time.perf_counter()
        self._write(f"{self.name} ...", final=not self.p.tty)
        return self

    def advance(self, n=1):
        self.done += n
        if not self.total:
            return
        pct = int(100 * self.done / self.total)
        if self.p.tty or pct // 10 > self._shown // 10 and self.done < self.total:
            self._shown = pct
            self._write(f"{self.name}: {self.done}/{self.total} ({pct}%)", final=not self.p.tty)

    def __exit__(self, exc_type, exc, tb):
        secs = time.perf_counter() - self.t0
        count = f", {self.done}/{self.total}" if self.total else ""
        if exc_type is None:
            note = f"; {self.note}" if self.note else ""
            self._write(f"{self.name}: done{count} in {secs:.1f}s{note}", final=True)
        elif self.p.tty:
            self._write(f"{self.name}: failed after {secs:.1f}s", final=True)
        return False

    def _write(self, text, final):
        if self.p.quiet:
            return
        if self.p.tty:
            # rewrite the line in place; pad over a longer previous text
            self.p.stream.write("\r" + text.ljust(getattr(self, "_width", 0)))
            self._width = len(text)
            if final:
                self.p.stream.write("\n")
                self._width = 0
        else:
            self.p.stream.write(text + "\n")
        self.p.stream.flush()


# -- demo (the README's main job) ---------------------------------------------------
def _cross_validate(graphs, folds, make, log, name):
    """Fold-averaged scores and the model fitted on the first fold."""
    per = []
    first = None
    t0 = time.perf_counter()
    for f, (tr, te) in enumerate(folds):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UserWarning)
            clf = make().fit([graphs[i] for i in tr])
        capped = any("did not reach tol" in str(w.message) for w in caught)
        mrf = clf.steps[-1][1] if hasattr(clf, "steps") else clf
        state = "" if getattr(mrf, "converged_", True) else \
            ", stopped at max_iter" if capped else ", not certified"
        first = clf if f == 0 else first
        test = [graphs[i] for i in te]
        per.append(labelling_scores([g.labels for g in test], clf.predict(test)))
        log(f"  {name}: fold {f + 1}/{len(folds)} micro {100 * per[-1]['micro_recall']:.1f} "
            f"({time.perf_counter() - t0:.1f}s{state})")
    return fold_average(per), first


def _table(title, rows):
    print(f"\n{title}")
    print(f"{'model':18s} {'micro P':>8s} {'micro R':>8s} {'macro P':>8s} {'macro R':>8s}")
    for name, s in rows:
        print(f"{name:18s} {100 * s['micro_precision']:8.2f} {100 * s['micro_recall']:8.2f} "
              f"{100 * s['macro_precision']:8.2f} {100 * s['macro_recall']:8.2f}")


def _pipeline(args, potentials="parsimonious", parts=None, context_range=None):
    """The package's pipeline with the command line's settings."""
    edges = {} if context_range is None else {"edges__context_range": context_range}
    return make_scene_pipeline(
        n_jobs=args.n_jobs, **edges, mrf__C=args.C,
        mrf__potentials=potentials, mrf__object_parts=parts,
        mrf__train_inference=args.train_inference, mrf__inference=args.inference,
        mrf__tol=args.tol, mrf__max_iter=args.max_iter, mrf__random_state=args.random_state)


def demo(args):
    """Run the ``demo`` subcommand (see the module docstring)."""
    from ..plotting import plot_labelled_scene, point_labels
    from ..pointcloud import make_indoor_scenes, write_labelled_scene

    def log(msg):
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    out_dir = Path(args.out)
    kinds = args.kinds.split(",")
    unknown = [k for k in kinds if k not in _CONTEXT_RANGE]
    if unknown:
        raise CLIError(f"unknown kinds {unknown} in --kinds; choose from "
                       f"{', '.join(_CONTEXT_RANGE)}")
    data_files = _files_under(args.data) if args.data else []
    _refuse_overwriting([(f"{kind} {what}", out_dir / f"{kind}_prediction.{ext}")
                         for kind in kinds for what, ext in [("cloud", "ply"), ("picture", "png")]],
                        [("Cornell data file", f) for f in data_files])
    if args.data and not Path(args.data).is_dir():
        raise CLIError(f"Cornell data directory {args.data} does not exist")
    _output_dir(out_dir)
    t_start = time.perf_counter()
    for k, kind in enumerate(kinds):
        t = time.perf_counter()
        scenes = make_indoor_scenes(args.n_scenes, kind=kind,
                                    random_state=args.random_state + k)
        log(f"{kind}: simulated {len(scenes)} scenes, "
            f"{sum(s.n_points for s in scenes)} points ({time.perf_counter() - t:.1f}s)")
        t = time.perf_counter()
        recipe = _pipeline(args, context_range=_CONTEXT_RANGE[kind])
        scenes = recipe[:1].fit_transform(scenes)
        graphs = recipe[1:3].fit_transform(scenes)
        log(f"{kind}: segmented and featurised: {sum(g.n_nodes for g in graphs)} segments, "
            f"{sum(g.n_edges for g in graphs)} directed edges ({time.perf_counter() - t:.1f}s)")
        folds = list(GroupKFold(4).split(graphs, groups=np.arange(len(graphs))))
        rows, first_fold = [], {}
        for pot in MODELS:
            make = lambda pot=pot, kind=kind: _pipeline(
                args, pot, _kind_parts(kind), _CONTEXT_RANGE[kind])[3:]
            scores, first_fold[pot] = _cross_validate(graphs, folds, make, log,
                                                      f"{kind} {pot}")
            rows.append((pot, scores))
        _table(f"Simulated {kind} scenes, 4-fold CV ({len(graphs)} scenes):", rows)
        # a picture and a labelled cloud of a scene held out of the first
        # fold, labelled by that fold's parsimonious model
        i = int(folds[0][1][0])
        model = first_fold["parsimonious"]
        pred = point_labels(scenes[i], graphs[i], model.predict([graphs[i]])[0])
        # one palette (plotting.class_palette): class k of the model's classes gets
        # colour k in the .ply and in the .png alike
        classes = [_py(c) for c in model.classes_]
        ply = out_dir / f"{kind}_prediction.ply"
        png = out_dir / f"{kind}_prediction.png"
        with _writing("labelled cloud", ply), atomic_path(ply) as tmp:
            write_labelled_scene(scenes[i], tmp, pred, classes=classes)
        with _writing("picture", png):
            plot_labelled_scene(scenes[i], pred, path=png, classes=classes)
        log(f"{kind}: wrote {ply} and {png}")
    log(f"done in {time.perf_counter() - t_start:.0f}s")
    if args.data:
        from ..datasets import load_cornell

        b = load_cornell(args.data, "home", edge_features="paper")
        parts = [[b.class_names[c] for c in obj] for obj in b.object_parts]
        rows = []
        for pot in args.cornell_models.split(","):
            make = lambda pot=pot: ParsimoniousMRFClassifier(  # noqa: E731
                C=args.cornell_C, potentials=pot, object_parts=parts, n_jobs=args.n_jobs,
                time_limit=30.0)
            rows.append((pot, _cross_validate(b.graphs, b.folds, make, log, pot)[0]))
        _table("Cornell home scenes (authors' 4 folds):", rows)
    return 0


# -- model files --------------------------------------------------------------------
def _py(v):
    """numpy scalars as Python ones (for a readable, version-proof record)."""
    return v.item() if isinstance(v, np.generic) else v


def save_model(path, pipeline, **info):
    """Write a fitted pipeline and what it was trained on to a model file.

    :func:`sklearn_scenecrf.persistence.save_model`, whose record also holds
    the keyword arguments (``scenecrf train`` gives ``kind``,
    ``context_range``, ``object_parts``, ``potentials``, ``source``,
    ``n_scenes``, ``n_segments``, ``training_scan_hashes`` (a SHA-256 of each
    training scan's points, by which ``label`` and ``find`` tell a training
    scan), ``attribute_names`` (``None`` for a class model), ``settings`` and
    ``fit``).

    Parameters
    ----------
    path : str or Path
    pipeline : sklearn.pipeline.Pipeline
        Fitted; its last step has ``classes_``.
    **info
        Extra entries, JSON-like values.

    Returns
    -------
    path : Path
    """
    return _save_model(path, pipeline, **info)


def _is_zip(path):
    """Whether a file begins as a zip archive, the current model format (the legacy
    format is a joblib pickle)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(4) in (b"PK\x03\x04", b"PK\x05\x06")
    except OSError:
        return False


def _model_error(exc, path, command=None):
    """A refusal of :func:`~sklearn_scenecrf.persistence.read_model` or
    ``convert_model`` as a one-line CLIError, in the command line's words."""
    if isinstance(exc, UntrustedModelError) and not _is_zip(path):
        # a legacy pickle without --trusted (a zip naming foreign types is refused
        # whatever --trusted says: its message names them)
        how = (f"rerun with --trusted, or convert it once with `scenecrf convert-model {path} "
               "NEW --trusted`" if command is None else "rerun with --trusted")
        return CLIError(f"{path} is a pickle (joblib) file, the legacy model format: reading "
                        "it runs whatever code it holds, so it is read only with --trusted; "
                        f"if you made the file or trust where it came from, {how}")
    return CLIError(str(exc))


def load_model(path, *, trusted=False):
    """Read a model file written by :func:`save_model` (``scenecrf train``).

    :func:`sklearn_scenecrf.persistence.read_model`: a file of the current
    format loads without running code from it; one of the legacy pickle
    format runs code from the file when it is read, so it is read only with
    ``trusted=True`` (``--trusted``).

    Returns
    -------
    record : dict
        The record of :func:`sklearn_scenecrf.persistence.read_model`, with
        the pipeline under ``"pipeline"`` as well as ``"estimator"``.

    Raises
    ------
    CLIError
        If the file is missing, damaged, not a model file of this package,
        written by an incompatible release of it, or a legacy file not
        ``trusted`` (the message says which).
    """
    try:
        with warnings.catch_warnings():
            # one line per problem on stderr, not a Python warning
            warnings.simplefilter("ignore")
            record = read_model(path, trusted=trusted)
    except FileNotFoundError:
        raise CLIError(f"no such model file: {path}") from None
    except ValueError as exc:  # ModelVersionError and UntrustedModelError too
        raise _model_error(exc, path) from None
    except OSError as exc:  # a directory, an unreadable file
        raise CLIError(f"cannot read the model file {path}: {exc.strerror or exc}",
                       code=_os_error_code(exc)) from None
    record["pipeline"] = record["estimator"]
    return record


# -- argument types -----------------------------------------------------------------
def _image_size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 160x120, got {text!r}"
                                         ) from None
    if w < 2 or h < 2:
        raise argparse.ArgumentTypeError(f"width and height must be >= 2, got {text}")
    return w, h


def _inference_name(text):
    from ..inference import get_inference

    if text == "auto":  # loss-augmented inference only: exact MIP with cheap rounds first
        return text
    try:
        get_inference(text)
    except (TypeError, ValueError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


# -- shared steps ---------------------------------------------------------------------
def _scan_files(inputs):
    """The scans named: files, S3DIS room folders (with ``Annotations/``), and the
    point files and rooms in other directories (not recursively), sorted."""
    from ..pointcloud import SUPPORTED_EXTENSIONS

    def is_room(q):
        return (q / "Annotations").is_dir()

    files = []
    for raw in inputs:
        p = Path(raw)
        if p.is_dir() and is_room(p):
            files.append(p)
        elif p.is_dir():
            found = sorted(q for q in p.iterdir()
                           if (q.is_file() and q.suffix.lower() in SUPPORTED_EXTENSIONS)
                           or (q.is_dir() and is_room(q)))
            if not found:
                raise CLIError(f"{p} holds no point files ({', '.join(SUPPORTED_EXTENSIONS)}) "
                               "or S3DIS rooms")
            files += found
        elif p.exists():
            files.append(p)
        else:
            raise CLIError(f"no such file or directory: {p}")
    return files


def _read(path, **kwargs):
    """read_scene with its errors (which name the file) as one-line CLI errors."""
    from ..pointcloud import read_scene

    try:
        return read_scene(path, **kwargs)
    except FileNotFoundError as exc:
        raise CLIError(str(exc)) from None
    except ImportError as exc:  # e.g. a .las file without the [las] extra
        raise CLIError(f"cannot read the scan {path}: {exc}") from None
    except ValueError as exc:
        raise CLIError(f"cannot read the scan: {exc}") from None
    except OSError as exc:  # a directory, no permission
        raise CLIError(f"cannot read the scan {path}: {exc.strerror or exc}",
                       code=_os_error_code(exc)) from None


def _read_object_parts(path):
    """One object per line: its part classes, separated by spaces or commas."""
    p = Path(path)
    if not p.is_file():
        raise CLIError(f"no such object-parts file: {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CLIError(f"cannot read the object-parts file {p}: {exc}") from None
    parts = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].replace(",", " ").split()
        if line:
            parts.append(line)
    if not parts:
        raise CLIError(f"{p}: no objects in the object-parts file (one object per line, "
                       "its part classes separated by spaces or commas)")
    return parts


def _parts_for(parts, classes_are_int, where):
    """Part names as the labels are typed (Cornell-style files have integer labels)."""
    if parts is None or not classes_are_int:
        return parts
    try:
        return [[int(c) for c in obj] for obj in parts]
    except ValueError:
        raise CLIError(f"{where}: the scans have integer labels, so the object parts must be "
                       "integers too") from None


def _as_file_scene(scene):
    """A simulated scene as a .ply file would give it back: no images or camera poses."""
    return scene.replace(images=None, pixels=None, cameras=None, intrinsics=None)


def _check_writable(path, what):
    path = Path(path)
    if path.is_dir():
        raise CLIError(f"{what} {path} is a directory; give a file name")
    if not path.parent.exists():
        raise CLIError(f"cannot write the {what} {path}: directory {path.parent} does not exist")
    if not path.parent.is_dir():
        raise CLIError(f"cannot write the {what} {path}: {path.parent} is not a directory")
    return path


def _refuse_overwriting(outputs, inputs):
    """Refuse (CLIError, exit 2) an output that is one of the inputs, or two outputs
    that are one file, before any work.

    ``outputs`` and ``inputs`` are ``(what, path)`` pairs; a None path is skipped.
    An output directory is given by the files that would be written in it.
    """
    outputs = [(what, Path(p)) for what, p in outputs if p is not None]
    inputs = [(what, Path(p)) for what, p in inputs if p is not None]
    for what, out in outputs:
        for in_what, src in inputs:
            if same_file(out, src):
                same = "" if os.path.abspath(out) == os.path.abspath(src) else \
                    f" (the same file as {out})"
                raise CLIError(f"refusing to write the {what} {out} over the {in_what} "
                               f"{src}{same}, an input of this command; write it elsewhere")
    for i, (what, out) in enumerate(outputs):
        for other, earlier in outputs[:i]:
            if same_file(out, earlier):
                raise CLIError(f"the {other} and the {what} would both be written to {out}; "
                               "give them different paths")


def _files_under(folder):
    """The files in a data directory and its subdirectories (an input of demo, reproduce)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return [f for f in folder.rglob("*") if f.is_file()]


@contextlib.contextmanager
def _writing(what, path):
    """An OSError while writing ``path`` as one line naming it (exit 2)."""
    try:
        yield
    except OSError as exc:
        raise CLIError(f"cannot write the {what} {path}: {exc.strerror or exc}",
                       code=_os_error_code(exc)) from None


def _os_error_code(exc):
    """2 for a path the user can fix (missing, a directory, no permission), else 1."""
    return 2 if isinstance(exc, (FileNotFoundError, FileExistsError, IsADirectoryError,
                                 NotADirectoryError, PermissionError)) else 1


def _load_and_check(args, progress):
    with progress.stage("loading the model") as st:
        record = load_model(args.model, trusted=args.trusted)
        st.note = f"{len(record['classes'])} classes"
    if record.get("version") != __version__:
        progress.note(f"{args.model} was saved by sklearn-scenecrf "
                     f"{record.get('version')}, this is {__version__}")
    return record


def _describe(record):
    """One line on what a model file holds (what `train` recorded)."""
    kind = record.get("kind") or "scans of no stated kind"
    cr = record.get("context_range")
    return (f"model: sklearn-scenecrf {record.get('version')}, {kind}, "
            f"{len(record['classes'])} "
            f"{'attributes' if record.get('attribute_names') else 'classes'}, "
            f"{record.get('potentials', '?')} potentials, "
            f"context range {cr if cr is None else format(cr, 'g')} m, trained on "
            f"{record.get('n_scenes', '?')} scans ({record.get('created', '?')})")


def _predict(record, scan, progress, inference=None):
    from ..search import predict_segments

    model = record["pipeline"]
    if inference is not None:
        model.steps[-1][1].set_params(inference=inference)
    with progress.stage("labelling (segments, features, inference)") as st:
        t = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UserWarning)
            pred = predict_segments(model, scan)
        seconds = time.perf_counter() - t
        st.note = f"{len(pred.labels)} segments"
    for msg in dict.fromkeys(str(w.message) for w in caught):
        progress.note(f"{msg}")
    return pred, seconds


# -- train ----------------------------------------------------------------------------
def cmd_train(args, parser):
    from ..pointcloud import make_indoor_scenes

    if bool(args.scans) == (args.simulate is not None):
        raise CLIError("give labelled scans (files or directories) or --simulate N, "
                       "not both" if args.scans else
                       "nothing to train on: give labelled scans (files or directories) or "
                       "--simulate N")
    files = _scan_files(args.scans) if args.simulate is None else []
    _refuse_overwriting([("model file", args.out)],
                        [("scan", f) for f in files] + [("object-parts file", args.object_parts)])
    out = _check_writable(args.out, "model file")
    parts = _read_object_parts(args.object_parts) if args.object_parts else None
    kind = args.kind or ("office" if args.simulate is not None else None)
    kind_parts = parts is None and kind is not None
    if kind_parts:
        parts = _kind_parts(kind)
    context_range = args.context_range or _CONTEXT_RANGE.get(kind, 0.6)
    progress = Progress(n_stages=5, quiet=args.quiet)
    t_start = time.perf_counter()

    if args.simulate is not None:
        with progress.stage(f"simulating {args.simulate} {kind} scans") as st:
            scenes = [_as_file_scene(s) for s in make_indoor_scenes(
                args.simulate, kind=kind, n_views=args.n_views, image_size=args.image_size,
                random_state=_simulation_rng(args.random_state, "train"))]
            st.note = f"{sum(s.n_points for s in scenes)} points"
        source = f"simulated {kind} scans (random_state={args.random_state})"
    else:
        scenes = []
        with progress.stage(f"reading {len(files)} scans", total=len(files)) as st:
            for f in files:
                s = _read(f)
                if s.labels is None or not s.labelled.any():
                    raise CLIError(f"{f}: no per-point labels (a 'labels' or 'label' field); "
                                   "train needs labelled scans")
                scenes.append(s)
                st.advance()
            st.note = f"{sum(s.n_points for s in scenes)} points"
        kinds = {s.labels.dtype.kind in "US" for s in scenes}
        if len(kinds) > 1:
            raise CLIError("the scans mix string and integer labels; use one kind of label")
        source = ", ".join(str(f) for f in files[:5]) + (", ..." if len(files) > 5 else "")
    int_labels = scenes[0].labels.dtype.kind in "iu"
    if kind_parts and int_labels:
        # the built-in maps name classes; integer-labelled scans need --object-parts
        progress.note(f"the scans have integer labels, so the {kind} object parts "
                     "(class names) are not used; give --object-parts with integers")
        parts = None
    parts = _parts_for(parts, int_labels, args.object_parts)

    attribute_names = None
    if args.attributes:
        scenes, attribute_names = _with_attributes(scenes, kind)
        parts = None  # object parts group classes; attributes have none
        from ..inference import SINGLE_LABEL_ONLY

        if args.inference in SINGLE_LABEL_ONLY:
            if args.inference != "qpbo_complete":  # the default
                raise CLIError(f"--inference {args.inference} labels one class a segment; "
                               "with --attributes use qpbo, lp or mip")
            args.inference = "qpbo"
    pipe = _pipeline(args, args.potentials, parts, context_range)
    pipe.set_params(segment__up=args.up)
    if args.attributes:
        pipe.set_params(mrf__multilabel=True)
    # the stages below report the per-scene work; verbose adds the learner's own bar
    pipe.set_params(mrf__verbose=args.verbose)
    segmenter = pipe.named_steps["segment"].fit(scenes)
    with progress.stage("segmenting", total=len(scenes)) as st:
        segmented = []
        for s in scenes:
            segmented.append(segmenter.transform([s])[0])
            st.advance()
    nodes = pipe.named_steps["nodes"].fit(segmented)
    edges = pipe.named_steps["edges"]
    with progress.stage("node features and context edges", total=len(segmented)) as st:
        graphs = []
        step = max(1, args.n_jobs)  # a chunk per round of workers keeps them busy
        for k in range(0, len(segmented), step):
            g = nodes.transform(segmented[k:k + step])
            graphs += edges.fit(g).transform(g)
            st.advance(len(g))
        st.note = (f"{sum(g.n_nodes for g in graphs)} segments, "
                   f"{sum(g.n_edges for g in graphs)} directed edges")
    binner, clf = pipe.named_steps["bins"], pipe.named_steps["mrf"]
    with progress.stage("learning the MRF (cutting plane)") as st:
        with warnings.catch_warnings(record=True) as caught, _package_log(args.verbose):
            warnings.simplefilter("always", UserWarning)
            binned = binner.fit(graphs).transform(graphs)
            clf.fit(binned)
        st.note = (f"{clf.n_iter_} rounds, "
                   f"{_learning_state(clf)}")
    clf.set_params(verbose=0)  # the saved model labels quietly
    for msg in dict.fromkeys(str(w.message) for w in caught):
        progress.note(f"{msg}")
    with progress.stage("saving") as st, _writing("model file", out):
        save_model(out, pipe, kind=kind, context_range=float(context_range),
                   object_parts=[[_py(c) for c in obj] for obj in parts] if parts else None,
                   potentials=args.potentials, source=source, n_scenes=len(scenes),
                   attribute_names=attribute_names,
                   training_scan_hashes=[_scan_hash(s) for s in scenes],
                   n_segments=int(sum(g.n_nodes for g in graphs)),
                   settings={"C": args.C, "inference": args.inference,
                             "train_inference": args.train_inference, "tol": args.tol,
                             "max_iter": args.max_iter},
                   fit={"seconds": round(time.perf_counter() - t_start, 2),
                        "n_iter": int(clf.n_iter_), "converged": bool(clf.converged_)})
        st.note = str(out)
    what = "attributes" if attribute_names is not None else "classes"
    print(f"trained on {len(scenes)} scans ({source}): {len(clf.classes_)} {what}, "
          f"{sum(g.n_nodes for g in graphs)} segments, {args.potentials} potentials, "
          f"context range {context_range:g} m")
    print(f"learning: {clf.n_iter_} rounds, "
          f"{_learning_state(clf)}; "
          f"total {time.perf_counter() - t_start:.1f} s")
    if attribute_names is not None:
        print(f"attributes: {' '.join(attribute_names)}")
    else:
        print(f"classes: {' '.join(str(c) for c in clf.classes_)}")
    print(f"wrote {out}")
    return 0


def _with_attributes(scenes, kind):
    """The scans with per-point attributes (their own, or their classes' by the paper's map)."""
    from ..crf import ATTRIBUTES, attribute_matrix

    out, names = [], None
    for s in scenes:
        if s.attributes is None:
            if kind is None or s.labels is None or s.labels.dtype.kind not in "US":
                raise CLIError(f"{s.name}: no attr_<name> fields; give --kind office or home "
                               "to take the paper's attributes of the scan's class names")
            A = np.zeros((s.n_points, len(ATTRIBUTES)), dtype=np.int8)
            known = s.labelled
            try:
                A[known] = attribute_matrix(s.labels[known], kind=kind)
            except ValueError as exc:
                raise CLIError(f"{s.name}: {exc}; give the scans attr_<name> fields") from None
            s = s.replace(attributes=A, attribute_names=ATTRIBUTES)
        these = tuple(str(a) for a in s.attribute_names)
        if names is not None and these != names:
            raise CLIError(f"{s.name} has the attributes {', '.join(these)}, the scans before "
                           f"it {', '.join(names)}: give every scan the same ones")
        names = these
        out.append(s)
    return out, list(names)


def _package_log(verbose):
    """The package's log records on stderr while learning, at ``-vv``."""
    from ..utils._progress import log_records_to

    return log_records_to(sys.stderr, fmt="scenecrf: %(message)s") if verbose >= 2 \
        else contextlib.nullcontext()


def _learning_state(clf):
    """How learning ended, in the words of the progress lines."""
    if clf.converged_:
        return f"converged (certified gap {clf.duality_gap_:.2g})"
    if clf.n_iter_ >= getattr(clf.learner_, "max_iter", clf.max_iter):
        return "stopped at --max-iter"
    return "stopped, not certified"


def _output_dir(path):
    """The directory, created if missing (as the demo's ``--out`` is)."""
    out_dir = Path(path)
    if out_dir.exists() and not out_dir.is_dir():
        raise CLIError(f"output directory {out_dir} is a file")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"cannot create the output directory {out_dir}: {exc.strerror}") from None
    return out_dir


# -- label ----------------------------------------------------------------------------
def cmd_label(args, parser):
    from ..pointcloud import write_labelled_scene

    scan_path = Path(args.scan)
    out_dir = Path(args.out_dir)
    ply = Path(args.ply or out_dir / f"{scan_path.stem}_labelled.ply")
    table = Path(args.csv or out_dir / f"{scan_path.stem}_segments.csv")
    png = Path(args.png or out_dir / f"{scan_path.stem}_labelled.png")
    _refuse_overwriting([("labelled cloud", ply), ("segment table", table), ("picture", png)],
                        [("model file", args.model), ("scan", scan_path)])
    if ply.suffix.lower() not in _LABELLED_EXTENSIONS:
        raise CLIError(f"the labelled cloud {ply} must end in .ply or .pcd")
    _output_dir(out_dir)
    for path, what in [(ply, "labelled cloud"), (table, "segment table"), (png, "picture")]:
        _check_writable(path, what)
    progress = Progress(n_stages=4, quiet=args.quiet)
    record = _load_and_check(args, progress)
    with progress.stage("reading the scan") as st:
        scan = _read(scan_path)
        st.note = f"{scan.n_points} points"
    trained_on = _warn_if_trained_on(record, scan, scan_path, progress)
    if args.up is not None:
        record["pipeline"].set_params(segment__up=args.up)
    if record.get("attribute_names"):
        return _label_attributes(record, scan, scan_path, ply, table, progress, args.inference)
    pred, seconds = _predict(record, scan, progress, args.inference)
    # one palette for the .ply, the .png and `scenecrf view`'s page (plotting.class_palette):
    # class k of the model's classes gets colour k; the .ply records string classes, so
    # integer ones keep their own colour (label k: colour k), which a file read back gives
    classes = [_py(c) for c in pred.classes] if pred.classes.dtype.kind in "US" else None
    with progress.stage("writing") as st:
        per_point = pred.point_labels(
            unsegmented="nearest" if args.label_unsegmented else "mark")
        with _writing("labelled cloud", ply), atomic_path(ply) as tmp:
            write_labelled_scene(_in_scan_coordinates(pred.scene, scan), tmp, per_point,
                                 classes=classes)
        with _writing("segment table", table), \
                atomic_open(table, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["segment_id", "label", "n_points", "centroid_x", "centroid_y",
                        "centroid_z", "score"])
            for sid, lab, n, c, s in zip(pred.segment_ids, pred.labels, pred.n_points,
                                         _to_scan(pred.centroids, pred.scene), pred.scores):
                w.writerow([int(sid), _py(lab), int(n), f"{c[0]:.4f}", f"{c[1]:.4f}",
                            f"{c[2]:.4f}", "" if not np.isfinite(s) else f"{s:.6g}"])
        import matplotlib.pyplot as plt

        from ..plotting import plot_labelled_scene

        # ground truth beside the prediction when the scan has labels
        with _writing("picture", png):
            plt.close(plot_labelled_scene(pred.scene, per_point, path=png, classes=classes))
        st.note = f"{ply}, {table}, {png}"

    n_free = int(np.sum(pred.scene.segments < 0))
    print(_describe(record))
    print(f"{scan_path.name}: {scan.n_points} points, {len(pred.labels)} segments "
          f"({n_free} points in no segment); labelled in {seconds:.1f} s")
    if pred.graph.labels is not None and scan.labelled.any():
        truth = np.asarray(pred.graph.labels)
        known = truth != ("" if truth.dtype.kind in "US" else -1)
        acc = np.mean(truth[known].astype(str) == pred.labels[known].astype(str))
        print(f"against the scan's own labels: {100 * acc:.1f} % of segments right"
              + (" (a training scan of the model)" if trained_on else ""))
    seg_vals, seg_counts = np.unique(pred.labels.astype(str), return_counts=True)
    pt_vals, pt_counts = np.unique(per_point.astype(str), return_counts=True)
    points = dict(zip(pt_vals.tolist(), pt_counts.tolist()))
    width = max([5] + [len(v) for v in seg_vals])
    print(f"{'class':{width}s} {'segments':>8s} {'points':>9s}")
    for v, c in sorted(zip(seg_vals.tolist(), seg_counts.tolist()), key=lambda t: -t[1]):
        print(f"{v:{width}s} {c:8d} {points.get(v, 0):9d}")
    print(f"wrote {ply} (coloured by class), {table} and {png}")
    return 0


def _to_scan(xyz, segmented):
    """Coordinates of the segmented (gravity-aligned) scene back in the scan's own."""
    R = segmented.metadata.get("gravity_rotation")
    return xyz if R is None else np.asarray(xyz) @ np.asarray(R)


def _in_scan_coordinates(segmented, scan):
    """The segmented scene in the scan's own coordinates (``up`` rotated it)."""
    if segmented.normals is None:
        return scan.replace(segments=segmented.segments)
    return scan.replace(segments=segmented.segments,
                        normals=_to_scan(segmented.normals, segmented))


def _label_attributes(record, scan, scan_path, ply, table, progress, inference=None):
    """``label`` with an attribute model: every segment's attributes (no picture)."""
    from ..pointcloud import write_scene

    model, names = record["pipeline"], record["attribute_names"]
    if inference is not None:
        model.named_steps["mrf"].set_params(inference=inference)
    t = time.perf_counter()
    with progress.stage("labelling") as st:
        segmented = model[:1].transform([scan])
        (graph,) = model[1:-1].transform(segmented)
        (Y,) = model[-1].predict([graph])
        seconds = time.perf_counter() - t
        st.note = f"{graph.n_nodes} segments in {seconds:.1f} s"
    scene = segmented[0]
    row_of = np.full(int(scene.segments.max()) + 2, -1)
    row_of[np.asarray(graph.segment_ids)] = np.arange(graph.n_nodes)
    rows = row_of[scene.segments]  # -1 (no segment) picks the last, unused slot
    per_point = np.where((rows >= 0)[:, None], np.vstack([Y, np.zeros((1, len(names)))])[rows],
                         0).astype(np.int8)
    words = [";".join(n for n, on in zip(names, y) if on) for y in Y]
    point_words = np.array(words + [""], dtype=object)[rows].astype(str)
    with progress.stage("writing") as st:
        with _writing("labelled cloud", ply), atomic_path(ply) as tmp:
            write_scene(_in_scan_coordinates(scene, scan).replace(
                labels=point_words, attributes=per_point, attribute_names=names), tmp)
        centroids = graph.metadata.get("centroids")
        centroids = None if centroids is None else _to_scan(centroids, scene)
        with _writing("segment table", table), \
                atomic_open(table, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["segment_id", "attributes", "n_points", "centroid_x", "centroid_y",
                        "centroid_z", *names])
            counts = np.bincount(rows[rows >= 0], minlength=graph.n_nodes)
            for k, sid in enumerate(graph.segment_ids):
                c = centroids[k] if centroids is not None else (np.nan,) * 3
                w.writerow([int(sid), words[k], int(counts[k]), f"{c[0]:.4f}", f"{c[1]:.4f}",
                            f"{c[2]:.4f}", *map(int, Y[k])])
        st.note = f"{ply}, {table}"
    print(_describe(record))
    print(f"{scan_path.name}: {scan.n_points} points, {graph.n_nodes} segments; attributes "
          f"predicted in {seconds:.1f} s")
    for k, sid in enumerate(graph.segment_ids):
        print(f"segment {int(sid)}: {words[k].replace(';', ', ') or '(none)'}")
    share = Y.mean(axis=0) if len(Y) else np.zeros(len(names))
    print("share of segments with each attribute: "
          + ", ".join(f"{n} {100 * v:.0f} %" for n, v in zip(names, share)))
    print(f"wrote {ply} (attr_<name> fields, labels = the attributes) and {table}")
    return 0


# -- find -----------------------------------------------------------------------------
def cmd_find(args, parser):
    from ..search import find_objects

    json_path = args.json if args.json and args.json != "-" else None
    _refuse_overwriting([("JSON file", json_path), ("picture", args.png)],
                        [("model file", args.model), ("scan", args.scan),
                         ("object-parts file", args.object_parts)])
    if json_path:
        _check_writable(json_path, "JSON file")
    if args.png:
        _check_writable(args.png, "picture")
    progress = Progress(n_stages=3, quiet=args.quiet)
    record = _load_and_check(args, progress)
    names = [str(c) for c in record["classes"]]
    if args.label not in names:
        raise CLIError(f"unknown class {args.label!r}; the model knows: {', '.join(names)}")
    parts = _read_object_parts(args.object_parts) if args.object_parts else None
    with progress.stage("reading the scan") as st:
        scan = _read(args.scan)
        st.note = f"{scan.n_points} points"
    _warn_if_trained_on(record, scan, args.scan, progress)
    pred, seconds = _predict(record, scan, progress)
    if parts is not None:
        parts = _parts_for(parts, pred.classes.dtype.kind in "iu", args.object_parts)
        unknown = sorted({str(c) for obj in parts for c in obj} - set(names))
        if unknown:
            progress.note(f"{args.object_parts} names classes the model never saw, which no "
                          f"segment can have: {', '.join(unknown)}; the model knows: "
                          f"{', '.join(names)}")
    objects = find_objects(None, pred, args.label, object_parts=parts, max_gap=args.max_gap,
                           whole_object=not args.parts_only)
    report = {"scan": str(args.scan), "model": str(args.model),
              "model_version": record.get("version"), "model_kind": record.get("kind"),
              "class": args.label, "max_gap": args.max_gap, "seconds": round(seconds, 3),
              "objects": [o.to_dict() for o in objects]}
    to_stdout = args.json == "-"
    out = sys.stderr if to_stdout else sys.stdout
    print(_describe(record), file=out)
    if not objects:
        print(f"no {args.label!r} found in {args.scan} ({len(pred.labels)} segments "
              f"labelled in {seconds:.1f} s)", file=out)
    else:
        print(f"{len(objects)} object(s) with {args.label!r} in {args.scan} "
              f"(labelled in {seconds:.1f} s):", file=out)
        print(f"{'rank':>4s} {'score':>9s} {'points':>7s} {'segs':>4s}  "
              f"{'centroid x, y, z (m)':>22s}  {'extent dx, dy, dz (m)':>21s}  parts", file=out)
        for r, o in enumerate(objects, 1):
            score = "-" if not np.isfinite(o.score) else f"{o.score:.4g}"
            c, e = o.centroid, o.extent
            print(f"{r:4d} {score:>9s} {o.n_points:7d} {len(o.segment_ids):4d}  "
                  f"{c[0]:6.2f} {c[1]:6.2f} {c[2]:6.2f}        {e[0]:5.2f} {e[1]:5.2f} "
                  f"{e[2]:5.2f}      {','.join(str(p) for p in o.parts)}", file=out)
    if args.json:
        text = json.dumps(report, indent=1)
        if to_stdout:
            print(text)
        else:
            with _writing("JSON file", json_path):
                atomic_write_text(json_path, text + "\n")
            print(f"wrote {args.json}", file=out)
    if args.png:
        from ..plotting import plot_objects

        with _writing("picture", args.png):
            plot_objects(pred.scene, objects, path=args.png,
                         title=f"{args.label} in {Path(args.scan).name}")
        print(f"wrote {args.png}", file=out)
    return 0


# -- simulate -------------------------------------------------------------------------
def cmd_simulate(args, parser):
    from ..pointcloud import make_indoor_scenes, write_scene

    out_dir = _output_dir(args.out_dir)
    progress = Progress(n_stages=2, quiet=args.quiet)
    with progress.stage(f"simulating {args.n_scans} {args.kind} scans"):
        scenes = make_indoor_scenes(args.n_scans, kind=args.kind, n_views=args.n_views,
                                    image_size=args.image_size,
                                    random_state=_simulation_rng(args.random_state, "simulate"))
    with progress.stage("writing", total=len(scenes)) as st:
        paths = []
        for s in scenes:
            path = out_dir / f"{args.prefix}{s.name}.ply"
            with _writing("scan", path), atomic_path(path) as tmp:
                write_scene(s, tmp)
            paths.append(path)
            st.advance()
    for s, p in zip(scenes, paths):
        print(f"{p}: {s.n_points} points, {len(np.unique(s.labels))} classes")
    return 0


# -- reproduce ------------------------------------------------------------------------
def cmd_reproduce(args, parser):
    from ..datasets import default_data_dir
    from ..experiments import run_from_args

    if args.data is None:
        found = default_data_dir()
        if found is None:
            raise CLIError("Cornell data not found: pass --data DIR or set "
                           "SCENECRF_CORNELL_DIR (looked in $SCENECRF_CORNELL_DIR and "
                           f"{Path.cwd() / '..' / 'shared' / 'data' / 'cornell'}); it is not "
                           "shipped with the package")
        args.data = str(found)
    elif not Path(args.data).is_dir():
        raise CLIError(f"Cornell data directory {args.data} does not exist")
    if args.json:
        _refuse_overwriting([("JSON file", args.json)],
                            [("Cornell data file", f) for f in _files_under(args.data)])
        _check_writable(args.json, "JSON file")
    progress = Progress(quiet=args.quiet)
    progress.log(f"Cornell data: {args.data}")
    t = time.perf_counter()
    try:
        run_from_args(args, progress.log)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    progress.log(f"done in {time.perf_counter() - t:.0f}s")
    return 0


# -- convert-model --------------------------------------------------------------------
def cmd_convert_model(args, parser):
    src, dst = Path(args.old), Path(args.new)
    _refuse_overwriting([("new model file", dst)], [("old model file", src)])
    if not src.exists():
        raise CLIError(f"no such model file: {src}")
    if not src.is_file():
        raise CLIError(f"the model file {src} is not a file")
    if _is_zip(src):
        raise CLIError(f"{src} is not a legacy model file (it is a zip archive, the current "
                       "format, or no model file): there is nothing to convert; `label` and "
                       "`find` read a model file of the current format without --trusted")
    _check_writable(dst, "new model file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # one line per problem, not a Python warning
            with _writing("new model file", dst):
                convert_model(src, dst, trusted=args.trusted)
    except ValueError as exc:  # not a model file, another release, untrusted
        raise _model_error(exc, src, "convert-model") from None
    print(f"wrote {dst} (converted from {src})")
    return 0


# -- parser ---------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """An argument error is one line on stderr (exit 2), not the usage and the error."""

    def error(self, message):
        message = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _debug_options(p, default):
    """``--debug`` and its alias ``--traceback``, before or after the subcommand."""
    p.add_argument("--debug", "--traceback", dest="debug", action="store_true", default=default,
                   help="on an error, also print the Python traceback")


def _trusted_option(p):
    p.add_argument("--trusted", action="store_true",
                   help="read a model file of the legacy pickle (joblib) format, which runs "
                        "whatever code the file holds: only for files you made or trust")


class _FORMATTER(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a default only where there is one worth showing."""

    def _get_help_string(self, action):
        if action.default is None or isinstance(action.default, (bool, tuple)):
            return action.help
        return super()._get_help_string(action)


def _add_model_options(p):
    from ..crf import POTENTIALS
    from ..inference import INFERENCE_METHODS

    g = p.add_argument_group("model")
    g.add_argument("--C", type=positive_float, default=1.0,
                   help="slack weight of the structural SVM (search it over decades)")
    g.add_argument("--potentials", choices=POTENTIALS, default="parsimonious",
                   help="which class pairs the edge features are used on")
    g.add_argument("--object-parts", metavar="FILE", default=None,
                   help="object-part map: one object per line, its part classes separated by "
                        "spaces or commas ('#' starts a comment); default the --kind's parts "
                        "when --kind is given")
    g.add_argument("--context-range", type=positive_float, default=None, metavar="METRES",
                   help="join segments whose closest points are closer than this; default "
                        "0.3 for office, 0.6 for home and for scans of no --kind")
    g.add_argument("--inference", type=_inference_name, default="qpbo_complete",
                   help=f"inference when labelling: one of {', '.join(INFERENCE_METHODS)} "
                        "(mip is exact and slower)")
    g.add_argument("--train-inference", type=_inference_name, default="auto",
                   help="loss-augmented inference while learning (auto: compiled graph cut, "
                        "then the exact MIP, which certifies convergence)")
    g.add_argument("--tol", type=nonnegative_float, default=0.05,
                   help="stop learning when no constraint is violated by more than this share "
                        "of segments")
    g.add_argument("--max-iter", type=positive_int, default=100,
                   help="at most this many rounds of the cutting plane")


def build_parser():
    """The ``scenecrf`` argument parser with every subcommand."""
    p = _Parser(prog="scenecrf", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"sklearn-scenecrf {__version__}")
    _debug_options(p, default=False)
    common = argparse.ArgumentParser(add_help=False)
    _debug_options(common, default=argparse.SUPPRESS)  # keeps a --debug given before
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name, **kwargs):
        return sub.add_parser(name, parents=[common], **kwargs)

    d = add("demo", help="cross-validate the four models on built-in data")
    d.add_argument("--n-scenes", type=int, default=8, help="simulated scenes per kind")
    d.add_argument("--kinds", default="office,home")
    d.add_argument("--C", type=float, default=1.0)
    d.add_argument("--train-inference", default="auto")
    d.add_argument("--inference", default="qpbo_complete")
    d.add_argument("--tol", type=float, default=0.08)
    d.add_argument("--max-iter", type=int, default=300)
    d.add_argument("--out", default="scenecrf_demo", help="directory for the .ply and .png")
    d.add_argument("--random-state", type=int, default=0)
    d.add_argument("--n-jobs", type=int, default=2, help="worker processes (default 2)")
    d.add_argument("--data", default=None, help="Cornell data directory (optional)")
    d.add_argument("--cornell-models", default="node_only",
                   help="comma-separated models to run on the Cornell data")
    d.add_argument("--cornell-C", type=float, default=100.0)
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=lambda args, parser: _run_demo(args, d))

    t = add(
        "train", formatter_class=_FORMATTER,
        help="learn a model from labelled scans and save it",
        description="Learn a model from labelled scans and save it as a model file.  The "
                    "pipeline is the demo's: segmentation by normal smoothness and "
                    "continuity, node features N1-N9, context edges E1-E8, quantile-stump "
                    "binning, and the MRF learned by the 1-slack structural SVM.  Scans come "
                    "from .pcd/.ply files with per-point labels (a 'labels' field with class "
                    "names, or Cornell's integer 'label' field) or are simulated "
                    "(--simulate); simulated scans are used as a .ply file holds them (no "
                    "images or camera poses), so the model suits scans read from files.",
        epilog="example: scenecrf train --simulate 8 --kind office --out office.skops")
    t.add_argument("scans", nargs="*", metavar="SCAN",
                   help="point files with per-point labels (.pcd, .ply, .xyz/.pts/.txt, "
                        ".npy, .las/.laz), S3DIS room folders, or directories of them")
    t.add_argument("--simulate", type=positive_int, default=None, metavar="N",
                   help="train on N simulated scans instead")
    t.add_argument("--kind", choices=["office", "home"], default=None,
                   help="room type: the simulated scans', and the default object parts and "
                        "context range (office with --simulate)")
    t.add_argument("--n-views", type=positive_int, default=8,
                   help="camera views per simulated scan")
    t.add_argument("--image-size", type=_image_size, default=(160, 120), metavar="WxH",
                   help="pixels per simulated view (default: 160x120)")
    t.add_argument("--random-state", type=nonnegative_int, default=0,
                   help="seed of the simulation (a stream of it that `scenecrf simulate` "
                        "never uses, so its scans are never training scans)")
    t.add_argument("--out", default="model.skops", help="model file to write")
    t.add_argument("--up", type=up_direction, default="z", metavar="UP",
                   help="the scans' up direction: auto (estimated from each scan's "
                        "geometry), an axis (z, -y, ...) or a vector X,Y,Z; z warns when a "
                        "scan looks tilted")
    t.add_argument("--attributes", action="store_true",
                   help="learn attributes (multi-label: each segment gets any number of them) "
                        "instead of classes: the scans' attr_<name> fields, or, for scans "
                        "without them, the paper's ten attributes of their classes (--kind "
                        "office or home); `label` then prints every segment's attributes")
    _add_model_options(t)
    t.add_argument("--n-jobs", type=int, default=1, help="worker processes")
    noise = t.add_mutually_exclusive_group()
    noise.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    noise.add_argument("-v", "--verbose", action="count", default=0,
                       help="-v: a progress bar over the learning rounds, with the duality "
                            "gap and its target; -vv: also a log line per round")
    t.set_defaults(func=cmd_train)

    lab = add(
        "label", formatter_class=_FORMATTER,
        help="label the segments of a scan with a saved model",
        description="Segment a scan, label every segment with a model from `scenecrf "
                    "train`, and write the scan coloured by class (.ply, with 'labels' and "
                    "'segments' fields, and a PNG picture) and a CSV with one row per segment: "
                    "segment_id, label, n_points, centroid_x, centroid_y, centroid_z, score (the "
                    "model's confidence: how much its score drops if the segment alone "
                    "took its next-best class).  A summary goes to stdout.  No output may be "
                    "the model or the scan.  A model file of the legacy pickle format "
                    "is read only with --trusted (reading it runs code from it).",
        epilog="example: scenecrf label office.skops scan.ply --out-dir labelled/")
    lab.add_argument("model", help="model file from `scenecrf train`")
    lab.add_argument("scan", help="a .pcd or .ply scan")
    lab.add_argument("--out-dir", default=".", help="directory of the outputs")
    lab.add_argument("--ply", default=None,
                     help="labelled cloud to write (default OUT_DIR/<scan>_labelled.ply)")
    lab.add_argument("--csv", default=None,
                     help="segment table to write (default OUT_DIR/<scan>_segments.csv)")
    lab.add_argument("--png", default=None,
                     help="picture to write: the scan coloured by predicted class, beside "
                          "its own labels if it has them (default OUT_DIR/<scan>_labelled.png)")
    lab.add_argument("--label-unsegmented", action="store_true",
                     help="points in no segment take the label of the nearest point that has "
                          "one (default: they stay unlabelled)")
    lab.add_argument("--inference", type=_inference_name, default=None,
                     help="override the model's inference backend (e.g. mip)")
    lab.add_argument("--up", type=up_direction, default=None, metavar="UP",
                     help="the scan's up direction (default: the model's, from train --up): "
                          "auto, an axis (z, -y, ...) or a vector X,Y,Z; the outputs stay "
                          "in the scan's coordinates")
    _trusted_option(lab)
    lab.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    lab.set_defaults(func=cmd_label)

    f = add(
        "find", formatter_class=_FORMATTER,
        help="locate the objects of a class in a scan",
        description="Label a scan with a saved model, join the segments whose classes are "
                    "parts of one object (the model's object-part map, or --object-parts) "
                    "and that touch (closest points less than --max-gap apart), and report "
                    "every object holding CLASS: its score (the model's mean confidence), "
                    "points, segments, centroid, extent and parts, best first.  Finding "
                    "nothing is not an error (exit 0, empty list).  A model file of the legacy "
                    "pickle format is read only with --trusted (reading it runs code from "
                    "it).",
        epilog="example: scenecrf find office.skops scan.ply chairBase --json chairs.json")
    f.add_argument("model", help="model file from `scenecrf train`")
    f.add_argument("scan", help="a .pcd or .ply scan")
    f.add_argument("label", metavar="CLASS", help="class to look for, e.g. keyboard")
    f.add_argument("--max-gap", type=positive_float, default=0.1, metavar="METRES",
                   help="largest gap between the segments of one object")
    f.add_argument("--parts-only", action="store_true",
                   help="report only the segments of CLASS (grouped by object), not the "
                        "whole objects")
    f.add_argument("--object-parts", metavar="FILE", default=None,
                   help="object-part map to use instead of the model's")
    f.add_argument("--json", default=None, metavar="PATH",
                   help="also write the objects as JSON ('-': to stdout, table to stderr)")
    f.add_argument("--png", default=None, metavar="PATH",
                   help="draw the scan with the objects boxed")
    _trusted_option(f)
    f.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    f.set_defaults(func=cmd_find)

    s = add(
        "simulate", formatter_class=_FORMATTER,
        help="write simulated labelled scans as .ply files",
        description="Simulate Kinect scans of furnished rooms (make_indoor_scenes) and "
                    "write them as .ply files with colours, camera index and per-point "
                    "class labels, e.g. to try `train` and `label` on files.")
    s.add_argument("n_scans", type=positive_int, metavar="N", help="number of scans")
    s.add_argument("--kind", choices=["office", "home"], default="office")
    s.add_argument("--out-dir", default=".", help="directory to write to")
    s.add_argument("--prefix", default="", help="prefix of the file names")
    s.add_argument("--n-views", type=positive_int, default=8, help="camera views per scan")
    s.add_argument("--image-size", type=_image_size, default=(160, 120), metavar="WxH",
                   help="pixels per view (default: 160x120)")
    s.add_argument("--random-state", type=nonnegative_int, default=0,
                   help="seed of the simulation (a stream of it that `scenecrf train "
                        "--simulate` never uses: the scans written are never its training "
                        "scans)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=cmd_simulate)

    from ..experiments import add_arguments

    r = add(
        "reproduce", formatter_class=argparse.RawDescriptionHelpFormatter,
        help="reproduce the paper's Table 1 on the Cornell data",
        description="Cross-validate the rows of Table 1 of Koppula et al. (2011) on the "
                    "Cornell features (4 folds of the authors' split) and print them beside "
                    "the paper's figures.  The data is not shipped (it has no licence): "
                    "pass its directory.  The full table with the inner search over C "
                    "takes hours; --rows and --C give a quick subset.",
        epilog="example: scenecrf reproduce --rows chance,svm_node_only --C 1")
    add_arguments(r, data_required=False)
    r.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=cmd_reproduce)

    c = add(
        "convert-model", formatter_class=_FORMATTER,
        help="rewrite a legacy (pickle) model file in the current format",
        description="Read a model file of the legacy pickle (joblib) format and write it "
                    "again in the current format, which `label` and `find` read without "
                    "--trusted.  Reading a pickle runs whatever code the file holds, so "
                    "the conversion needs --trusted: give it only for files you made or "
                    "trust.  NEW must not be OLD.",
        epilog="example: scenecrf convert-model office.joblib office.skops --trusted")
    c.add_argument("old", metavar="OLD", help="the model file to read")
    c.add_argument("new", metavar="NEW", help="the model file to write")
    _trusted_option(c)
    c.set_defaults(func=cmd_convert_model)

    from ._view import add_view_command  # its own module: plotly is imported only by `view`

    add_view_command(add)
    return p


def _run_demo(args, parser):
    if args.n_scenes < 4:
        parser.error("--n-scenes must be at least 4 (4-fold cross-validation)")
    return demo(args)


def _one_line(text):
    """A message on one line (an exception's text may span several)."""
    return " ".join(ln.strip() for ln in str(text).splitlines() if ln.strip())


def _error(exc):
    """The exit code and the one-line message of an exception that ended a command."""
    if isinstance(exc, CLIError):
        return exc.code, _one_line(exc)
    if isinstance(exc, OSError):
        what = exc.strerror or _one_line(exc) or type(exc).__name__
        where = f"{exc.filename}: " if exc.filename is not None else ""
        return _os_error_code(exc), f"{where}{what}"
    msg = _one_line(exc) or type(exc).__name__
    # bad files and parameters the package refuses: the user's to fix
    code = 2 if isinstance(exc, (ValueError, TypeError)) else 1
    return code, f"{msg} ({type(exc).__name__}; rerun with --debug for the traceback)"


def main(argv=None):
    """Run ``scenecrf`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    An argument error exits (``SystemExit(2)``) after one line on stderr, as
    ``--help`` and ``--version`` exit after their text; any other error is
    one line on stderr, ``scenecrf COMMAND: error: ...``, and its exit code
    returned (the traceback too with ``--debug``).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"scenecrf {args.command}"
    try:
        return args.func(args, parser)
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (e.g. `| head`): stop quietly, as
        # the Python docs advise, without a second error when stdout is flushed
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Exception as exc:  # one line, not a traceback, for whatever went wrong
        code, msg = _error(exc)
        if args.debug:
            traceback.print_exc()
        print(f"{prog}: error: {msg}", file=sys.stderr, flush=True)
        return code
