#!/usr/bin/env bash
# Builds what measure.sh runs on a GPU machine that has no Rust toolchain,
# into one folder (default .gpu-kit at the repository's root, git-ignored):
#   fvr.xz            the release command-line tool
#   gpu-bench.xz      the criterion GPU bench (`cargo bench --bench gpu`)
#   fvr-gpu-tests.xz  fvr-gpu's integration tests (GPU frame = CPU frame, ...)
# (stripped, xz-compressed)
#   deb/           the Vulkan and GL loaders as Debian packages (apt-get
#                  download), for a machine whose image lacks libvulkan
# Usage: benches/gpu-hardware/stage.sh [KIT_DIR]
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
kit="${1:-$root/.gpu-kit}"
cd "$root"
mkdir -p "$kit/deb"

# The executable of the target of kind $1 (bench, test) in cargo's JSON messages.
executable() {
    python3 -c '
import json, sys
kind = sys.argv[1]
exe = None
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m.get("executable") and kind in m["target"]["kind"]:
        exe = m["executable"]
if not exe:
    sys.exit(f"no {kind} executable in cargo'"'"'s output")
print(exe)' "$1"
}

echo "== release build: fvr, the gpu bench, the fvr-gpu tests"
cargo build --release --bin fvr
bench="$(cargo bench --bench gpu --no-run --message-format=json | executable bench)"
tests="$(cargo test --release -p fvr-gpu --test integration --no-run --message-format=json | executable test)"
target="${CARGO_TARGET_DIR:-target}"
# Stripped and xz-compressed: the three binaries are 79 MB stripped,
# 17 MB compressed (measure.sh unpacks them).
for pair in "$target/release/fvr:fvr" "$bench:gpu-bench" "$tests:fvr-gpu-tests"; do
    src="${pair%%:*}"
    dst="$kit/${pair##*:}.xz"
    strip -o "$kit/.stripped" "$src"
    xz -T0 -6 -c "$kit/.stripped" >"$dst"
    rm -f "$kit/.stripped"
    echo "$dst: $(du -h "$dst" | cut -f1)"
done
rm -f "$kit/fvr" "$kit/gpu-bench" "$kit/fvr-gpu-tests"

echo "== Vulkan and GL loaders (Debian packages)"
(cd "$kit/deb" && chmod a+rwx . && apt-get download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 >/dev/null)
ls "$kit/deb"
du -sh "$kit"
