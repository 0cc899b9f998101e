#!/usr/bin/env bash
# The compiler of the workspace's own crates in `make test`: clippy-driver
# (rustc with clippy's lints; what `cargo clippy` runs, there in check
# mode) with warnings as errors, set as RUSTC_WORKSPACE_WRAPPER. So the
# build that the tests run from is also the lint, and dependencies are
# compiled once instead of once checked for clippy and once built: a clean
# clone spent 346 s in `cargo clippy --workspace --all-targets` before its
# tests compiled (2026-12-18). Dependencies are not workspace members and
# cargo compiles them with rustc as before.
#
#   scripts/clippy-rustc.sh rustc ARGS...   (as cargo calls it)
#   scripts/clippy-rustc.sh --self-test     a needless `return` must fail,
#                                           the same function without it pass
set -euo pipefail

if [[ "${1:-}" != "--self-test" ]]; then
    exec clippy-driver "$@" -D warnings
fi

dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
printf 'pub fn one() -> i32 {\n    return 1;\n}\n' >"$dir/lint.rs"
if out="$("$0" rustc --edition 2024 --crate-type lib --out-dir "$dir" "$dir/lint.rs" 2>&1)"; then
    echo "clippy-rustc self-test: a needless return compiled without an error" >&2
    exit 1
fi
if ! grep -q "clippy::needless_return" <<<"$out"; then
    printf 'clippy-rustc self-test: failed, but not on the lint:\n%s\n' "$out" >&2
    exit 1
fi
printf 'pub fn one() -> i32 {\n    1\n}\n' >"$dir/lint.rs"
"$0" rustc --edition 2024 --crate-type lib --out-dir "$dir" "$dir/lint.rs"
echo "clippy-rustc self-test: clippy's lints are errors in make test's build"
