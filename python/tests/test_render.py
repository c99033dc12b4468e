"""The Python API against the CLI, a closed form and itself."""

import json
import subprocess
import threading
import time

import numpy as np
import pytest

import fvr


def rel_max(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the reference's largest magnitude."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def cli_render(fvr_bin, tmp_path, volume: np.ndarray, spacing, args) -> np.ndarray:
    src = tmp_path / "vol.npy"
    np.save(src, volume)
    out = tmp_path / "cli.npy"
    cmd = [fvr_bin, "render", "--input", str(src), "--spacing", ",".join(map(str, spacing)),
           "--out", str(out), "--no-cache", "--backend", "cpu", *args]
    subprocess.run(cmd, check=True, capture_output=True)
    return np.load(out)


CASES = [
    # (Renderer options, the same as CLI flags)
    (dict(), []),
    (dict(depth_cue=0.25, kernel="es6"), ["--depth-cue", "0.25", "--kernel", "es6"]),
    (dict(shading="gchs", lights=[(1, 1, 1, 0.8)], diffuse=0.5),
     ["--shading", "gchs", "--light", "1,1,1:0.8", "--diffuse", "0.5"]),
    (dict(shading="sh", sh_order=4), ["--shading", "sh", "--sh-order", "4"]),
    (dict(shading="hemispherical", ambient=0.1, tolerance=1e-3),
     ["--shading", "hemispherical", "--ambient", "0.1", "--tolerance", "1e-3"]),
]


@pytest.mark.parametrize("options,flags", CASES)
def test_render_equals_the_cli(fvr_bin, tmp_path, blobs, options, flags):
    spacing = (1.0, 1.25, 0.8)
    view, up = (0.3, -1.0, 0.2), (0.0, 0.0, 1.0)
    r = fvr.Renderer(fvr.Volume(blobs, spacing=spacing), size=(48, 40), backend="cpu", cache=False, **options)
    img = r.render(view=view, up=up)
    assert img.shape == (40, 48) and img.dtype == np.float32
    flags = list(flags)
    # The CLI's defaults that the package's differ from: SH shading, a depth cue.
    if "depth_cue" not in options:
        flags += ["--depth-cue", "0"]
    if "shading" not in options:
        flags += ["--shading", "none"]
    ref = cli_render(fvr_bin, tmp_path, blobs, spacing,
                     ["--size", "48x40", "--view", "0.3,-1,0.2", "--up", "0,0,1", *flags])
    err = rel_max(img, ref)
    print(f"{options}: max |python - cli| / max |cli| = {err:.2e} (bound 1e-6)")
    assert err <= 1e-6


def test_render_many_equals_a_loop_of_render(blobs, rng):
    for shading in ("none", "sh", "gchs"):
        r = fvr.Renderer(fvr.Volume(blobs), size=(32, 32), shading=shading, backend="cpu", cache=False)
        views = rng.normal(size=(9, 3))
        stack = r.render_many(views)
        assert stack.shape == (9, 32, 32) and stack.dtype == np.float32
        for v, img in zip(views, stack):
            err = rel_max(img, r.render(view=v))
            assert err <= 1e-6, f"{shading}: {err:.2e}"
        # (N, 6) rows carry their own up; `up` applies to (N, 3) rows.
        up = np.tile([0.0, 1.0, 0.0], (9, 1))
        with_up = r.render_many(np.hstack([views, up]))
        assert np.array_equal(with_up, r.render_many(views, up=(0, 1, 0)))


def test_an_unshaded_projection_keeps_the_closed_form_integral():
    # A Gaussian of width s: its integral over the volume is A (2 pi)^(3/2) s^3,
    # and the image's sum times the pixel area is the same integral (every
    # ray's line integral, summed over the image plane).
    n, s, a = 48, 4.0, 2.0
    spacing = (1.0, 1.0, 1.0)
    z, y, x = np.meshgrid(*(np.arange(n) - (n - 1) / 2,) * 3, indexing="ij")
    vol = a * np.exp(-(x * x + y * y + z * z) / (2 * s * s))
    exact = a * (2 * np.pi) ** 1.5 * s**3
    r = fvr.Renderer(fvr.Volume(vol, spacing=spacing), size=(96, 96), pixel_size=0.75, cache=False)
    for view in [(0, 0, 1), (1, 2, -0.5), (0.3, -1, 0.2)]:
        img = r.render(view=view).astype(np.float64)
        total = img.sum() * r.pixel_size**2
        rel = abs(total - exact) / exact
        print(f"view {view}: integral {total:.6f} vs {exact:.6f}, relative error {rel:.1e} (bound 2e-3)")
        assert rel <= 2e-3
        # The peak is the line integral through the centre, A s sqrt(2 pi),
        # up to the centre's distance from the nearest pixel centre.
        assert img.max() <= a * s * np.sqrt(2 * np.pi) * (1 + 2e-3)


def test_arrays_of_any_real_dtype_layout_and_byte_order_are_converted(blobs):
    ref_vol = fvr.Volume(blobs)
    r = fvr.Renderer(ref_vol, size=(24, 24), cache=False)
    ref = r.render(view=(1, 0.5, 0.2))
    variants = {
        "float64 big-endian": blobs.astype(">f8"),
        "Fortran order": np.asfortranarray(blobs),
        "strided view": np.repeat(blobs, 2, axis=2)[:, :, ::2],
        # As an array unpickled from a buffer can be: contiguous, unaligned.
        "unaligned": np.frombuffer(b"\0" + blobs.tobytes(), dtype=np.float32, offset=1).reshape(blobs.shape),
    }
    assert not variants["unaligned"].flags.aligned
    for name, arr in variants.items():
        vol = fvr.Volume(arr)
        assert vol.shape == blobs.shape
        img = fvr.Renderer(vol, size=(24, 24), cache=False).render(view=(1, 0.5, 0.2))
        assert np.array_equal(img, ref), name
    ints = (blobs * 1000).astype(np.int16)
    assert np.array_equal(fvr.Volume(ints).to_numpy(), ints.astype(np.float32))
    assert fvr.Volume(ints.astype(">u2")).to_numpy().dtype == np.float32


def test_samples_are_numpys_float32_cast_for_every_dtype_and_layout(rng):
    # Values that float32 cannot all hold exactly (large ints, float64
    # digits): the conversion must round as numpy's cast does.
    base = rng.normal(size=(5, 6, 7)) * 3e4
    for dtype in ["f4", "f8", "i1", "u1", "i2", "u2", "i4", "u4", "i8", "u8", "?", "f2", ">i2", ">f4", ">f8"]:
        if np.dtype(dtype).kind in "iu":
            info = np.iinfo(dtype)
            a = np.clip(base * 1e5, info.min, info.max).astype(dtype)
        else:
            # float16 holds at most 65504.
            a = (base > 0) if dtype == "?" else (base / 10 if dtype == "f2" else base).astype(dtype)
        for name, arr in {
            "C order": a,
            "Fortran order": np.asfortranarray(a),
            "negative strides": a[::-1, :, ::-2],
            "transposed": a.transpose(2, 0, 1),
        }.items():
            got = fvr.Volume(arr).to_numpy()
            want = np.asarray(arr, dtype=np.float32)
            assert got.shape == want.shape and np.array_equal(got, want), (dtype, name)


def test_the_plan_is_the_cli_plan_object(blobs):
    r = fvr.Renderer(fvr.Volume(blobs), size=(32, 32), shading="sh", tolerance=1e-3, cache=False)
    p = r.plan
    assert isinstance(p, dict)
    assert p == json.loads(r.plan_json)
    assert p["predicted_error"] <= 1e-3
    assert p["term_count"] == len(p["terms"]) and p["term_count"] >= 2
    assert p["image"] == {"width": 32, "height": 32, "pixel_size": r.pixel_size}
    for key in ("kernel", "sigma", "precision", "error_terms", "spectrum_grid", "per_frame"):
        assert key in p


def test_render_many_releases_the_interpreter(blobs):
    r = fvr.Renderer(fvr.Volume(blobs), size=(128, 128), cache=False)
    views = np.random.default_rng(1).normal(size=(400, 3))
    done = threading.Event()
    ticks = 0

    def work():
        r.render_many(views)
        done.set()

    t = threading.Thread(target=work)
    start = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks += 1
    t.join()
    elapsed = time.perf_counter() - start
    print(f"{ticks} loop iterations of this thread during a {elapsed:.2f} s render_many")
    # Holding the interpreter would leave this loop a few switch intervals at most.
    assert ticks > 10000


def test_load_reads_what_the_cli_reads(tmp_path, blobs):
    p = tmp_path / "v.npy"
    np.save(p, blobs)
    vol = fvr.load(p, spacing=(0.5, 0.5, 2.0))
    assert vol.shape == blobs.shape and vol.spacing == (0.5, 0.5, 2.0)
    assert np.array_equal(vol.to_numpy(), blobs)
    raw = tmp_path / "v.raw"
    blobs.astype("<i2").tofile(raw)
    n = blobs.shape[0]
    v2 = fvr.load(raw, dims=(n, n, n), dtype="i16", endian="little")
    assert np.array_equal(v2.to_numpy(), blobs.astype("<i2").astype(np.float32))
