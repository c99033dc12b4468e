"""Shared fixtures: small volumes, the CLI binary, and a seeded generator."""

import os
import shutil

import numpy as np
import pytest


def require(what: str) -> None:
    """Skips a test whose tool is missing, or fails it under FVR_REQUIRE_PYTHON=1 (CI)."""
    if os.environ.get("FVR_REQUIRE_PYTHON", "0") not in ("", "0"):
        pytest.fail(f"FVR_REQUIRE_PYTHON is set but {what}")
    pytest.skip(what)


@pytest.fixture(scope="session")
def fvr_bin() -> str:
    """The `fvr` binary: $FVR_BIN, else one on PATH."""
    path = os.environ.get("FVR_BIN") or shutil.which("fvr")
    if not path:
        require("no fvr binary (set FVR_BIN)")
    return path


def blob_volume(n: int = 32, seed: int = 7) -> np.ndarray:
    """A few smooth Gaussians of different widths in an (n, n, n) box, in (z, y, x) order."""
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*(np.arange(n) - (n - 1) / 2,) * 3, indexing="ij")
    out = np.zeros((n, n, n))
    for _ in range(4):
        c = rng.uniform(-n / 6, n / 6, 3)
        s = rng.uniform(n / 14, n / 8)
        a = rng.uniform(0.5, 1.5)
        out += a * np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) / (2 * s * s))
    return out.astype(np.float32)


@pytest.fixture(scope="session")
def blobs() -> np.ndarray:
    return blob_volume()


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(2026)
