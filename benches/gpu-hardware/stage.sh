#!/usr/bin/env bash
# Builds what measure.sh runs on a GPU machine that has no Rust toolchain,
# into one folder (default .gpu-kit at the repository's root, git-ignored):
#   fvr.xz            the release command-line tool
#   gpu-bench.xz      the criterion GPU bench (`cargo bench --bench gpu`)
#   fvr-gpu-tests.xz  fvr-gpu's integration tests (GPU frame = CPU frame, ...)
# (stripped, xz-compressed)
#   deb/           the Vulkan and GL loaders as Debian packages (apt-get
#                  download), for a machine whose image lacks libvulkan
#   STAMP          the commit the kit was built from, the toolchain and the
#                  date (measure.sh prints it, so every figure names the code
#                  it measured)
# A kit whose STAMP names the checkout's commit, built from a tree with no
# uncommitted change to tracked files, is current: the script says so and
# builds nothing (the cold build takes about half an hour on two cores),
# unless --force.
# Usage: benches/gpu-hardware/stage.sh [KIT_DIR] [--force]
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
kit="$root/.gpu-kit"
force=0
for arg in "$@"; do
    case "$arg" in
        --force) force=1 ;;
        -*) echo "stage.sh: unknown option $arg; usage: stage.sh [KIT_DIR] [--force]" >&2; exit 2 ;;
        *) kit="$arg" ;;
    esac
done
cd "$root"
mkdir -p "$kit/deb"
# The packed binaries, each as NAME.xz in the kit.
binaries=(fvr gpu-bench fvr-gpu-tests)
packed() { for name in "${binaries[@]}"; do [ -f "$kit/$name.xz" ] || return 1; done; }

# What the kit would be built from: the commit, and whether tracked files
# differ from it (then the kit is never current: the commit does not name it).
commit="$(git rev-parse HEAD)"
if git diff --quiet HEAD --; then tree="clean"; else tree="with uncommitted changes"; fi
if [ "$force" = 0 ] && [ "$tree" = clean ] && [ -f "$kit/STAMP" ] \
    && grep -qx "commit $commit (clean)" "$kit/STAMP" \
    && packed; then
    echo "== $kit is current (built from $commit); nothing to build (--force rebuilds)"
    cat "$kit/STAMP"
    exit 0
fi
rm -f "$kit/STAMP"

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
for name in "${binaries[@]}"; do rm -f "$kit/$name"; done

echo "== Vulkan and GL loaders (Debian packages)"
(cd "$kit/deb" && chmod a+rwx . && apt-get download libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 >/dev/null)
ls "$kit/deb"

# Written last: a kit cut short by an error has no STAMP and is rebuilt.
{
    echo "commit $commit ($tree)"
    echo "subject $(git log -1 --format=%s | cut -c1-120)"
    echo "toolchain $(rustc -V)"
    echo "built $(date -u +%Y-%m-%dT%H:%M:%SZ)"
} >"$kit/STAMP"
cat "$kit/STAMP"
du -sh "$kit"
