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
for round in $(seq 1 "$ROUNDS"); do
    for suite in "${SUITES[@]}"; do
        log="$(mktemp)"
        start=$SECONDS
        # shellcheck disable=SC2086
        if $CARGO test --quiet $suite >"$log" 2>&1; then
            echo "under load, round $round: ok      ($((SECONDS - start)) s) $suite"
        else
            echo "under load, round $round: FAILED  ($((SECONDS - start)) s) $suite"
            grep -E "panicked at|^---- |assert" "$log" | head -20 | sed 's/^/    /'
            failed=$((failed + 1))
        fi
        rm -f "$log"
    done
    log="$(mktemp)"
    start=$SECONDS
    # shellcheck disable=SC2086
    if TACTILE_BIN=target/debug/tactile .venv/bin/python -m pytest -q $PYTESTS >"$log" 2>&1; then
        echo "under load, round $round: ok      ($((SECONDS - start)) s) pytest (vendor clients)"
    else
        echo "under load, round $round: FAILED  ($((SECONDS - start)) s) pytest (vendor clients)"
        grep -E "^E |Error|FAILED" "$log" | head -20 | sed 's/^/    /'
        failed=$((failed + 1))
    fi
    rm -f "$log"
done
runs=$((ROUNDS * (${#SUITES[@]} + 1)))
if ((failed)); then
    echo "under load: $failed of $runs runs failed" >&2
    exit 1
fi
echo "under load: all $runs runs passed"
