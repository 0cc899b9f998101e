#!/usr/bin/env bash
# Checks libtactile's ABI against the committed baseline (capi/abi/):
#  - the exported dynamic symbols (only tactile_*, and exactly the baseline's),
#  - every struct's size and field offsets and every constant's value, as
#    the C compiler sees them through the header,
#  - abi-compliance-checker's verdict on the header and library against the
#    baseline's ABI dump (GCC reads the header; the Rust side's DWARF, which
#    abi-dumper would read, does not describe the C types).
# A difference fails unless TACTILE_VERSION_MAJOR differs from the
# baseline's (an intended break: then write a new baseline).
#
#   scripts/check-abi.sh LIB HEADER              check
#   scripts/check-abi.sh --write LIB HEADER      write a new baseline
#   scripts/check-abi.sh --self-test LIB HEADER  a broken header copy must fail
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BASE="$ROOT/capi/abi"
MODE=check
if [[ "${1:-}" == --write || "${1:-}" == --self-test ]]; then MODE="${1#--}"; shift; fi
LIB="$1"
HEADER="$2"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

symbols() {
    nm -D --defined-only "$LIB" | awk '{print $3}' | sort
}

# A C program that prints the layout of everything the header declares.
layout() {
    local header="$1"
    python3 - "$(realpath "$header")" >"$WORK/layout.c" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
print('#include <stddef.h>\n#include <stdio.h>\n#include "%s"\nint main(void) {' % sys.argv[1])
for body, name in re.findall(r"typedef struct \{(.*?)\} (\w+);", text, re.S):
    print('  printf("%s size %%zu\\n", sizeof(%s));' % (name, name))
    for field in re.findall(r"^\s*[\w\s\*]+?[\s\*](\w+)(?:\[\d+\])?;", body, re.M):
        print('  printf("%s.%s offset %%zu\\n", offsetof(%s, %s));' % (name, field, name, field))
for body, name in re.findall(r"typedef enum \{(.*?)\} (\w+);", text, re.S):
    print('  printf("%s size %%zu\\n", sizeof(%s));' % (name, name))
    for const in re.findall(r"^\s*(TACTILE_\w+)", body, re.M):
        print('  printf("%s = %%d\\n", (int)%s);' % (const, const))
for name in re.findall(r"^typedef u?int\d+_t (tactile_\w+);", text, re.M):
    print('  printf("%s size %%zu\\n", sizeof(%s));' % (name, name))
for const in re.findall(r"^#define (TACTILE_(?!H\b)\w+) ", text, re.M):
    print('  printf("%s = %%ld\\n", (long)(%s));' % (const, const))
print('  return 0;\n}')
PY
    cc -std=c99 -Wall -Werror -o "$WORK/layout" "$WORK/layout.c" && "$WORK/layout"
}

# abi-compliance-checker's dump of a header and the library.
acc_dump() {
    local header="$1" out="$2"
    printf '<version>%s</version>\n<headers>%s</headers>\n<libs>%s</libs>\n' \
        "$(major "$header")" "$(realpath "$header")" "$(realpath "$LIB")" >"$WORK/desc.xml"
    # It writes logs/ into the working directory: run it in the scratch one.
    (cd "$WORK" && abi-compliance-checker -l tactile -dump "$WORK/desc.xml" -dump-path "$out") >"$WORK/acc-dump.log" 2>&1 \
        || { cat "$WORK/acc-dump.log" >&2; return 1; }
}

major() {
    sed -n 's/^#define TACTILE_VERSION_MAJOR \([0-9]*\).*/\1/p' "$1"
}

