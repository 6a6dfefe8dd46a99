"""Grid search and training on a dask.distributed cluster give the serial results.

Everything parallel in the package goes through joblib (``sklearn.utils.parallel``):
per-scene features, loss-augmented inference while training, CV folds.  Under
``joblib.parallel_config(backend="dask")`` it is scheduled on the cluster's
worker processes; the results must not change.
"""

import warnings

import numpy as np
import pytest
from joblib import parallel_config
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, GroupKFold
from threadpoolctl import threadpool_limits

from sklearn_scenecrf import (
    ParsimoniousMRFClassifier,
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS

distributed = pytest.importorskip("dask.distributed")

# BLAS sums matrix products in an order that depends on its thread count, so
# the last bits of the energies do, and the cutting plane can take another
# path from them (45 rounds instead of 48 on one of these searches).  Dask
# workers run one BLAS thread (distributed sets OPENBLAS_NUM_THREADS=1 and the
# like), so the serial reference and the driver process run one too.
pytestmark = [pytest.mark.filterwarnings("ignore:the cutting plane did not reach"),
              pytest.mark.filterwarnings("ignore:object_parts names classes"),
              pytest.mark.filterwarnings("ignore:Sending large graph")]


@pytest.fixture(autouse=True)
def one_blas_thread():
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def client():
    """A real local cluster: 2 worker processes with 1 thread each."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def _pipeline(n_jobs):
    return make_scene_pipeline(
        n_jobs=n_jobs, segment__min_size=50, edges__context_range=0.3, bins__n_bins=5,
        mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
        mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=8, mrf__random_state=0)


def _segment_accuracy(pipe, X, y=None):
    """Share of segments labelled right (a class unseen in training counts as wrong)."""
    graphs = pipe[:-1].transform(X)
    pred = pipe[-1].predict(graphs)
    return float(np.mean(np.concatenate([g.labels for g in graphs]) == np.concatenate(pred)))


@pytest.fixture(scope="module")
def scenes():
    return make_indoor_scenes(4, kind="office", image_size=(80, 60), n_views=4,
                              random_state=0)


@pytest.mark.slow
def test_grid_search_on_the_cluster_equals_the_serial_search(client, scenes):
    grid = {"edges__context_range": [0.2, 0.4], "mrf__C": [0.01, 1.0]}
    groups = np.arange(len(scenes))
    search = dict(cv=GroupKFold(2), scoring=_segment_accuracy, error_score="raise")
    serial = GridSearchCV(_pipeline(None), grid, **search)
    serial.fit(scenes, groups=groups)
    with parallel_config(backend="dask"), distributed.get_task_stream(client) as tasks:
        par = GridSearchCV(_pipeline(2), grid, n_jobs=-1, **search)
        par.fit(scenes, groups=groups)
    assert len({t["worker"] for t in tasks.data}) == 2  # both workers fitted folds
    assert par.best_params_ == serial.best_params_
    for key in ("mean_test_score", "split0_test_score", "split1_test_score"):
        np.testing.assert_array_equal(par.cv_results_[key], serial.cv_results_[key])
    assert list(par.cv_results_["params"]) == list(serial.cv_results_["params"])
    np.testing.assert_array_equal(par.best_estimator_[-1].coef_,
                                  serial.best_estimator_[-1].coef_)
    for a, b in zip(par.predict(scenes), serial.predict(scenes)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("train_inference", ["auto", "qpbo_complete"])
def test_training_on_the_cluster_equals_serial_training(client, context_graphs,
                                                        train_inference):
    graphs, parts = context_graphs
    clf = ParsimoniousMRFClassifier(C=10.0, object_parts=parts, tol=0.02, random_state=0,
                                    train_inference=train_inference)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # qpbo_complete certifies nothing
        serial = clone(clf).fit(graphs[:16])
    with parallel_config(backend="dask"), distributed.get_task_stream(client) as tasks:
        # two chunks of scenes per cutting-plane round, each solved on a worker
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            par = clone(clf).set_params(n_jobs=2).fit(graphs[:16])
        pred_par = par.predict(graphs[16:])
    # the graph-cut rounds' chunks ran on both workers (the default's MPLP rounds
    # run in the process, its MIP only on scenes whose bound is loose)
    chunks = [t for t in tasks.data if "_loss_augmented_chunk" in t["key"]]
    if train_inference == "qpbo_complete":
        assert len(chunks) >= 4 and len({t["worker"] for t in chunks}) == 2
    np.testing.assert_array_equal(par.coef_, serial.coef_)
    assert par.n_iter_ == serial.n_iter_
    for a, b in zip(pred_par, serial.predict(graphs[16:])):
        np.testing.assert_array_equal(a, b)
