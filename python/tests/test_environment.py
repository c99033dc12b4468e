"""What importing the package does to the process's environment."""

import os
import subprocess
import sys

# A small render with backend="auto", which probes the Vulkan adapters.
PROBE = (
    "import numpy as np, fvr\n"
    "v = fvr.Volume(np.ones((8, 8, 8), np.float32))\n"
    "r = fvr.Renderer(v, size=(16, 16), backend='auto')\n"
    "assert r.render(view=(0, 1, 0)).shape == (16, 16)\n"
    "import os; print(os.environ.get('NODEVICE_SELECT', '-'))\n"
)


def run_probe(**env):
    base = {k: v for k, v in os.environ.items()
            if k not in ("XDG_RUNTIME_DIR", "WAYLAND_DISPLAY", "NODEVICE_SELECT")}
    base.update(env)
    return subprocess.run([sys.executable, "-c", PROBE], env=base, capture_output=True,
                          text=True, timeout=300)


def test_no_wayland_warning_without_a_session():
    # Mesa's device-select layer prints "XDG_RUNTIME_DIR is invalid or not
    # set" on every adapter probe without a session; the package turns the
    # layer off then, as the fvr command does.
    p = run_probe()
    assert p.returncode == 0, p.stderr
    assert "XDG_RUNTIME_DIR" not in p.stderr, p.stderr
    assert p.stdout.strip() == "1"


def test_a_session_or_the_users_choice_is_left_alone(tmp_path):
    p = run_probe(XDG_RUNTIME_DIR=str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "-"
    p = run_probe(NODEVICE_SELECT="0")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "0"
