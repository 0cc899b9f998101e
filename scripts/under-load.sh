#!/usr/bin/env bash
# The tests that measure wall-clock time, run ROUNDS times (default 3)
# while two busy loops keep both cores of the machine occupied: CI runs on
# a shared 2-core machine, and these tests must hold there. Prints each
# run's outcome and fails if any run failed.
#   scripts/under-load.sh [ROUNDS]
set -euo pipefail
ROUNDS="${1:-3}"
CARGO="${CARGO:-cargo}"
# One suite per line: cargo test arguments.
SUITES=(
    "-p tactile --lib -- controller::runner embodiment::cyclic"
    "-p tactile --test gcode_wire"
    "-p tactile-sim --test realtime --test udp_embodiment"
    "-p tactile-sim --test industrial_egm --test industrial_rsi --test industrial_rtde --test industrial_fanuc"
    "-p tactile-firmware-bridge --test loopback"
    "-p tactile-cli --test bridge_cli --test gantry_cli --test run_cli"
)
# The vendors' own client libraries against the simulated controllers
# (tests/python, make test's venv), through the debug CLI built below.
PYTESTS="tests/python/test_egm_vendor.py tests/python/test_fanuc_vendor.py tests/python/test_rsi_vendor.py tests/python/test_rtde_vendor.py"
# Build first, unloaded: the load is for the tests, not the compiler.
for suite in "${SUITES[@]}"; do
    # shellcheck disable=SC2086
    $CARGO test --quiet --no-run $suite
done
$CARGO build --quiet -p tactile-cli
busy=()
cleanup() { ((${#busy[@]})) && kill "${busy[@]}" 2>/dev/null || true; }
trap cleanup EXIT
for _ in 1 2; do
    (while :; do :; done) &
    busy+=("$!")
done
failed=0
# run ROUND LABEL PATTERN CMD...: runs CMD once, prints its outcome, and on
# failure the log's lines matching PATTERN.
run() {
    local round=$1 label=$2 pattern=$3 log start
    shift 3
    log="$(mktemp)"
    start=$SECONDS
    if "$@" >"$log" 2>&1; then
        echo "under load, round $round: ok      ($((SECONDS - start)) s) $label"
    else
        echo "under load, round $round: FAILED  ($((SECONDS - start)) s) $label"
        grep -E "$pattern" "$log" | head -20 | sed 's/^/    /'
        failed=$((failed + 1))
    fi
    rm -f "$log"
}
for round in $(seq 1 "$ROUNDS"); do
    for suite in "${SUITES[@]}"; do
        # shellcheck disable=SC2086
        run "$round" "$suite" "panicked at|^---- |assert" $CARGO test --quiet $suite
    done
    # shellcheck disable=SC2086
    run "$round" "pytest (vendor clients)" "^E |Error|FAILED" \
        env TACTILE_BIN=target/debug/tactile .venv/bin/python -m pytest -q $PYTESTS
done
runs=$((ROUNDS * (${#SUITES[@]} + 1)))
if ((failed)); then
    echo "under load: $failed of $runs runs failed" >&2
    exit 1
fi
echo "under load: all $runs runs passed"
