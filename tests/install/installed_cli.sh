#!/usr/bin/env bash
# The installed `tactile` finds the shipped models of its own prefix, with
# no help from the source tree or the environment: `make install` into a
# temporary prefix (debug build), the prefix copied elsewhere and the
# original removed, then the copy's bin/tactile run from /tmp without
# TACTILE_MODELS_DIR.
#
# Usage: ORT_DYLIB_PATH=.../libonnxruntime.so tests/install/installed_cli.sh
# (`make test-install` sets it). ORT_DYLIB_PATH is the ONNX Runtime
# library only; the models must come from the prefix.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
: "${ORT_DYLIB_PATH:?set ORT_DYLIB_PATH to the ONNX Runtime library (make test-install does)}"
[[ -f "$ORT_DYLIB_PATH" ]] || { echo "installed_cli: no ONNX Runtime at $ORT_DYLIB_PATH" >&2; exit 1; }
MAKE="${MAKE:-make}"

WORK="$(mktemp -d /tmp/tactile-install.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
fail() { echo "installed_cli: FAIL: $*" >&2; exit 1; }

"$MAKE" -C "$ROOT" --no-print-directory install PREFIX="$WORK/prefix" PROFILE=debug >/dev/null
cp -a "$WORK/prefix" "$WORK/moved"
rm -rf "$WORK/prefix"
PREFIX="$WORK/moved"
MODELS="$PREFIX/share/tactile/models"
[[ -x "$PREFIX/bin/tactile" ]] || fail "make install put no bin/tactile in the prefix"

# The installed tool, from /tmp, with nothing pointing at the models.
tactile() {
    (cd /tmp && env -u TACTILE_MODELS_DIR -u TACTILE_PROFILES_DIR ORT_DYLIB_PATH="$ORT_DYLIB_PATH" "$PREFIX/bin/tactile" "$@")
}
# `expect OUTPUT NEEDLE WHAT`: OUTPUT contains NEEDLE.
expect() { [[ "$1" == *"$2"* ]] || fail "$3: expected $2 in: $1"; }

# The shipped policy by default, and by name, is the prefix's, `fast`.
for args in "" "hhd-sfe-pt" "hhd-sfe-pt.onnx"; do
    # shellcheck disable=SC2086 # the name is one word, or none
    out="$(tactile policy check $args)" || fail "tactile policy check $args"
    expect "$out" "\"model\":\"$MODELS/hhd-sfe-pt.onnx\"" "policy check $args"
    expect "$out" '"preprocessing":"fast"' "policy check $args"
    expect "$out" '"mode":"fast"' "policy check $args (the pipeline)"
done
out="$(tactile policy check linear-sf)" || fail "tactile policy check linear-sf"
expect "$out" "\"model\":\"$MODELS/linear-sf.onnx\"" "policy check linear-sf"
expect "$out" '"representation":"sf"' "policy check linear-sf"

# A closed-loop run needs the shipped policy too.
out="$(tactile run --embodiment sim:panda --push 3,0,0 --seconds 1 --json)" || fail "tactile run"
expect "$out" "\"policy\":\"$MODELS/hhd-sfe-pt.onnx\"" "run"
expect "$out" '"mode":"fast"' "run"
expect "$out" '"faults":[]' "run"

# The description files are installed beside the models, and a profile
# dropped there is found by name.
PROFILES="$PREFIX/share/tactile/profiles"
for name in panda gantry3d lbr_med duaro1 lbr_med_viscous; do
    cmp -s "$PROFILES/$name.toml" "$ROOT/profiles/$name.toml" || fail "make install did not ship profiles/$name.toml"
done
sed 's/^name = "panda"/name = "mine"/' "$PROFILES/panda.toml" >"$PROFILES/mine.toml"
out="$(tactile profile check mine)" || fail "tactile profile check mine"
expect "$out" "robot mine: delta_pose commands at 100 Hz" "profile check of an installed file"
out="$(tactile profile show mine)" || fail "tactile profile show mine"
expect "$out" 'name = "mine"' "profile show of an installed file"

# Without the models, the error says every place it looked.
rm "$MODELS"/*.onnx
if err="$(tactile policy check 2>&1)"; then fail "policy check without models succeeded: $err"; fi
expect "$err" "TACTILE_MODELS_DIR (not set)" "missing model"
expect "$err" "install prefix $MODELS" "missing model"
expect "$err" "source tree (no workspace" "missing model"

echo "installed_cli: ok (tactile in $PREFIX/bin finds $MODELS and $PROFILES)"
