#!/usr/bin/env bash
# Builds the release binaries with both GPU backends (`--features wgpu,cuda`) and packs what must
# travel to a GPU machine that has no Rust toolchain: the binaries and run.sh, stripped, in
# target/omnitrack-gpu.tar.gz (at most 60 MiB).
#
#   tools/gpu/build.sh          # here (slow: the release build of the whole network)
#   scp target/omnitrack-gpu.tar.gz gpu-machine: && ssh gpu-machine \
#       'tar xzf omnitrack-gpu.tar.gz && omnitrack-gpu/run.sh > figures.json'
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TERM_COLOR=never

cargo build --release --locked -p train --features wgpu,cuda --bin gpu-check --bin train
cargo build --release --locked -p infer --features wgpu,cuda --bin infer

pack=target/gpu-pack/omnitrack-gpu
rm -rf target/gpu-pack
mkdir -p "$pack"
for bin in gpu-check train infer; do
    cp "target/release/$bin" "$pack/"
    strip "$pack/$bin" 2>/dev/null || true
done
cp tools/gpu/run.sh "$pack/"
tar -C target/gpu-pack -czf target/omnitrack-gpu.tar.gz omnitrack-gpu
bytes=$(stat -c %s target/omnitrack-gpu.tar.gz)
limit=$((60 * 1024 * 1024))
printf 'target/omnitrack-gpu.tar.gz: %.1f MiB\n' "$(echo "$bytes / 1048576" | bc -l)"
if [ "$bytes" -gt "$limit" ]; then
    echo "error: the pack is over 60 MiB" >&2
    exit 1
fi
