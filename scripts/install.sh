#!/usr/bin/env bash
# Installs libtactile under PREFIX: lib/libtactile.so* and libtactile.a,
# include/tactile.h and tactile.hpp, the CMake package and tactile.pc, the
# `tactile` tool in bin/, the shipped policy models (with their cards)
# in share/tactile/models and the robot description files in
# share/tactile/profiles, where the tool finds them from its own path
# (bin/../share/tactile/models, .../profiles).
# Usage: scripts/install.sh PREFIX [debug|release]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX="$(mkdir -p "$1" && cd "$1" && pwd)"
PROFILE="${2:-release}"
VERSION="$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/Cargo.toml" | head -1)"
MAJOR="${VERSION%%.*}"
"$ROOT/scripts/link-libtactile.sh" "$PROFILE" "$PREFIX/lib"
install -m 644 "$ROOT/target/$PROFILE/libtactile.a" "$PREFIX/lib/libtactile.a"
install -d "$PREFIX/bin" "$PREFIX/include" "$PREFIX/lib/cmake/tactile" "$PREFIX/lib/pkgconfig" "$PREFIX/share/tactile/models" "$PREFIX/share/tactile/profiles"
install -m 755 "$ROOT/target/$PROFILE/tactile" "$PREFIX/bin/tactile"
install -m 644 "$ROOT/include/tactile.h" "$ROOT/bindings/cpp/tactile.hpp" "$PREFIX/include/"
install -m 644 "$ROOT"/models/*.onnx "$ROOT"/models/*.json "$PREFIX/share/tactile/models/"
install -m 644 "$ROOT"/profiles/*.toml "$PREFIX/share/tactile/profiles/"
fill() { sed -e "s|@VERSION@|$VERSION|g" -e "s|@MAJOR@|$MAJOR|g" -e "s|@PREFIX@|$PREFIX|g" "$1" >"$2"; }
fill "$ROOT/bindings/cpp/tactileConfig.cmake.in" "$PREFIX/lib/cmake/tactile/tactileConfig.cmake"
fill "$ROOT/bindings/cpp/tactileConfigVersion.cmake.in" "$PREFIX/lib/cmake/tactile/tactileConfigVersion.cmake"
fill "$ROOT/bindings/cpp/tactile.pc.in" "$PREFIX/lib/pkgconfig/tactile.pc"
echo "installed libtactile $VERSION in $PREFIX"
