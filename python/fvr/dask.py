"""Rendering view lists on a ``dask.distributed`` cluster.

A set of 10^5..10^6 digitally reconstructed radiographs is embarrassingly
parallel over views: the views are split into blocks, and each worker
process prepares the volume's spectrum once (or reads it from the spectral
cache), keeps that ``fvr.Renderer``, and renders its blocks with
``Renderer.render_many`` on all its threads. The result is a lazy dask
array ``(N, H, W)`` float32, one chunk per block, which can be computed,
reduced on the workers, or written chunk by chunk
(``render_to_npy_stack``, or ``dask.array.to_zarr`` where zarr is
installed) without gathering the images anywhere::

    from dask.distributed import Client
    import fvr.dask
    client = Client("scheduler:8786")            # or LocalCluster(), dask-jobqueue, ...
    stack = fvr.dask.render_views(client, "head.nii.gz", views, size=(256, 256))
    images = stack.compute()                     # or fvr.dask.render_to_npy_stack(...)

Requires ``pip install ./python[dask]`` (dask[array,distributed]).
"""

from __future__ import annotations

import os
import threading
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

import dask
import dask.array as da
from dask.base import tokenize

from . import Renderer, Volume, load

__all__ = ["render_views", "render_to_npy_stack"]

# The renderers of this worker process, by the key of their volume and
# options: each is prepared once and serves every block the worker renders.
_RENDERERS: Dict[str, Renderer] = {}
_LOCK = threading.Lock()

Source = Union[str, "os.PathLike[str]", np.ndarray]


def _renderer(key: str, source: Any, spacing: Optional[Tuple[float, float, float]], options: dict) -> Renderer:
    with _LOCK:
        r = _RENDERERS.get(key)
        if r is None:
            if isinstance(source, np.ndarray):
                volume = Volume(source, spacing=spacing or (1.0, 1.0, 1.0))
            else:
                volume = load(source, spacing=spacing)
            r = Renderer(volume, **options)
            _RENDERERS[key] = r
        return r


def _render_block(
    views: np.ndarray, key: str, source: Any, spacing: Any, options: dict, up: Any
) -> np.ndarray:
    return _renderer(key, source, spacing, options).render_many(views, up=up)


def _views(views: Any) -> np.ndarray:
    v = np.asarray(views, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] not in (3, 6) or v.shape[0] == 0:
        raise ValueError(
            f"views: shape {v.shape}; expected (N, 3) directions or (N, 6) directions and ups, N > 0"
        )
    if not np.all(np.isfinite(v)):
        raise ValueError("views: not every number is finite")
    return v


def render_views(
    client: Any,
    source: Source,
    views: Any,
    *,
    spacing: Optional[Tuple[float, float, float]] = None,
    up: Optional[Sequence[float]] = None,
    block: Optional[int] = None,
    **options: Any,
) -> da.Array:
    """The images of ``views`` rendered on ``client``'s workers, lazily.

    ``source`` is a volume file any worker can read (a shared file
    system), or a ``(nz, ny, nx)`` numpy array, sent to every worker once.
    ``views`` and ``up`` are ``Renderer.render_many``'s; ``options`` are
    ``fvr.Renderer``'s (``size``, ``shading``, ``tolerance``, ...).
    ``block`` views go to one task (default: about four blocks per worker
    thread, at least 16 views each). Returns a dask array ``(N, H, W)``
    float32 with one chunk per block; nothing is rendered until it is
    computed or stored.
    """
    v = _views(views)
    width, height = options.get("size", (512, 512))
    if block is None:
        threads = max(1, sum(client.nthreads().values()))
        block = max(16, -(-len(v) // (4 * threads)))
    if block <= 0:
        raise ValueError(f"block {block}: must be positive")
    if isinstance(source, np.ndarray):
        src: Any = client.scatter(source, broadcast=True)
        key = "fvr-renderer-" + tokenize(source, spacing, options)
    else:
        src = os.fspath(source)
        key = "fvr-renderer-" + tokenize(src, os.path.getmtime(src) if os.path.exists(src) else None, spacing, options)
    render = dask.delayed(_render_block, pure=True)
    chunks = []
    for start in range(0, len(v), block):
        part = v[start : start + block]
        task = render(part, key, src, spacing, options, None if up is None else tuple(up))
        chunks.append(da.from_delayed(task, shape=(len(part), height, width), dtype=np.float32))
    return da.concatenate(chunks, axis=0)


def render_to_npy_stack(directory: Union[str, "os.PathLike[str]"], client: Any, source: Source, views: Any, **kwargs: Any) -> None:
    """Renders ``views`` on ``client``'s workers and writes them to
    ``directory`` as one ``.npy`` file per block (``dask.array.to_npy_stack``;
    ``dask.array.from_npy_stack`` reads them back), the images never
    gathered in one process. ``kwargs`` are ``render_views``'s."""
    stack = render_views(client, source, views, **kwargs)
    da.to_npy_stack(os.fspath(directory), stack, axis=0)
