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

import os as _os


def _quiet_vulkan_device_select() -> None:
    """Without a Wayland session (neither ``XDG_RUNTIME_DIR`` nor
    ``WAYLAND_DISPLAY`` set), turn off Mesa's implicit Vulkan layer
    ``VK_LAYER_MESA_device_select`` (``NODEVICE_SELECT=1``) unless the user
    set that variable, as the ``fvr`` command does. The layer asks the
    display server which GPU drives the screen; without a session it prints
    "XDG_RUNTIME_DIR is invalid or not set" on every adapter probe. Nothing
    is lost: there is no display to order the devices for, and wgpu ranks
    the adapters itself. Set before the extension opens Vulkan."""
    if (
        not _os.environ.get("XDG_RUNTIME_DIR")
        and not _os.environ.get("WAYLAND_DISPLAY")
        and "NODEVICE_SELECT" not in _os.environ
    ):
        _os.environ["NODEVICE_SELECT"] = "1"


_quiet_vulkan_device_select()

from ._fvr import Renderer, Volume, __version__, load  # noqa: E402

__all__ = ["Renderer", "Volume", "load", "__version__"]
