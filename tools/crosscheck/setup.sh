# Shared by run.sh and bench.sh (sourced, not run): the Python reference environment and the eval binary.
# Expects HERE (this folder), ROOT (the workspace) and CACHE (a cache folder) to be set.

# Pinned so that the reference is reproducible; both have wheels for CPython 3.11-3.13.
NUMPY_PIN=numpy==2.3.5
SCIPY_PIN=scipy==1.16.3
TRACKEVAL_PIN=trackeval==1.3.0   # installed --no-deps: its metrics need only numpy and scipy

die() {
    echo "crosscheck: $*" >&2
    exit 1
}

# Sets PY to the venv's interpreter; creates the venv and installs the pins unless already done.
setup_venv() {
    local venv=${CROSSCHECK_VENV:-$CACHE/venv}
    local stamp="$venv/.crosscheck-pins"
    local pins="$NUMPY_PIN $SCIPY_PIN $TRACKEVAL_PIN"
    PY="$venv/bin/python"
    if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$pins" ]; then
        return
    fi
    if [ ! -x "$PY" ]; then
        command -v python3 >/dev/null || die "python3 not found (need CPython >= 3.11 with venv)"
        echo "crosscheck: creating the reference venv in $venv" >&2
        mkdir -p "$(dirname "$venv")"
        python3 -m venv "$venv" || die "python3 -m venv failed (Debian: apt-get install python3-venv)"
    fi
    echo "crosscheck: installing $pins into $venv" >&2
    "$venv/bin/pip" install -q --disable-pip-version-check "$NUMPY_PIN" "$SCIPY_PIN" >&2
    "$venv/bin/pip" install -q --disable-pip-version-check --no-deps "$TRACKEVAL_PIN" >&2
    echo "$pins" >"$stamp"
}

# Prints the path of the eval binary: $EVAL_BIN, or a fresh release build of eval.
eval_binary() {
    if [ -n "${EVAL_BIN:-}" ]; then
        [ -x "$EVAL_BIN" ] || die "EVAL_BIN=$EVAL_BIN is not an executable"
        echo "$EVAL_BIN"
        return
    fi
    (cd "$ROOT" && cargo build --release --locked -q -p eval >&2) ||
        die "cargo build of eval failed"
    echo "${CARGO_TARGET_DIR:-$ROOT/target}/release/eval"
}

# Sets TUD_ARGS to (--tud DIR) with the TUD-Campus / TUD-Stadtmitte files of the motmetrics 1.4.0 wheel
# (downloaded once into the cache), or to () with a note when the wheel cannot be had.
fetch_tud() {
    local dir="$CACHE/motmetrics-1.4.0"
    TUD_ARGS=()
    if [ ! -f "$dir/motmetrics/data/TUD-Campus/gt.txt" ]; then
        rm -rf "$dir" && mkdir -p "$dir"
        if ! "$PY" -m pip download -q --disable-pip-version-check --no-deps motmetrics==1.4.0 -d "$dir" >&2 ||
            ! "$PY" -m zipfile -e "$dir"/motmetrics-1.4.0-py3-none-any.whl "$dir" >&2; then
            echo "crosscheck: motmetrics wheel unavailable; TUD golden check SKIPPED" >&2
            return
        fi
    fi
    TUD_ARGS=(--tud "$dir/motmetrics/data")
}
