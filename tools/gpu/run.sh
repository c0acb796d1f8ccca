#!/usr/bin/env bash
# Runs on the GPU machine (no Rust toolchain needed) and prints the GPU figures as
# JSON on stdout (progress on stderr): the selective scan and the bilinear sampling at the
# paper's shapes, the `paper` preset's forward frames/s at 4160×480, `small` and `paper`
# training-step seconds per frame, and the device memory pool's size after each part.
#
#   ./run.sh                  # every backend with a driver here: cuda, and wgpu with Vulkan
#   ./run.sh --size small     # small sizes (software Vulkan, a quick try)
#   ./run.sh --backend wgpu   # one backend
#
# cuda needs the driver (libcuda.so) and NVRTC (libnvrtc.so, from the CUDA toolkit or the
# `nvidia-cuda-nvrtc-cu12` Python wheel, which is looked for below); wgpu needs a Vulkan driver.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
gpu_check="$here/gpu-check"
[ -x "$gpu_check" ] || gpu_check="$here/../../target/release/gpu-check"

# NVRTC from a Python wheel, when the toolkit is not installed.
for dir in /usr/local/cuda/lib64 $(python3 -c 'import nvidia.cuda_nvrtc, os; print(os.path.join(list(nvidia.cuda_nvrtc.__path__)[0], "lib"))' 2>/dev/null || true); do
    if ls "$dir"/libnvrtc.so* >/dev/null 2>&1; then
        export LD_LIBRARY_PATH="$dir${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
        break
    fi
done

args=("$@")
if ! printf '%s\n' "$@" | grep -qx -- --backend; then
    backends=()
    if ldconfig -p 2>/dev/null | grep -q 'libcuda\.so'; then backends+=(cuda); fi
    if ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json >/dev/null 2>&1; then
        backends+=(wgpu)
    fi
    if [ ${#backends[@]} -eq 0 ]; then
        echo "error: no CUDA driver (libcuda.so) and no Vulkan driver found on this machine" >&2
        exit 1
    fi
    args+=(--backend "$(IFS=,; echo "${backends[*]}")")
fi
exec "$gpu_check" "${args[@]}"
