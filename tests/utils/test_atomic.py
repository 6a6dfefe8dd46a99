"""Atomic writes: a writer killed part-way leaves the old file whole.

Each writer of the package runs in a child process whose atomic-write step is
held at the moment the new content is complete in its temporary file but has
not replaced the target yet; the child is then killed with SIGKILL.  The
target must still hold its old bytes.  A writer that wrote in place would
never reach that step: the test fails for it too.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sklearn_scenecrf.utils._atomic import atomic_open, atomic_path, atomic_write_text

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX")

OLD = b"the user's old file, which must survive\n"

# the child: build what the writer needs, hold the write at its last step, then write
CHILD = r"""
import sys, time, pathlib, warnings
import numpy as np
warnings.simplefilter("ignore")
from sklearn_scenecrf.utils import _atomic

flag, target, case = sys.argv[1:4]
extra = sys.argv[4:]
_fsync = _atomic._fsync_file

def hold(path):
    if not pathlib.Path(path).name.startswith("." + pathlib.Path(target).name + "."):
        return _fsync(path)  # another file of the same command
    pathlib.Path(flag).write_text(str(path))
    time.sleep(600)  # killed here

_atomic._fsync_file = hold

def scene():
    from sklearn_scenecrf import Scene
    rng = np.random.default_rng(0)
    return Scene(rng.uniform(0, 1, (500, 3)), colors=rng.uniform(0, 1, (500, 3)),
                 labels=np.array(["a", "b"] * 250))

def model():
    from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
    graphs = make_scene_graphs(6, random_state=0)
    return ParsimoniousMRFClassifier(potentials="node_only").fit(graphs)

if case.startswith("write_scene"):
    from sklearn_scenecrf import write_scene
    write_scene(scene(), target, binary=case.endswith("binary"))
elif case == "write_labelled_scene":
    from sklearn_scenecrf import write_labelled_scene
    write_labelled_scene(scene(), target, np.array(["a", "b"] * 250))
elif case == "save_model":
    from sklearn_scenecrf import save_model
    save_model(target, model())
elif case == "plot_labelled_scene":
    from sklearn_scenecrf import plot_labelled_scene
    s = scene()
    plot_labelled_scene(s, s.labels, path=target)
elif case == "plot_confusion_matrix":
    from sklearn_scenecrf import plot_confusion_matrix
    plot_confusion_matrix([np.array(["a", "b", "a"])], [np.array(["a", "a", "a"])], path=target)
elif case == "atomic_write_text":
    _atomic.atomic_write_text(target, "new")
elif case.startswith("scenecrf "):
    from sklearn_scenecrf.cli import main
    main(extra)
else:
    raise SystemExit(f"unknown case {case}")
"""

CASES = {
    "write_scene ply": "scan.ply",
    "write_scene pcd": "scan.pcd",
    "write_scene ply binary": "scan.ply",
    "write_scene pcd binary": "scan.pcd",
    "write_labelled_scene": "labelled.ply",
    "save_model": "model.skops",
    "plot_labelled_scene": "picture.png",
    "plot_confusion_matrix": "confusion.png",
    "atomic_write_text": "notes.txt",
}


def _kill_while_writing(tmp_path, case, name, extra=(), timeout=120):
    target = tmp_path / name
    target.write_bytes(OLD)
    flag = tmp_path / "held"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(flag), str(target), case,
                              *map(str, extra)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not flag.exists() and child.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.05)
    held = flag.exists()
    child.send_signal(signal.SIGKILL)
    _, err = child.communicate()
    return target, held, err.decode(errors="replace")


@pytest.mark.parametrize("case", list(CASES))
def test_a_writer_killed_part_way_leaves_the_old_file(tmp_path, case):
    target, held, err = _kill_while_writing(tmp_path, case, CASES[case])
    assert held, f"{case} finished or failed without an atomic write:\n{err[-3000:]}"
    assert target.read_bytes() == OLD
    # what was written went to a temporary file beside it, not into the target
    assert any(p.name.startswith(f".{target.name}.") for p in tmp_path.iterdir())


@pytest.fixture(scope="module")
def model_and_scan(tmp_path_factory, small_office_model):
    """A small trained model and a scan, written before any write is held."""
    from sklearn_scenecrf import write_scene

    model, scenes = small_office_model
    folder = tmp_path_factory.mktemp("inputs")
    write_scene(scenes[2], folder / "scan.ply")
    return model, folder / "scan.ply"


@pytest.mark.parametrize("case, name, args", [
    ("scenecrf label csv", "table.csv", ["label", "{model}", "{scan}", "--out-dir", "{tmp}",
                                         "--csv", "{target}", "-q"]),
    ("scenecrf label ply", "labelled.ply", ["label", "{model}", "{scan}", "--out-dir", "{tmp}",
                                            "--ply", "{target}", "-q"]),
    ("scenecrf find json", "found.json", ["find", "{model}", "{scan}", "wall", "--json",
                                          "{target}", "-q"]),
])
def test_the_command_line_killed_part_way_leaves_the_old_file(tmp_path, model_and_scan, case,
                                                              name, args):
    model, scan = model_and_scan
    fill = {"model": model, "scan": scan, "tmp": tmp_path, "target": tmp_path / name}
    extra = [a.format(**fill) for a in args]
    target, held, err = _kill_while_writing(tmp_path, case, name, extra)
    assert held, f"{case} finished or failed without an atomic write:\n{err[-3000:]}"
    assert target.read_bytes() == OLD


def test_a_completed_write_replaces_the_file_and_keeps_its_mode(tmp_path):
    target = tmp_path / "out.csv"
    target.write_bytes(OLD)
    os.chmod(target, 0o640)
    with atomic_open(target, "w", newline="") as fh:
        fh.write("a,b\n")
    assert target.read_text() == "a,b\n"
    assert target.stat().st_mode & 0o777 == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # no temporary left


def test_an_error_while_writing_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "scan.ply"
    target.write_bytes(OLD)
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("the writer failed")
    assert target.read_bytes() == OLD
    assert [p.name for p in tmp_path.iterdir()] == ["scan.ply"]


def test_the_temporary_keeps_the_suffix_for_writers_that_read_it(tmp_path):
    with atomic_path(tmp_path / "scan.pcd") as tmp:
        assert tmp.suffix == ".pcd" and tmp.parent == tmp_path
        tmp.write_bytes(b"x")
    atomic_write_text(tmp_path / "new.txt", "made")
    assert (tmp_path / "new.txt").read_text() == "made"
    with pytest.raises(ValueError, match="mode must start with 'w'"):
        with atomic_open(tmp_path / "new.txt", "a"):
            pass
    assert np.array_equal(sorted(p.name for p in Path(tmp_path).iterdir()),
                          ["new.txt", "scan.pcd"])
