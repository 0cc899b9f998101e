#!/usr/bin/env bash
# The wheel as a newcomer gets it: a fresh venv (out/wheel-venv, made anew
# each time), `pip install` of the wheel (numpy and onnxruntime from the
# package index, kept in out/wheel-deps), then the example run from a
# directory outside the checkout with neither TACTILE_LIBRARY nor
# ORT_DYLIB_PATH set, and its output checked by check_example.py.
# Usage: bindings/python/wheel/test.sh [DIST (dist)]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)"
DIST="${1:-$ROOT/dist}"
VERSION="$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/Cargo.toml" | head -1)"
WHEEL="$(ls "$DIST/tactile-$VERSION-py3-none-"*.whl)"
VENV="$ROOT/out/wheel-venv"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

# The dependencies as pip resolves them from the index, kept between runs
# in out/wheel-deps (pip's own cache does not keep them here); fetched again
# when the wheel's requirements are not met by what is there.
DEPS="$ROOT/out/wheel-deps"
rm -rf "$VENV"
"$ROOT/.venv/bin/python" -m venv "$VENV"
pip=("$VENV/bin/python" -m pip --disable-pip-version-check)
if ! "${pip[@]}" install --quiet --no-index --find-links "$DEPS" "$WHEEL" 2>/dev/null; then
    "${pip[@]}" download --quiet --dest "$DEPS" "$WHEEL"
    "${pip[@]}" install --quiet --no-index --find-links "$DEPS" "$WHEEL"
fi

# Outside the checkout, so neither bindings/python nor the repository's
# models or .deps can be picked up by accident.
cp "$ROOT/examples/python/pipeline_and_controller.py" "$ROOT/bindings/python/wheel/check_example.py" "$WORK/"
cd "$WORK"
clean=(env -u TACTILE_LIBRARY -u ORT_DYLIB_PATH -u PYTHONPATH -u LD_LIBRARY_PATH)
# Which package, library, ONNX Runtime and models a load really uses (the
# checkout's .deps/ would also be found through a path compiled into the
# library, so the mapped files are what tells).
"${clean[@]}" "$VENV/bin/python" - >"$WORK/where.txt" <<'PY'
import tactile
policy = tactile.Policy.load(tactile.models_dir() / "hhd-sfe-pt.onnx")
print("package", tactile.__file__)
print("models", tactile.models_dir())
print("policy", policy.mode, policy.representation)
with open("/proc/self/maps") as maps:
    for path in sorted({line.split()[-1] for line in maps if "libtactile" in line or "libonnxruntime" in line}):
        print("mapped", path)
PY
"${clean[@]}" "$VENV/bin/python" pipeline_and_controller.py >"$WORK/example.txt"
"$VENV/bin/python" check_example.py "$WORK/where.txt" "$WORK/example.txt" "$VENV"
