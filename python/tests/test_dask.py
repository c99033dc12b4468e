"""fvr.dask on a LocalCluster of two worker processes on the loopback interface."""

import os
import time

import numpy as np
import pytest

import fvr

from conftest import require

try:
    import dask.array as da
    from dask.distributed import Client, LocalCluster

    import fvr.dask as fdask
except ImportError as e:  # pragma: no cover - depends on the environment
    da = None
    missing = str(e)


@pytest.fixture(scope="module")
def client():
    if da is None:
        require(f"dask.distributed is not installed ({missing})")
    # One rayon thread per worker process: two workers share the two cores.
    cluster = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, env={"RAYON_NUM_THREADS": "1", "FVR_NO_CACHE": "1"},
    )
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_the_cluster_reproduces_render_many(client, blobs, tmp_path):
    views = np.random.default_rng(64).normal(size=(64, 3))
    options = dict(size=(32, 32), shading="sh", cache=False)
    local = fvr.Renderer(fvr.Volume(blobs), **options).render_many(views)

    stack = fdask.render_views(client, blobs, views, block=16, **options)
    assert isinstance(stack, da.Array) and stack.shape == (64, 32, 32) and stack.numblocks[0] == 4
    start = time.perf_counter()
    images = stack.compute()
    elapsed = time.perf_counter() - start
    err = float(np.max(np.abs(images - local)) / np.max(np.abs(local)))
    print(f"64 views on 2 workers in {elapsed:.2f} s; max |dask - local| / max = {err:.1e} (bound 1e-6)")
    assert err <= 1e-6
    # Each worker prepared the spectrum once and rendered its blocks with it.
    counts = client.run(lambda: len(fdask._RENDERERS))
    assert sum(counts.values()) <= 2 and all(c <= 1 for c in counts.values()), counts

    # A file source, read by each worker, written chunk by chunk.
    path = tmp_path / "blobs.npy"
    np.save(path, blobs)
    out = tmp_path / "stack"
    fdask.render_to_npy_stack(out, client, str(path), views, block=32, **options)
    written = da.from_npy_stack(str(out)).compute()
    assert sorted(os.listdir(out)) == ["0.npy", "1.npy", "info"]
    assert float(np.max(np.abs(written - local)) / np.max(np.abs(local))) <= 1e-6


def test_bad_view_lists_are_refused_before_any_task(client, blobs):
    with pytest.raises(ValueError, match="shape"):
        fdask.render_views(client, blobs, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        fdask.render_views(client, blobs, [[1, 0, np.nan]])
