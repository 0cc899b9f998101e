#!/usr/bin/env bash
# One idempotent set-up for a fresh machine: system packages, the ONNX Runtime
# library, the Python venv the tests use, and the tools of `make test` and
# `make docs` (cargo-fuzz, mdbook). Fast (about a second) when everything is
# already there; `make demo`, `make test` and `make docs` call it first.
#
#   scripts/setup.sh          install what is missing
#   scripts/setup.sh --check  report what is missing, install nothing
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEPS="$ROOT/.deps"
VENV="$ROOT/.venv"
ORT_VERSION="1.31.1"
ORT_DIR="$DEPS/onnxruntime-$ORT_VERSION"
CHECK_ONLY=0
[[ "${1:-}" == "--check" ]] && CHECK_ONLY=1

# make test compiles the workspace's crates with clippy-driver -D warnings
# (scripts/clippy-rustc.sh); a crate `cargo install` builds is the member of
# a workspace of its own, and must not be linted.
unset RUSTC_WORKSPACE_WRAPPER

log() { printf 'setup: %s\n' "$*" >&2; }
die() { printf 'setup: error: %s\n' "$*" >&2; exit 1; }

# --- system packages --------------------------------------------------------
# OpenCV for the camera sensor and the reference Farneback; clang and
# libclang-dev for the opencv crate's binding generator; fonts for the demo
# picture's labels; cmake for the C++ package test; abi-compliance-checker
# for make check-abi; protoc for the ONNX schema the training tools export
# with (candle-onnx generates it at build time); socat for the G-code
# tests' pty pairs (a stand-in cable).
APT_PACKAGES=(libopencv-dev clang libclang-dev pkg-config fonts-dejavu-core cmake abi-compliance-checker xz-utils protobuf-compiler socat)
missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    ((CHECK_ONLY)) && die "missing system packages: ${missing[*]}"
    log "installing system packages: ${missing[*]}"
    SUDO=""
    [[ $(id -u) -ne 0 ]] && SUDO="sudo"
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq || die "apt-get update failed"
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
        || die "apt-get install ${missing[*]} failed"
fi

# --- Python venv ------------------------------------------------------------
# Versions match what Debian's OpenCV 4.6 computes, so the Python reference
# pipeline and the Rust one are compared on equal terms.
REQS="$ROOT/scripts/requirements.txt"
stamp="$VENV/.requirements.sha256"
want="$(sha256sum "$REQS" | cut -d' ' -f1)"
if [[ ! -x "$VENV/bin/python" || "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
    ((CHECK_ONLY)) && die "python venv missing or out of date: $VENV"
    log "creating python venv in $VENV"
    python3 -m venv "$VENV" || die "python3 -m venv failed (is python3-venv installed?)"
    "$VENV/bin/pip" install -q --disable-pip-version-check -r "$REQS" || die "pip install failed"
    echo "$want" >"$stamp"
fi

# --- cargo-fuzz (the reader's fuzz target in make test) ---------------------
if ! command -v cargo-fuzz >/dev/null 2>&1 && [[ ! -x "$HOME/.cargo/bin/cargo-fuzz" ]]; then
    ((CHECK_ONLY)) && die "cargo-fuzz missing"
    log "installing cargo-fuzz"
    cargo install --quiet --locked cargo-fuzz@0.13.2 || die "cargo install cargo-fuzz failed"
fi

# --- mdBook (make docs: the user guide) -------------------------------------
# Pinned; built without its `serve` and `watch` features (a web server and a
# file watcher, with their dependencies: `make docs` only builds).
MDBOOK_VERSION="0.5.4"
mdbook_ok() { [[ "$("$1" --version 2>/dev/null)" == "mdbook v$MDBOOK_VERSION" ]]; }
if ! mdbook_ok mdbook && ! mdbook_ok "${CARGO_HOME:-$HOME/.cargo}/bin/mdbook"; then
    ((CHECK_ONLY)) && die "mdbook $MDBOOK_VERSION missing"
    log "installing mdbook $MDBOOK_VERSION (a few minutes, once)"
    cargo install --quiet --locked "mdbook@$MDBOOK_VERSION" --no-default-features --features search \
        || die "cargo install mdbook failed"
fi

# --- ONNX Runtime -----------------------------------------------------------
# The shared library from the PyPI wheel (no network but the registries here).
ORT_LIB="$ORT_DIR/lib/libonnxruntime.so.$ORT_VERSION"
if [[ ! -f "$ORT_LIB" ]]; then
    ((CHECK_ONLY)) && die "ONNX Runtime library missing: $ORT_LIB"
    log "fetching ONNX Runtime $ORT_VERSION from PyPI"
    tmp="$(mktemp -d)"
    trap 'rm -rf "$tmp"' EXIT
    "$VENV/bin/pip" download -q --disable-pip-version-check --no-deps \
        "onnxruntime==$ORT_VERSION" -d "$tmp" || die "could not download onnxruntime==$ORT_VERSION"
    mkdir -p "$ORT_DIR/lib"
    "$VENV/bin/python" - "$tmp" "$ORT_DIR/lib" <<'PY'
import pathlib, sys, zipfile
src, dst = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
wheel = next(src.glob("onnxruntime-*.whl"))
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name.startswith("onnxruntime/capi/libonnxruntime.so"):
            (dst / pathlib.Path(name).name).write_bytes(z.read(name))
PY
    [[ -f "$ORT_LIB" ]] || die "the wheel did not contain libonnxruntime.so.$ORT_VERSION"
    ln -sf "libonnxruntime.so.$ORT_VERSION" "$ORT_DIR/lib/libonnxruntime.so"
    ln -sfn "onnxruntime-$ORT_VERSION" "$DEPS/onnxruntime"
fi
exit 0
