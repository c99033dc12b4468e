"""Every bad input is a Python exception with a message that names it."""

import numpy as np
import pytest

import fvr


@pytest.fixture(scope="module")
def renderer():
    rng = np.random.default_rng(3)
    return fvr.Renderer(fvr.Volume(rng.random((8, 8, 8))), size=(16, 16), cache=False)


def test_bad_volume_arrays(blobs):
    bad = blobs.copy()
    bad[3, 4, 5] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fvr.Volume(bad)
    with pytest.raises(ValueError, match="3-D"):
        fvr.Volume(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="empty"):
        fvr.Volume(np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="real number type"):
        fvr.Volume(np.zeros((4, 4, 4), dtype=np.complex64))
    with pytest.raises(ValueError, match="spacing"):
        fvr.Volume(np.zeros((4, 4, 4)), spacing=(1.0, -1.0, 1.0))
    # Values a float32 cannot hold are not finite once converted.
    with np.errstate(over="ignore"), pytest.raises(ValueError, match="finite"):
        fvr.Volume(np.full((4, 4, 4), 1e300))


def test_bad_renderer_options(blobs):
    vol = fvr.Volume(blobs)
    cases = [
        (dict(shading="phong"), "shading"),
        (dict(tolerance=-1.0), "tolerance"),
        (dict(kernel="es99"), "kernel"),
        (dict(lights=[(0, 0, 0)]), "lights"),
        (dict(lights=[(1, 0)]), "lights"),
        (dict(ambient=float("nan"), shading="gchs"), "ambient"),
        (dict(diffuse="lots", shading="sh"), "diffuse"),
        (dict(size=(0, 16)), "size"),
        (dict(backend="tpu"), "backend"),
        (dict(precision="f16"), "precision"),
        (dict(shading="diffuse"), "lights"),
    ]
    for options, word in cases:
        with pytest.raises(ValueError, match=word):
            fvr.Renderer(vol, cache=False, **options)


def test_bad_views(renderer):
    with pytest.raises(ValueError, match="view"):
        renderer.render(view=(0, 0, 0))
    with pytest.raises(ValueError, match="up"):
        renderer.render(view=(0, 0, 1), up=(0, 0, 2))
    with pytest.raises(ValueError, match="three numbers"):
        renderer.render(view=(1, 2))
    with pytest.raises(ValueError, match="shape"):
        renderer.render_many(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="row 1"):
        renderer.render_many([[1, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="finite"):
        renderer.render_many([[1, 0, np.inf]])


def test_files_that_cannot_be_read_are_os_errors(tmp_path):
    with pytest.raises(OSError, match="no-such"):
        fvr.load(tmp_path / "no-such.nii.gz")
    junk = tmp_path / "junk.nii"
    junk.write_bytes(b"not a volume at all")
    with pytest.raises(OSError, match="junk.nii"):
        fvr.load(junk)
    with pytest.raises(ValueError, match="dims"):
        fvr.load(junk, dtype="u8")
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OSError, match="not a directory"):
        fvr.Renderer(fvr.Volume(np.ones((4, 4, 4))), cache=f)