check() {
    local header="$1" ok=0
    local foreign
    foreign="$(symbols | grep -v '^tactile_' || true)"
    if [[ -n "$foreign" ]]; then
        echo "check-abi: symbols outside the tactile_ prefix are exported:" >&2
        echo "$foreign" >&2
        ok=1
    fi
    layout "$header" >"$WORK/layout.txt" || { echo "check-abi: the header's layout program failed" >&2; return 1; }
    symbols >"$WORK/symbols.txt"
    if [[ "$(major "$header")" != "$(sed -n 's/^major //p' "$BASE/version.txt")" ]]; then
        echo "check-abi: major version changed: the baseline is not enforced (write a new one)"
        return $ok
    fi
    diff -u "$BASE/symbols.txt" "$WORK/symbols.txt" >&2 || { echo "check-abi: exported symbols differ from the baseline" >&2; ok=1; }
    diff -u "$BASE/layout.txt" "$WORK/layout.txt" >&2 || { echo "check-abi: layouts differ from the baseline" >&2; ok=1; }
    xz -dc "$BASE/tactile.abi.dump.xz" >"$WORK/old.dump"
    acc_dump "$header" "$WORK/new.dump" || return 1
    if ! (cd "$WORK" && abi-compliance-checker -l tactile -old "$WORK/old.dump" -new "$WORK/new.dump" \
        -report-path "$WORK/report.html") >"$WORK/acc.log" 2>&1; then
        grep -E "compatibility|problems" "$WORK/acc.log" >&2
        echo "check-abi: abi-compliance-checker finds the ABI incompatible with the baseline" >&2
        ok=1
    fi
    return $ok
}

case "$MODE" in
write)
    mkdir -p "$BASE"
    symbols >"$BASE/symbols.txt"
    layout "$HEADER" >"$BASE/layout.txt"
    echo "major $(major "$HEADER")" >"$BASE/version.txt"
    acc_dump "$HEADER" "$WORK/new.dump"
    xz -9 -c "$WORK/new.dump" >"$BASE/tactile.abi.dump.xz"
    echo "check-abi: wrote the baseline in $BASE"
    ;;
check)
    check "$HEADER" && echo "check-abi: ABI matches the baseline ($(wc -l <"$BASE/symbols.txt") symbols)"
    ;;
self-test)
    # A field's type widened in a copy of the header: the check must fail.
    cp "$HEADER" "$WORK/tactile.h"
    sed -i '0,/uint32_t mode;/s//uint64_t mode;/' "$WORK/tactile.h"
    cmp -s "$HEADER" "$WORK/tactile.h" && { echo "check-abi: self-test could not break the header" >&2; exit 1; }
    # The struct whose field was widened: the first typedef after it.
    struct="$(awk '/uint64_t mode;/ {hit=1} hit && /^} tactile_/ {sub(/^} /, ""); sub(/;.*/, ""); print; exit}' "$WORK/tactile.h")"
    [[ -n "$struct" ]] || { echo "check-abi: self-test could not name the broken struct" >&2; exit 1; }
    if check "$WORK/tactile.h" >"$WORK/self-test.log" 2>&1; then
        echo "check-abi: self-test FAILED: a broken header passed" >&2
        exit 1
    fi
    # It must fail for that reason and no other: the layouts differ in that
    # struct, abi-compliance-checker calls the ABI incompatible, and nothing
    # else (symbols, the layout program, the version) is reported.
    why=()
    grep -q '^check-abi: layouts differ from the baseline$' "$WORK/self-test.log" \
        || why+=("no layout difference reported")
    grep -Eq "^[-+]$struct( size |\\.)" "$WORK/self-test.log" \
        || why+=("the layout diff does not show $struct")
    grep -q '^check-abi: abi-compliance-checker finds the ABI incompatible with the baseline$' "$WORK/self-test.log" \
        || why+=("abi-compliance-checker's verdict is not 'incompatible'")
    if grep -E "^check-abi: (symbols outside|exported symbols differ|the header's layout program failed|major version changed)" "$WORK/self-test.log" >/dev/null; then
        why+=("it also failed for another reason")
    fi
    if ((${#why[@]})); then
        echo "check-abi: self-test FAILED: the broken header failed, but not as expected:" >&2
        printf '  - %s\n' "${why[@]}" >&2
        sed 's/^/  | /' "$WORK/self-test.log" >&2
        exit 1
    fi
    echo "check-abi: self-test ok (a widened field of $struct is caught by the layout check and abi-compliance-checker)"
    ;;
esac
