#!/usr/bin/env bash
# Cross-check of the `eval` binary against TrackEval 1.3.0 (+ OSPA(2)) on random MOTChallenge sets.
#
# Environment (all optional):
#   CROSSCHECK_SETS      number of random sets (default 200)
#   CROSSCHECK_SEED      generator seed (default 1)
#   CROSSCHECK_CACHE     cache folder (default ${XDG_CACHE_HOME:-$HOME/.cache}/omnitrack-crosscheck)
#   CROSSCHECK_VENV      Python venv with numpy, scipy, trackeval (default $CROSSCHECK_CACHE/venv)
#   CROSSCHECK_WORK      folder for the generated sets and outputs, kept (default: a temporary folder,
#                        removed when everything passes); its set_* entries are replaced
#   CROSSCHECK_KEEP=1    keep the work folder even when everything passes
#   CROSSCHECK_MOT17_SHARE  share of MOT17-style sets, run with --preproc mot17 (default 0.3)
#   EVAL_BIN             eval binary to test (default: cargo build --release --locked -p eval)
# Prints one MISMATCH block per failing set and ends with "N passed, M failed"; exit 0 only if all pass.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
SETS=${CROSSCHECK_SETS:-200}
SEED=${CROSSCHECK_SEED:-1}
CACHE=${CROSSCHECK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/omnitrack-crosscheck}

# shellcheck source=tools/crosscheck/setup.sh
source "$HERE/setup.sh"
setup_venv
EVAL=$(eval_binary)

if [ -n "${CROSSCHECK_WORK:-}" ]; then
    WORK=$CROSSCHECK_WORK
    mkdir -p "$WORK"
    rm -rf "$WORK"/set_*  # sets of an earlier run
else
    WORK=$(mktemp -d "${TMPDIR:-/tmp}/crosscheck.XXXXXX")
fi

MOT17_SHARE=${CROSSCHECK_MOT17_SHARE:-0.3}
PASS_PREPROC=1
if ! "$EVAL" --help 2>&1 | grep -q -- '--preproc'; then
    echo "crosscheck: $EVAL has no --preproc option; generating class -1 (no preprocessing) sets only" >&2
    MOT17_SHARE=0
    PASS_PREPROC=0
fi

echo "crosscheck: reference self-test (hand vectors, TUD files)" >&2
fetch_tud
"$PY" "$HERE/selftest_ref.py" "${TUD_ARGS[@]}" >&2

echo "crosscheck: generating $SETS sets (seed $SEED) under $WORK" >&2
"$PY" "$HERE/gen_random.py" sets --out "$WORK" --count "$SETS" --seed "$SEED" --mot17-share "$MOT17_SHARE"

echo "crosscheck: TrackEval reference" >&2
"$PY" "$HERE/trackeval_ref.py" --batch "$WORK"

echo "crosscheck: $EVAL" >&2
for set_dir in "$WORK"/set_*; do
    preproc=()
    if [ "$PASS_PREPROC" = 1 ]; then
        preproc=(--preproc "$(cat "$set_dir/preproc")")
    fi
    if ! "$EVAL" --gt "$set_dir/gt" --pred "$set_dir/pred" "${preproc[@]}" --json "$set_dir/rust.json" \
        >"$set_dir/rust.log" 2>&1; then
        "$PY" -c 'import json,sys; json.dump({"error": "eval failed: " + sys.argv[1]}, open(sys.argv[2], "w"))' \
            "$(tail -n 1 "$set_dir/rust.log")" "$set_dir/rust.json"
    fi
done

if "$PY" "$HERE/compare.py" --batch "$WORK"; then
    if [ "${CROSSCHECK_KEEP:-0}" != 1 ] && [ -z "${CROSSCHECK_WORK:-}" ]; then
        rm -rf "$WORK"
    fi
else
    echo "crosscheck: failing sets kept under $WORK (each has gt/, pred/, preproc, ref.json, rust.json, rust.log)" >&2
    exit 1
fi
