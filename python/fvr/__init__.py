"""Fourier volume rendering from Python.

X-ray-like projections (and the paper's shaded variants) of a volume,
rendered in O(N^2 log N) per view from a spectrum prepared once::

    import numpy as np, fvr
    vol = fvr.Volume(np.load("ct.npy"), spacing=(0.8, 0.8, 1.25))   # (nz, ny, nx)
    r = fvr.Renderer(vol, size=(256, 256))
    img = r.render(view=(0, 1, 0))                 # (H, W) float32
    stack = r.render_many(np.random.randn(64, 3))  # (64, H, W) float32, every core

Arrays are plain numpy; ``torch.from_numpy(stack)`` shares their memory.
``fvr.dask`` renders view lists on a ``dask.distributed`` cluster.

Conventions: volume arrays are ``(nz, ny, nx)`` (x fastest), spacing is
``(sx, sy, sz)`` world units per voxel, view directions point the way the
rays travel, light directions towards the light, images are ``(H, W)``
with row 0 at the top.
"""

from ._fvr import Renderer, Volume, __version__, load

__all__ = ["Renderer", "Volume", "load", "__version__"]
