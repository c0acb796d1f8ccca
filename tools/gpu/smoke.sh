#!/usr/bin/env bash
# The GPU build end to end on whatever Vulkan device this machine has (in CI, Mesa's software
# Vulkan): builds train, infer and gpu-check with `--features wgpu` (dev profile), trains the
# tiny preset for a few steps with a validation at the end, and tracks the validation sequence
# with the checkpoint it wrote. Fails if either fails, or leaves no checkpoint or no result file.
# `gpu-check` is only built here: on software Vulkan its `--size small` run takes over 6 minutes
# (its `small` training steps), so it is run by hand (`tools/gpu/run.sh --size small`).
#
#   tools/gpu/smoke.sh             # after a workspace test build (CI), only train and infer rebuild
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TERM_COLOR=never

cargo build --locked -p train -p infer --features train/wgpu,infer/wgpu --bins
bin=${CARGO_TARGET_DIR:-$PWD/target}/debug
work=$(mktemp -d "${TMPDIR:-/tmp}/gpu-smoke.XXXXXX")
trap 'rm -rf "$work"' EXIT

step() { printf 'smoke: %s (%s)\n' "$1" "$(date -u +%H:%M:%S)" >&2; }

step "train --preset tiny on wgpu"
"$bin/train" --preset tiny --max-steps 4 --checkpoint-every 2 --train-sequences 1 \
    --val-sequences 1 --frames 8 --quiet --out "$work/run"
[ -s "$work/run/checkpoint/model.mpk" ] || { echo "smoke: train left no checkpoint" >&2; exit 1; }

step "infer on wgpu with that checkpoint"
"$bin/infer" --checkpoint "$work/run/checkpoint" --input "$work/run/val-data" \
    --out "$work/tracks" --mode ensemble
ls "$work/tracks"/*.txt >/dev/null 2>&1 || { echo "smoke: infer wrote no result file" >&2; exit 1; }

step "done"
