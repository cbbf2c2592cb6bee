#!/usr/bin/env bash
# Miri over fitam-core's unsafe code: the in-place and boxed constructors of the Kalman grid
# (MaybeUninit), the fused map filled in place, the SSE2/AVX2 filter kernels (raw pointers,
# unaligned and masked loads and stores) and the painted frame rows with the AVX2 crossings.
# The tests take smaller inputs under Miri (cfg!(miri)); about a minute once built.
#
# Miri runs no inline assembly, so CPUID (AVX2 detection) and libm's `sqrtss` cannot run: AVX2 is
# enabled at compile time (has_avx2 is then true without CPUID, and the SSE2 kernel is still
# compared on its own), and libm uses its soft floats (sqrt is correctly rounded either way).
set -euo pipefail
cd "$(dirname "$0")/.."
rustup +nightly component add miri rust-src >/dev/null 2>&1 || true
# Its own target directory: the flags below would otherwise rebuild the ordinary one.
export CARGO_TARGET_DIR="${FITAM_MIRI_TARGET_DIR:-${CARGO_TARGET_DIR:-target}/miri-core}"
RUSTFLAGS="-C target-feature=+avx2" cargo +nightly miri test -p fitam-core --lib \
  --features libm/force-soft-floats -- \
  init_in_place_matches_new new_boxed_matches_new reset_matches_new fused_map_from_grid \
  simd_kernels_equal_scalar fuse_frame_equals_per_swath_updates
