"""The HTML page is written atomically: a writer killed part-way leaves the old page whole.

As in ``tests/utils/test_atomic.py``: the child process holds the atomic write
at the moment the new page is complete in its temporary file but has not
replaced the target yet, and is killed there with SIGKILL.  A writer that
wrote in place would never reach that step, and the test fails for it too.
"""

import signal
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX")]
pytest.importorskip("plotly")

OLD = b"<html>the user's old page, which must survive</html>\n"

CHILD = r"""
import sys, time, pathlib, warnings
import numpy as np
warnings.simplefilter("ignore")
from sklearn_scenecrf.utils import _atomic

flag, target, case, scan = sys.argv[1:5]
_fsync = _atomic._fsync_file

def hold(path):
    if not pathlib.Path(path).name.startswith("." + pathlib.Path(target).name + "."):
        return _fsync(path)  # another file
    pathlib.Path(flag).write_text(str(path))
    time.sleep(600)  # killed here

_atomic._fsync_file = hold

if case == "view_scene":
    from sklearn_scenecrf.plotting import view_scene
    from sklearn_scenecrf.pointcloud import read_scene
    s = read_scene(scan)
    view_scene(s, target, true_labels=s.labels)
elif case == "scenecrf view":
    from sklearn_scenecrf.cli import main
    main(["view", scan, "-o", target, "--truth", scan, "-q"])
else:
    raise SystemExit(f"unknown case {case}")
"""


@pytest.fixture
def scan(tmp_path):
    import numpy as np

    from sklearn_scenecrf import Scene
    from sklearn_scenecrf.pointcloud import write_labelled_scene

    rng = np.random.default_rng(0)
    path = tmp_path / "labelled.ply"
    write_labelled_scene(Scene(rng.random((400, 3)), segments=rng.integers(0, 9, 400)), path,
                         rng.choice(["wall", "floor"], 400))
    return path


@pytest.mark.parametrize("case", ["view_scene", "scenecrf view"])
def test_a_page_killed_part_way_leaves_the_old_file(tmp_path, scan, case):
    target = tmp_path / "page.html"
    target.write_bytes(OLD)
    flag = tmp_path / "held"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(flag), str(target), case,
                              str(scan)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not flag.exists() and child.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    held = flag.exists()
    child.send_signal(signal.SIGKILL)
    _, err = child.communicate()
    assert held, f"{case} finished or failed without an atomic write:\n{err.decode()[-3000:]}"
    assert target.read_bytes() == OLD
    # the new page was whole in its temporary file beside the target
    tmp = [p for p in tmp_path.iterdir() if p.name.startswith(".page.html.")]
    assert len(tmp) == 1 and tmp[0].read_bytes().rstrip().endswith(b"</html>")
