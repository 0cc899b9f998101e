#!/usr/bin/env bash
# Builds the Python package as a platform wheel that carries libtactile.so
# (debug symbols stripped) and the shipped policy models with their cards:
# DIST/tactile-VERSION-py3-none-PLATFORM.whl. The package is staged in
# out/wheel/src so the source tree gets no build/ or copied library.
# Usage: bindings/python/wheel/build.sh [LIBDIR (out/lib)] [DIST (dist)]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)"
LIBDIR="${1:-$ROOT/out/lib}"
DIST="$(mkdir -p "${2:-$ROOT/dist}" && cd "${2:-$ROOT/dist}" && pwd)"
PY="$ROOT/.venv/bin/python"
VERSION="$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/Cargo.toml" | head -1)"
MAJOR="${VERSION%%.*}"
PACKAGE_VERSION="$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/bindings/python/pyproject.toml" | head -1)"
if [[ "$PACKAGE_VERSION" != "$VERSION" ]]; then
    echo "wheel: bindings/python/pyproject.toml has version $PACKAGE_VERSION, Cargo.toml $VERSION" >&2
    exit 1
fi
LIB="$LIBDIR/libtactile.so.$MAJOR"
[[ -f "$LIB" ]] || { echo "wheel: $LIB missing (make lib first)" >&2; exit 1; }

STAGE="$ROOT/out/wheel/src"
rm -rf "$STAGE"
mkdir -p "$STAGE/tactile/lib" "$STAGE/tactile/models"
cp "$ROOT/bindings/python/"{pyproject.toml,setup.py,README.md} "$STAGE/"
cp "$ROOT/bindings/python/tactile/"*.py "$STAGE/tactile/"
# One file under the SONAME (a wheel cannot hold symlinks); the package looks
# for libtactile.so.MAJOR first.
strip --strip-debug -o "$STAGE/tactile/lib/libtactile.so.$MAJOR" "$(realpath "$LIB")"
cp "$ROOT/models/"*.onnx "$ROOT/models/"*.json "$STAGE/tactile/models/"

rm -f "$DIST/tactile-$VERSION-"*.whl
"$PY" -m pip wheel --quiet --no-deps --wheel-dir "$DIST" "$STAGE"
WHEEL="$(ls "$DIST/tactile-$VERSION-py3-none-"*.whl)"
echo "wheel: $WHEEL ($(du -h "$WHEEL" | cut -f1))"
