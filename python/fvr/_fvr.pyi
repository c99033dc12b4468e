"""Type stubs of the extension module ``fvr._fvr`` (re-exported by ``fvr``)."""

from os import PathLike
from typing import Any, Callable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Vec3 = Tuple[float, float, float]
LightSpec = Union[Tuple[float, float, float], Tuple[float, float, float, float]]

class Volume:
    """A volume: samples on a grid of ``spacing`` world units per voxel."""

    def __init__(self, array: npt.ArrayLike, spacing: Vec3 = (1.0, 1.0, 1.0)) -> None:
        """A volume from a 3-D array of shape ``(nz, ny, nx)`` (x fastest).

        Any real dtype, byte order and memory layout is converted to
        float32. Complex, empty, non-3-D and non-finite arrays raise
        ``ValueError``.
        """
    @property
    def shape(self) -> Tuple[int, int, int]:
        """``(nz, ny, nx)``."""
    @property
    def spacing(self) -> Vec3:
        """``(sx, sy, sz)`` in world units per voxel."""
    def to_numpy(self) -> npt.NDArray[np.float32]:
        """A float32 copy of the samples, shape ``(nz, ny, nx)``."""

def load(
    path: Union[str, "PathLike[str]"],
    spacing: Optional[Vec3] = None,
    dims: Optional[Tuple[int, int, int]] = None,
    dtype: Optional[str] = None,
    endian: Optional[str] = None,
) -> Volume:
    """Reads a volume in any format ``fvr render --input`` reads.

    NIfTI (``.nii``, ``.nii.gz``), NRRD, MetaImage, a DICOM series
    directory, ``.npy``, or raw samples with ``dims=(nx, ny, nz)`` and
    ``dtype`` (``u8``, ``i16``, ``f32``, ...). ``spacing`` overrides the
    file's. A missing or unreadable file raises ``OSError``.
    """

class Renderer:
    """A volume prepared for frames: its spectrum, built once."""

    def __init__(
        self,
        volume: Volume,
        size: Tuple[int, int] = (512, 512),
        pixel_size: Optional[float] = None,
        shading: str = "none",
        depth_cue: float = 0.0,
        tolerance: Optional[float] = None,
        kernel: Optional[str] = None,
        sh_order: int = 2,
        lights: Optional[Sequence[LightSpec]] = None,
        ambient: float = 0.3,
        diffuse: Union[float, str, None] = None,
        backend: str = "auto",
        cache: Union[bool, str, "PathLike[str]", None] = None,
        relightable: bool = False,
        smooth: Optional[float] = None,
        noise_floor: Union[float, str, None] = None,
        oversampling: Optional[float] = None,
        precision: Optional[str] = None,
        memory_limit: Optional[int] = None,
        progress: Optional[Callable[[str, float], Any]] = None,
    ) -> None:
        """Plans and prepares ``volume`` for ``size = (W, H)`` images.

        The options are ``fvr render``'s, with its defaults except
        ``depth_cue`` (0: the X-ray line integral; the CLI's is 0.25).

        - ``pixel_size``: world units per pixel (default: the volume's
          bounding sphere fills the image).
        - ``shading``: ``none``, ``hemispherical``, ``gchs``, ``sh``
          (``sh_order`` 2 or 4) or ``diffuse``.
        - ``tolerance``: the plan's target relative error (``None``: 2e-3,
          or what a given ``kernel`` reaches); ``kernel`` (``nearest``,
          ``trilinear``, ``cubic``, ``es2`` .. ``es16``) fixes the kernel.
        - ``lights``: ``(x, y, z)`` or ``(x, y, z, intensity)`` towards
          each light; ``None`` gives each view its default light from its
          upper left (GCHS then plans its relightable term volumes).
        - ``diffuse``, ``noise_floor``: a number, or ``None``/``"auto"``
          to measure it on the volume.
        - ``backend``: ``auto`` (a hardware GPU when there is one),
          ``cpu`` or ``gpu``.
        - ``cache``: ``True``/``None`` the CLI's spectral cache
          (``$FVR_CACHE_DIR``, ``$FVR_NO_CACHE``), ``False`` none, or a
          directory.
        - ``progress(step, fraction)``: called while preparing.

        Bad values raise ``ValueError`` with the CLI's message.
        """
    def render(
        self, view: Optional[Sequence[float]] = None, up: Optional[Sequence[float]] = None
    ) -> npt.NDArray[np.float32]:
        """The ``(H, W)`` float32 image of the rays along ``view``.

        The values ``fvr render --out x.npy`` writes. Without ``up``, +z
        is up on screen (+y when looking along z).
        """
    def render_many(
        self, views: npt.ArrayLike, up: Optional[Sequence[float]] = None
    ) -> npt.NDArray[np.float32]:
        """The ``(N, H, W)`` float32 images of ``views``.

        ``views`` is ``(N, 3)`` ray directions, or ``(N, 6)`` with each
        view's up after its direction. Each image equals ``render`` of its
        view. The interpreter is released and every core renders.
        """
    @property
    def plan(self) -> dict:
        """The plan: the ``fvr plan --json`` object."""
    @property
    def plan_json(self) -> str:
        """The plan as JSON text."""
    @property
    def backend(self) -> str:
        """Where the frames run, in words."""
    @property
    def size(self) -> Tuple[int, int]:
        """``(W, H)`` in pixels."""
    @property
    def pixel_size(self) -> float:
        """World units per pixel."""
