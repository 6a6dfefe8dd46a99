import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
)

from sklearn_scenecrf import make_scene_graphs
from sklearn_scenecrf.datasets import default_data_dir


@pytest.fixture(scope="session")
def context_graphs():
    """Synthetic scenes whose top parts can only be labelled with context."""
    return make_scene_graphs(n_scenes=24, random_state=0, return_object_parts=True)


@pytest.fixture(scope="session")
def cornell_dir():
    """The real Cornell features, or skip (they are not shipped with the package)."""
    d = default_data_dir()
    if d is None or not (Path(d) / "home").is_dir():
        pytest.skip("Cornell data not found: set SCENECRF_CORNELL_DIR or put it in "
                    "../shared/data/cornell")
    return Path(d)


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def python_code():
    """``python_code(code, cwd, timeout)``: ``python -c code`` in a new interpreter that
    imports this checkout's package; the finished process (text output captured)."""
    def run(code, cwd, timeout=120):
        env = dict(os.environ,
                   PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=timeout)
    return run


@pytest.fixture(scope="session")
def benchmark_module():
    """``benchmark_module("real_tabletop")``: that script of ``benchmarks/``, imported."""
    def load(name):
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


#: The ten real mOSD Kinect frames (not shipped with the package; see its README there).
MOSD_DIR = ROOT.parent / "shared" / "data" / "mosd"


@pytest.fixture(scope="session")
def mosd_path():
    """``mosd_path("test55")``: that real frame's path; ``mosd_path()``: the folder.

    The test is skipped, at the call, where the frame (any frame) is absent.
    """
    def path(name=None):
        found = (MOSD_DIR / f"{name}.pcd").is_file() if name else any(MOSD_DIR.glob("test*.pcd"))
        if not found:
            pytest.skip(f"mOSD frames not found in {MOSD_DIR} (the shared data is not shipped)")
        return MOSD_DIR / f"{name}.pcd" if name else MOSD_DIR
    return path


@pytest.fixture(scope="session")
def small_office_model(tmp_path_factory):
    """A node-only pipeline saved after a fit on two small simulated offices, and the
    three offices (the third held out): ``(model_path, scenes)``."""
    import warnings

    from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline, save_model

    scenes = make_indoor_scenes(3, kind="office", image_size=(80, 60), n_views=3,
                                random_state=0)
    pipe = make_scene_pipeline(segment__min_size=50, edges__context_range=0.3,
                               mrf__potentials="node_only")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipe.fit(scenes[:2])
    path = tmp_path_factory.mktemp("small_model") / "m.skops"
    save_model(path, pipe)
    return path, scenes


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def sklearn_api_checks():
    """scikit-learn's data-free API checks, for estimators whose X is not a 2-D array."""
    def run(est):
        name = type(est).__name__
        check_no_attributes_set_in_init(name, est)
        check_get_params_invariance(name, est)
        check_set_params(name, est)
        check_parameters_default_constructible(name, est)
    return run
