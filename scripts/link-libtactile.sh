#!/usr/bin/env bash
# Links libtactile.so from the Rust static library, so that the shared
# library exports exactly the C API (tactile_*) and carries a SONAME with
# the major version. Usage: scripts/link-libtactile.sh debug|release OUTDIR [ARCHIVE]
# (ARCHIVE: another build of the static library, e.g. the fault-injection one).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PROFILE="${1:-debug}"
OUT="${2:-$ROOT/out/lib}"
VERSION="$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/Cargo.toml" | head -1)"
MAJOR="${VERSION%%.*}"
ARCHIVE="${3:-$ROOT/target/$PROFILE/libtactile.a}"
[[ -f "$ARCHIVE" ]] || { echo "link-libtactile: $ARCHIVE missing (cargo build -p tactile-capi first)" >&2; exit 1; }
mkdir -p "$OUT"
# Native libraries the static library needs (rustc --print native-static-libs,
# with OpenCV cut down to the modules libtactile uses; --as-needed drops
# the rest).
NATIVE=(-ldl -lstdc++ -lopencv_videoio -lopencv_video -lopencv_imgproc -lopencv_core -lgcc_s -lutil -lrt -lpthread -lm -lc)
cc -shared -o "$OUT/libtactile.so.$VERSION" \
    -Wl,-soname,"libtactile.so.$MAJOR" \
    -Wl,--version-script="$ROOT/capi/libtactile.map" \
    -Wl,--as-needed -Wl,--gc-sections \
    -Wl,--whole-archive "$ARCHIVE" -Wl,--no-whole-archive "${NATIVE[@]}"
ln -sf "libtactile.so.$VERSION" "$OUT/libtactile.so.$MAJOR"
ln -sf "libtactile.so.$MAJOR" "$OUT/libtactile.so"
