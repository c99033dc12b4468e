#!/usr/bin/env bash
# Measures fvr on a hardware GPU from the folder stage.sh made, writing
# everything to OUT_DIR: measure.log (every step's output), bench-gpu.json
# and bench-gpu.md (`fvr bench --section gpu`). Steps run most important
# first, each under its own time limit, so a run cut short keeps what it
# measured. Run from the repository's root (the bundled head is in assets/).
#
# Usage: benches/gpu-hardware/measure.sh KIT_DIR OUT_DIR [--install-loader] [--quick] [--no-512] [--budget S]
#   --budget S        the whole run's wall-clock budget in seconds (default
#                     1050, the steps' limits together): each step's limit
#                     is cut to what is left, and a step with under 20 s
#                     left is skipped
#   --install-loader  unpack KIT_DIR/deb's loaders into / when ldconfig
#                     knows no libvulkan (a bare container image)
#   --quick           `fvr bench --quick` sizes (256^3 -> 512^2 only)
#   --no-512          the criterion bench without 512^3 (FVR_BENCH_512 unset;
#                     its SH order 2 spectrum at sigma 2 is 29.6 GiB)
set -uo pipefail
usage="usage: measure.sh KIT_DIR OUT_DIR [--install-loader] [--quick] [--no-512] [--budget S]"
kit="$(cd "${1:?$usage}" && pwd)"
out="${2:?$usage}"
shift 2
install_loader=0
quick=()
with512=1
budget=1050
while [ $# -gt 0 ]; do
    case "$1" in
        --install-loader) install_loader=1 ;;
        --quick) quick=(--quick) ;;
        --no-512) with512=0 ;;
        --budget)
            budget="${2:-}"
            [[ "$budget" =~ ^[0-9]+$ ]] || { echo "measure.sh: --budget needs whole seconds, got '$budget'" >&2; exit 2; }
            shift ;;
        *) echo "measure.sh: unknown option $1; $usage" >&2; exit 2 ;;
    esac
    shift
done
mkdir -p "$out"
log="$out/measure.log"
: >"$log"
started=$(date +%s)

say() { echo "$*" | tee -a "$log"; }
# step SECONDS TITLE COMMAND...: one step under `timeout`, its output in the log.
step() {
    local limit="$1" title="$2"
    shift 2
    local left=$((budget - ($(date +%s) - started)))
    say ""
    if [ "$left" -lt 20 ]; then
        say "== $title: skipped, ${left} s of the budget left"
        return
    fi
    [ "$left" -lt "$limit" ] && limit="$left"
    say "== $title ($(($(date +%s) - started)) s in, limit $limit s)"
    timeout --kill-after=10 "$limit" "$@" 2>&1 | tee -a "$log"
    local rc=${PIPESTATUS[0]}
    [ "$rc" -eq 0 ] || say "-- $title: exit status $rc$( [ "$rc" -eq 124 ] && echo ' (time limit)')"
    return "$rc"
}

# The kit's binaries, unpacked (xz, else Python's lzma).
bin="$(mktemp -d)"
for exe in fvr gpu-bench fvr-gpu-tests; do
    [ -f "$kit/$exe.xz" ] || { echo "measure.sh: $kit/$exe.xz missing: run stage.sh first" >&2; exit 2; }
    if command -v xz >/dev/null 2>&1; then
        xz -dc "$kit/$exe.xz" >"$bin/$exe"
    else
        python3 -c 'import lzma, shutil, sys; shutil.copyfileobj(lzma.open(sys.argv[1]), open(sys.argv[2], "wb"))' \
            "$kit/$exe.xz" "$bin/$exe"
    fi || { echo "measure.sh: cannot unpack $kit/$exe.xz" >&2; exit 2; }
    chmod +x "$bin/$exe"
done
if [ "$install_loader" = 1 ] && ! ldconfig -p | grep -q libvulkan; then
    for f in "$kit"/deb/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
# NVIDIA's Vulkan driver lives in libGLX_nvidia.so.0; the loader finds it
# through a manifest (nvidia_icd.json) in its standard folders. Container
# runtimes mount the manifest under /usr/local/nvidia, or (older ones) mount
# the library without any manifest: then one is written here. Without the
# library (a runtime that mounted only the compute libraries) there is no
# Vulkan driver to find, and the run stops after the adapter probe.
std_icds="$(ls /usr/share/vulkan/icd.d/*nvidia* /etc/vulkan/icd.d/*nvidia* 2>/dev/null | head -1)"
nv=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
glx_nvidia="$(ldconfig -p 2>/dev/null | awk '/libGLX_nvidia\.so\.0/ {print $NF; exit}')"
if [ -z "$glx_nvidia" ]; then
    for d in /usr/local/nvidia/lib64 /usr/lib/x86_64-linux-gnu /usr/lib64 /usr/lib; do
        [ -e "$d/libGLX_nvidia.so.0" ] && { glx_nvidia="$d/libGLX_nvidia.so.0"; break; }
    done
