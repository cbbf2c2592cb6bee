//! The AVX2 crossings of a [`HalfSweep`]'s rays with a row.

use super::frame_rows::ROW_SLICES;
use super::swath::Span;
use super::sweep::{HalfSweep, SWEEP_LANES};

/// [`FrameRows::sweep_ends`](super::FrameRows::sweep_ends) eight rays at a time.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) fn sweep_ends_avx2(
    sweep: &HalfSweep,
    dy: i32,
    (x0, x1): Span,
    ends: &mut [i32; SWEEP_LANES],
) -> bool {
    use core::arch::x86_64::*;
    let n = sweep.n.min(ROW_SLICES + 1);
    let mut doubts = 0;
    // SAFETY (every load and store): k + 8 ≤ SWEEP_LANES, the arrays' length.
    unsafe {
        let west = _mm256_set1_ps((x0 - 2) as f32);
        let east = _mm256_set1_ps((x1 + 2) as f32);
        let dyf = _mm256_set1_ps(dy as f32);
        let (lo, hi) = (_mm256_set1_epi32(x0), _mm256_set1_epi32(x1 + 1));
        let (one_f, one_i) = (_mm256_set1_ps(1.0), _mm256_set1_epi32(1));
        let doubt = _mm256_set1_epi32(i32::MIN);
        let mut k = 0;
        while k < n {
            let t = _mm256_mul_ps(_mm256_loadu_ps(sweep.cot.as_ptr().add(k)), dyf);
            let slack = _mm256_loadu_ps(sweep.slack.as_ptr().add(k));
            let floor = _mm256_floor_ps(t);
            let frac = _mm256_sub_ps(t, floor);
            let clear = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(frac, slack),
                _mm256_cmp_ps::<_CMP_LT_OQ>(frac, _mm256_sub_ps(one_f, slack)),
            );
            // Lanes far outside the hull convert to garbage, which the blends below replace.
            let e = _mm256_add_epi32(_mm256_cvttps_epi32(floor), one_i);
            let e = _mm256_min_epi32(_mm256_max_epi32(e, lo), hi);
            let e = _mm256_blendv_epi8(doubt, e, _mm256_castps_si256(clear));
            let e = _mm256_blendv_epi8(
                e,
                lo,
                _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(t, west)),
            );
            let e = _mm256_blendv_epi8(
                e,
                hi,
                _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(t, east)),
            );
            _mm256_storeu_si256(ends.as_mut_ptr().add(k) as *mut __m256i, e);
            // Lanes still in doubt, among the rays (lanes past n are padding).
            let marked = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(e, doubt)));
            doubts |= marked & ((1 << (n - k).min(8)) - 1);
            k += 8;
        }
    }
    doubts != 0
}
