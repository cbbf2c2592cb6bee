#!/usr/bin/env bash
# Builds libfitam_bridge.a (no_std) and the C test against it with gcc, then runs the test.
set -euo pipefail
cd "$(dirname "$0")"
target=${CARGO_TARGET_DIR:-$PWD/target}
cargo build --release --quiet
lib="$target/release/libfitam_bridge.a"
out=$(mktemp -d)
gcc -std=c11 -Wall -Wextra -Werror -O2 -I ../include tests/decoder_test.c "$lib" -o "$out/decoder_test"
# The library is no_std: the linked program must import nothing but a few libc symbols.
imports=$(nm -D --undefined-only "$out/decoder_test" | awk '{print $2}' | sed 's/@.*//' | sort -u | tr '\n' ' ')
echo "libfitam_bridge.a $(du -h "$lib" | cut -f1); decoder_test $(du -h "$out/decoder_test" | cut -f1), imports: $imports"
if echo "$imports" | grep -q -E 'pthread|dl(open|sym)|_Unwind'; then
  echo "error: the static library pulled in std runtime symbols" >&2; exit 1
fi
"$out/decoder_test"
rm -rf "$out"