fi
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -z "$std_icds" ]; then
    if [ -f "$nv" ]; then
        export VK_DRIVER_FILES="$nv"
    elif [ -n "$glx_nvidia" ]; then
        icd="$(mktemp -d)/nvidia_icd.json"
        printf '{"file_format_version": "1.0.0", "ICD": {"library_path": "%s", "api_version": "1.3.0"}}\n' \
            "$glx_nvidia" >"$icd"
        export VK_DRIVER_FILES="$icd"
    fi
fi
# Older loaders read VK_ICD_FILENAMES instead.
[ -n "${VK_DRIVER_FILES:-}" ] && export VK_ICD_FILENAMES="$VK_DRIVER_FILES"
nvegl=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
[ -f "$nvegl" ] && export __EGL_VENDOR_LIBRARY_FILENAMES="${__EGL_VENDOR_LIBRARY_FILENAMES:-$nvegl}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
# Nothing is cached between runs on a lent machine: leave the cache off.
export FVR_NO_CACHE=1
fvr="$bin/fvr"
# 512^3 -> 1024^2 with SH order 2 needs ~13 GiB of spectrum, over the
# default 8 GiB limit: allow half the available memory.
big="$(awk '/^MemAvailable:/ {printf "%dK", $2 / 2}' /proc/meminfo)"
[ -n "$big" ] || big=8G

# The code measured: the kit's stamp (a kit staged before stamps had none).
say "== the kit: $kit"
if [ -f "$kit/STAMP" ]; then sed 's/^/   /' "$kit/STAMP" | tee -a "$log"; else say "   no STAMP: built by an older stage.sh, commit unknown"; fi

export glx_nvidia std_icds
step 30 "the machine" sh -c 'nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv 2>&1; nproc; free -g | head -2
    echo "libvulkan entries in ldconfig: $(ldconfig -p | grep -c libvulkan)"
    echo "NVIDIA Vulkan driver (libGLX_nvidia.so.0): ${glx_nvidia:-none found}"
    echo "Vulkan manifests in the standard folders: ${std_icds:-none for NVIDIA}; VK_DRIVER_FILES=${VK_DRIVER_FILES:-unset}"
    echo "NVIDIA_DRIVER_CAPABILITIES=${NVIDIA_DRIVER_CAPABILITIES:-unset}"'
if ! step 60 "adapter probe: a small frame with --backend gpu" \
    "$fvr" render --phantom spheres --phantom-size 32 --size 64 --backend gpu --timings --out "$out/probe.png"; then
    say ""
    if [ -z "$glx_nvidia" ] && [ -z "$std_icds" ] && [ ! -f "$nv" ]; then
        say "== stopped: no NVIDIA Vulkan driver in this image (no libGLX_nvidia.so.0, no manifest); a container"
        say "   runtime mounts it when NVIDIA_DRIVER_CAPABILITIES includes graphics (or is all)"
    else
        say "== stopped: --backend gpu found no usable adapter (see the probe's message above)"
    fi
    exit 1
fi
# A software rasterizer on a machine whose GPU nvidia-smi sees: the NVIDIA
# driver did not load, and every figure below would be lavapipe's.
if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1 \
    && sed -n '/^== adapter probe/,$p' "$log" | grep -q "a software rasterizer"; then
    say ""
    say "== stopped: the probe ran on a software rasterizer though nvidia-smi sees a GPU (the NVIDIA Vulkan"
    say "   driver did not load: see the machine step's driver lines; VK_LOADER_DEBUG=error,driver says why)"
    exit 1
fi
step 300 "fvr bench --section gpu: GPU frame against the CPU frame of the same spectrum" \
    "$fvr" bench "${quick[@]}" --section gpu --json "$out/bench-gpu.json"
# The report's section alone, for the docs.
sed -n '/^## 7/,$p' "$log" >"$out/bench-gpu.md"
step 120 "fvr render --backend gpu --timings --repeat 50: the bundled head, the default scene" \
    "$fvr" render --backend gpu --timings --repeat 50 --out "$out/head.png"
step 180 "fvr render --backend gpu --timings --repeat 50: blobs 512^3 -> 1024^2, the default scene" \
    "$fvr" render --phantom blobs --phantom-size 512 --size 1024 --backend gpu --timings --repeat 50 \
    --memory "$big" --out "$out/blobs512.png"
step 120 "fvr-gpu's tests on this adapter (GPU frame = CPU frame to 1e-5, passes, formats)" \
    env FVR_REQUIRE_GPU=1 "$bin/fvr-gpu-tests" --test-threads 4 --skip wgsl::
if [ "$with512" = 1 ]; then export FVR_BENCH_512=1; else unset FVR_BENCH_512; fi
step 240 "criterion: cargo bench --bench gpu (256^3$([ "$with512" = 1 ] && echo ' and 512^3') -> 512^2 and 1024^2)" \
    "$bin/gpu-bench" --bench --warm-up-time 1 --measurement-time 3
rm -f "$out/probe.png"
say ""
say "== done in $(($(date +%s) - started)) s"
