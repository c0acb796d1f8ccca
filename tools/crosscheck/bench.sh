#!/usr/bin/env bash
# Benchmark (not a test): whole-process wall time of the TrackEval reference driver (HOTA + CLEAR + Identity,
# alone and with OSPA(2)) against the `eval` binary on one large generated set, same machine, same run; checks
# that the numbers agree (compare.py) and prints the speed-up.
#
# Environment (all optional):
#   BENCH_SEQUENCES / BENCH_FRAMES / BENCH_OBJECTS   set size (default 50 x 1000 x 30 objects in view)
#   BENCH_SEED       generator seed (default 7)
#   BENCH_RUNS       timed runs of eval; the median is reported (default 5)
#   BENCH_TE_RUNS    timed runs of TrackEval; the median is reported (default 1)
#   BENCH_DIR        where the set is generated (default: in the cache; reused when complete)
#   BENCH_EVAL_ARGS  extra eval arguments, e.g. "--threads 1" (default none: all cores)
#   CROSSCHECK_CACHE, CROSSCHECK_VENV, EVAL_BIN      as for run.sh
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
CACHE=${CROSSCHECK_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/omnitrack-crosscheck}
SEQUENCES=${BENCH_SEQUENCES:-50}
FRAMES=${BENCH_FRAMES:-1000}
OBJECTS=${BENCH_OBJECTS:-30}
SEED=${BENCH_SEED:-7}
RUNS=${BENCH_RUNS:-5}
TE_RUNS=${BENCH_TE_RUNS:-1}
DIR=${BENCH_DIR:-$CACHE/bench-${SEQUENCES}x${FRAMES}x${OBJECTS}-seed${SEED}}

# shellcheck source=tools/crosscheck/setup.sh
source "$HERE/setup.sh"
setup_venv
EVAL=$(eval_binary)

if [ ! -f "$DIR/.complete" ]; then
    echo "bench: generating $SEQUENCES sequences x $FRAMES frames x $OBJECTS objects under $DIR" >&2
    rm -rf "$DIR"
    "$PY" "$HERE/gen_random.py" large --out "$DIR" --sequences "$SEQUENCES" --frames "$FRAMES" \
        --objects "$OBJECTS" --seed "$SEED"
    touch "$DIR/.complete"
fi
OUT=$(mktemp -d "${TMPDIR:-/tmp}/bench.XXXXXX")
trap 'rm -rf "$OUT"' EXIT

# Runs "$@" RUNS times (first argument), prints the wall seconds of each run on one line.
time_runs() {
    local n=$1 i start end
    shift
    for ((i = 0; i < n; i++)); do
        start=$(date +%s.%N)
        "$@" >/dev/null
        end=$(date +%s.%N)
        echo "$start $end"
    done | awk '{printf "%.3f ", $2 - $1}'
}

# Median of the numbers on stdin (space separated).
median() {
    tr ' ' '\n' | grep -v '^$' | sort -g |
        awk '{a[NR] = $1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'
}

rows=$(cat "$DIR"/gt/*/gt/gt.txt | wc -l)
preds=$(cat "$DIR"/pred/*.txt | wc -l)
echo "bench: $SEQUENCES sequences, $FRAMES frames each, $rows GT rows, $preds result rows" >&2

echo "bench: TrackEval, HOTA + CLEAR + Identity ($TE_RUNS run(s))" >&2
te_only_times=$(time_runs "$TE_RUNS" "$PY" "$HERE/trackeval_ref.py" --gt "$DIR/gt" --pred "$DIR/pred" --no-ospa \
    --json "$OUT/trackeval-no-ospa.json")
echo "bench: TrackEval + OSPA(2), the metrics eval computes ($TE_RUNS run(s))" >&2
te_times=$(time_runs "$TE_RUNS" "$PY" "$HERE/trackeval_ref.py" --gt "$DIR/gt" --pred "$DIR/pred" \
    --json "$OUT/trackeval.json")
echo "bench: eval ($RUNS run(s))" >&2
read -r -a eval_args <<<"${BENCH_EVAL_ARGS:-}"
rs_times=$(time_runs "$RUNS" "$EVAL" --gt "$DIR/gt" --pred "$DIR/pred" "${eval_args[@]}" --json "$OUT/eval.json")

te_only=$(echo "$te_only_times" | median)
te=$(echo "$te_times" | median)
rs=$(echo "$rs_times" | median)
row() { printf '%-54s median %s s  [runs: %s]\n' "$@"; }
row "TrackEval 1.3.0, HOTA+CLEAR+Identity (python driver):" "$te_only" "$te_only_times"
row "TrackEval 1.3.0 + OSPA(2) (python driver):" "$te" "$te_times"
row "eval --release${BENCH_EVAL_ARGS:+ $BENCH_EVAL_ARGS}, all four metrics:" "$rs" "$rs_times"
awk -v a="$te_only" -v o="$te" -v b="$rs" 'BEGIN {
    printf "speed-up: %.1fx vs TrackEval alone, %.1fx vs TrackEval + OSPA(2) (target >= 20x)\n", a / b, o / b }'
if "$PY" "$HERE/compare.py" "$OUT/trackeval.json" "$OUT/eval.json"; then
    echo "numbers: identical within 1e-6 (counts exact)"
else
    echo "numbers: DIFFERENT (see above)"
    exit 1
fi
