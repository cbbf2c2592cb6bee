//! The per-cell filter over one contiguous run of a grid row: one measurement for the run
//! ([`kalman_update`]) or one per cell ([`kalman_update_zr`], SIMD where the CPU has it).

use super::FROZEN;
#[cfg(target_arch = "x86_64")]
use super::simd;

/// The per-cell filter over one contiguous run of slots, branch-free. Returns the number of
/// frozen cells left alone.
#[inline]
pub(super) fn kalman_update(
    mean: &mut [f32],
    variance: &mut [f32],
    stamp: &mut [u32],
    z: f32,
    r: f32,
    q: f32,
    step: u32,
) -> usize {
    let n = mean.len().min(variance.len()).min(stamp.len());
    let (mean, variance, stamp) = (&mut mean[..n], &mut variance[..n], &mut stamp[..n]);
    let mut frozen = 0;
    for i in 0..n {
        let (x, v, t) = (mean[i], variance[i], stamp[i]);
        let is_frozen = t == FROZEN;
        // Elapsed steps; the i32 conversion is one instruction and exact below 2³¹ (STEP_LIMIT).
        let p = v + q * (step.wrapping_sub(t) as i32) as f32;
        let s = p + r;
        let k = if s > 0.0 { p / s } else { 0.0 };
        // P' = KR = PR/(P + R): (1 − K)P, the textbook form, cancels when R ≪ P (K ≈ 1) and
        // loses up to 8 % of the variance in f32 at R = 10⁻⁶ P; KR is exact to two roundings.
        // Unfrozen means are always finite (the initial mean and every z are), so the
        // reference's "+inf stays +inf" only concerns frozen cells, which keep everything.
        mean[i] = if is_frozen { x } else { x + k * (z - x) };
        variance[i] = if is_frozen { v } else { k * r };
        stamp[i] = if is_frozen { t } else { step };
        frozen += is_frozen as usize;
    }
    frozen
}

/// [`kalman_update`] on cells `range` of one grid row, with a measurement per cell (`z[i]`,
/// `r[i]` for cell `range.start + i`). On x86-64 eight cells go at a time in AVX2 when the CPU
/// has it, else four in SSE2 (part of the baseline), with the same IEEE operations as the scalar
/// loop (no fused multiply-add), hence bit-identical results whichever runs. Frozen lanes are
/// kept by bitwise selects, never by arithmetic, so a frozen +inf mean survives. A last partial
/// group runs as a full one when the row and the measurement slices extend far enough, its extra
/// lanes masked like frozen ones (their bits are stored back unchanged); where they do not (the
/// end of a grid row, where the window wraps), AVX2 loads and stores it masked and SSE2 leaves it
/// to the scalar loop. Returns the number of frozen cells in `range`.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) fn kalman_update_zr(
    mean: &mut [f32],
    variance: &mut [f32],
    stamp: &mut [u32],
    range: core::ops::Range<usize>,
    z: &[f32],
    r: &[f32],
    q: f32,
    step: u32,
) -> usize {
    kalman_update_zr_with(Kernel::Auto, mean, variance, stamp, range, z, r, q, step)
}

/// Which loop [`kalman_update_zr`] runs (tests compare them all).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
pub(super) enum Kernel {
    /// The widest the CPU has.
    Auto,
    Scalar,
    Sse2,
    Avx2,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn kalman_update_zr_with(
    kernel: Kernel,
    mean: &mut [f32],
    variance: &mut [f32],
    stamp: &mut [u32],
    range: core::ops::Range<usize>,
    z: &[f32],
    r: &[f32],
    q: f32,
    step: u32,
) -> usize {
    let row = mean.len().min(variance.len()).min(stamp.len());
    let end = range.end.min(row);
    let start = range.start.min(end);
    let n = (end - start).min(z.len()).min(r.len());
    let end = start + n;
    #[cfg(not(target_arch = "x86_64"))]
    let (done, mut frozen) = {
        let _ = kernel;
        (0, 0)
    };
    #[cfg(target_arch = "x86_64")]
    let (done, mut frozen) = {
        let cells = simd::Cells::new(mean, variance, stamp, start, n, (z, r), (q, step));
        // SAFETY: Cells::new keeps its contract; AVX2 runs only where detected.
        unsafe {
            match kernel {
                Kernel::Scalar => (0, 0),
                Kernel::Sse2 => simd::update_sse2(&cells),
                Kernel::Auto | Kernel::Avx2 if simd::has_avx2() => simd::update_avx2(&cells),
                Kernel::Auto | Kernel::Avx2 => simd::update_sse2(&cells),
            }
        }
    };
    let (mean, variance, stamp) = (
        &mut mean[start..end],
        &mut variance[start..end],
        &mut stamp[start..end],
    );
    for i in done.min(n)..n {
        let (x, v, t) = (mean[i], variance[i], stamp[i]);
        let is_frozen = t == FROZEN;
        let p = v + q * (step.wrapping_sub(t) as i32) as f32;
        let s = p + r[i];
        let k = if s > 0.0 { p / s } else { 0.0 };
        mean[i] = if is_frozen { x } else { x + k * (z[i] - x) };
        variance[i] = if is_frozen { v } else { k * r[i] };
        stamp[i] = if is_frozen { t } else { step };
        frozen += is_frozen as usize;
    }
    frozen
}
