//! The SIMD kernels of [`kalman_update_zr`](super::update::kalman_update_zr), and AVX2 detection.

use super::FROZEN;
use core::arch::x86_64::*;
use core::sync::atomic::{AtomicU8, Ordering};

/// A stretch of a grid row with a measurement per cell: the filter runs on cells `0..n`;
/// all five pointers are valid for reads (the row ones for writes) over `n + room` cells.
pub(super) struct Cells {
    pub mean: *mut f32,
    pub variance: *mut f32,
    pub stamp: *mut u32,
    pub z: *const f32,
    pub r: *const f32,
    pub n: usize,
    pub room: usize,
    pub q: f32,
    pub step: u32,
}

impl Cells {
    /// Cells `start .. start + n` of one grid row (clamped to the row and to the
    /// measurements `z`, `r`), with `room` as far as the row and the measurements reach.
    #[inline(always)]
    pub(super) fn new(
        mean: &mut [f32],
        variance: &mut [f32],
        stamp: &mut [u32],
        start: usize,
        n: usize,
        (z, r): (&[f32], &[f32]),
        (q, step): (f32, u32),
    ) -> Self {
        let row = mean.len().min(variance.len()).min(stamp.len());
        let start = start.min(row);
        let n = n.min(row - start).min(z.len()).min(r.len());
        Self {
            // SAFETY: start ≤ row, so the offsets stay inside (or one past) the slices.
            mean: unsafe { mean.as_mut_ptr().add(start) },
            variance: unsafe { variance.as_mut_ptr().add(start) },
            stamp: unsafe { stamp.as_mut_ptr().add(start) },
            z: z.as_ptr(),
            r: r.as_ptr(),
            n,
            // Cells past n that may be loaded (and stored back unchanged).
            room: (row - start - n).min(z.len() - n).min(r.len() - n),
            q,
            step,
        }
    }
}

/// Whether the CPU and OS support AVX2 (detected once; no std, so by CPUID directly).
pub(super) fn has_avx2() -> bool {
    if cfg!(target_feature = "avx2") {
        return true;
    }
    // 0: not yet detected, 1: no, 2: yes.
    static DETECTED: AtomicU8 = AtomicU8::new(0);
    match DETECTED.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let yes = detect_avx2();
            DETECTED.store(1 + yes as u8, Ordering::Relaxed);
            yes
        }
    }
}

fn detect_avx2() -> bool {
    // CPUID is part of x86-64 (the unsafe is for toolchains where it was an unsafe fn).
    #[allow(unused_unsafe)]
    let (max_leaf, leaf1) = unsafe { (__cpuid(0).eax, __cpuid(1)) };
    // AVX, and OSXSAVE: the OS saves the YMM registers if XCR0 has bits 1 and 2.
    if max_leaf < 7 || leaf1.ecx & (1 << 27) == 0 || leaf1.ecx & (1 << 28) == 0 {
        return false;
    }
    // SAFETY: OSXSAVE is set, so XGETBV is enabled.
    if unsafe { xcr0() } & 0b110 != 0b110 {
        return false;
    }
    #[allow(unused_unsafe)]
    let leaf7 = unsafe { __cpuid_count(7, 0) };
    leaf7.ebx & (1 << 5) != 0
}

#[target_feature(enable = "xsave")]
unsafe fn xcr0() -> u64 {
    // SAFETY: the caller checked OSXSAVE.
    unsafe { _xgetbv(0) }
}

/// Four cells at a time; returns (cells done, frozen among them).
///
/// # Safety
/// `c` keeps the [`Cells`] contract.
pub(super) unsafe fn update_sse2(c: &Cells) -> (usize, usize) {
    // SAFETY: SSE2 is part of the x86-64 baseline. Group i covers cells i .. i + 4 and runs
    // only when i + 4 ≤ n + room (Cells' contract). Loads and stores are unaligned.
    unsafe {
        let frozen_stamp = _mm_set1_epi32(FROZEN as i32);
        let stepv = _mm_set1_epi32(c.step as i32);
        let qv = _mm_set1_ps(c.q);
        let zero = _mm_setzero_ps();
        let lane = _mm_set_epi32(3, 2, 1, 0);
        // Frozen lanes counted per lane (each mask lane is −1 when counted).
        let mut count = _mm_setzero_si128();
        // One group at i; lanes in `outside` are kept as they are and not counted.
        let mut group = |i: usize, outside: __m128i| {
            let x = _mm_loadu_ps(c.mean.add(i));
            let v = _mm_loadu_ps(c.variance.add(i));
            let t = _mm_loadu_si128(c.stamp.add(i) as *const __m128i);
            let z = _mm_loadu_ps(c.z.add(i));
            let r = _mm_loadu_ps(c.r.add(i));
            let fm = _mm_cmpeq_epi32(t, frozen_stamp);
            let keepi = _mm_or_si128(fm, outside);
            let keep = _mm_castsi128_ps(keepi);
            let p = _mm_add_ps(v, _mm_mul_ps(qv, _mm_cvtepi32_ps(_mm_sub_epi32(stepv, t))));
            let s = _mm_add_ps(p, r);
            let k = _mm_and_ps(_mm_div_ps(p, s), _mm_cmpgt_ps(s, zero));
            let xn = _mm_add_ps(x, _mm_mul_ps(k, _mm_sub_ps(z, x)));
            let vn = _mm_mul_ps(k, r);
            let xo = _mm_or_ps(_mm_and_ps(keep, x), _mm_andnot_ps(keep, xn));
            let vo = _mm_or_ps(_mm_and_ps(keep, v), _mm_andnot_ps(keep, vn));
            let to = _mm_or_si128(_mm_and_si128(keepi, t), _mm_andnot_si128(keepi, stepv));
            _mm_storeu_ps(c.mean.add(i), xo);
            _mm_storeu_ps(c.variance.add(i), vo);
            _mm_storeu_si128(c.stamp.add(i) as *mut __m128i, to);
            count = _mm_sub_epi32(count, _mm_andnot_si128(outside, fm));
        };
        let mut done = 0;
        while done + 4 <= c.n {
            group(done, _mm_setzero_si128());
            done += 4;
        }
        if done < c.n && c.n + c.room >= done + 4 {
            // Lanes at or past n are outside the range.
            group(
                done,
                _mm_cmpgt_epi32(lane, _mm_set1_epi32((c.n - done) as i32 - 1)),
            );
            done = c.n;
        }
        let mut lanes = [0u32; 4];
        _mm_storeu_si128(lanes.as_mut_ptr() as *mut __m128i, count);
        (done, lanes.iter().sum::<u32>() as usize)
    }
}

/// Eight cells at a time, all of them (a last partial group without room is masked);
/// returns (cells done, frozen among them).
///
/// # Safety
/// `c` keeps the [`Cells`] contract and the CPU has AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn update_avx2(c: &Cells) -> (usize, usize) {
    // SAFETY: group i covers cells i .. i + 8 and runs only when i + 8 ≤ n + room (Cells'
    // contract), but for the masked last group, which touches only cells below n. Loads and
    // stores are unaligned.
    unsafe {
        let frozen_stamp = _mm256_set1_epi32(FROZEN as i32);
        let stepv = _mm256_set1_epi32(c.step as i32);
        let qv = _mm256_set1_ps(c.q);
        let zero = _mm256_setzero_ps();
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut count = _mm256_setzero_si256();
        // The filter on eight cells: the new mean and variance.
        let filter = |x: __m256, v: __m256, t: __m256i, z: __m256, r: __m256| {
            let p = _mm256_add_ps(
                v,
                _mm256_mul_ps(qv, _mm256_cvtepi32_ps(_mm256_sub_epi32(stepv, t))),
            );
            let s = _mm256_add_ps(p, r);
            let k = _mm256_and_ps(_mm256_div_ps(p, s), _mm256_cmp_ps::<_CMP_GT_OQ>(s, zero));
            let xn = _mm256_add_ps(x, _mm256_mul_ps(k, _mm256_sub_ps(z, x)));
            (xn, _mm256_mul_ps(k, r))
        };
        let mut group = |i: usize, outside: __m256i| {
            let x = _mm256_loadu_ps(c.mean.add(i));
            let v = _mm256_loadu_ps(c.variance.add(i));
            let t = _mm256_loadu_si256(c.stamp.add(i) as *const __m256i);
            let z = _mm256_loadu_ps(c.z.add(i));
            let r = _mm256_loadu_ps(c.r.add(i));
            let fm = _mm256_cmpeq_epi32(t, frozen_stamp);
            let keepi = _mm256_or_si256(fm, outside);
            let keep = _mm256_castsi256_ps(keepi);
            let (xn, vn) = filter(x, v, t, z, r);
            if _mm256_testz_si256(keepi, keepi) != 0 {
                // No lane to keep (nearly every group of the far field): plain stores.
                _mm256_storeu_ps(c.mean.add(i), xn);
                _mm256_storeu_ps(c.variance.add(i), vn);
                _mm256_storeu_si256(c.stamp.add(i) as *mut __m256i, stepv);
            } else {
                // Mask lanes are all ones or all zeros, so the blends are bitwise selects.
                _mm256_storeu_ps(c.mean.add(i), _mm256_blendv_ps(xn, x, keep));
                _mm256_storeu_ps(c.variance.add(i), _mm256_blendv_ps(vn, v, keep));
                _mm256_storeu_si256(
                    c.stamp.add(i) as *mut __m256i,
                    _mm256_blendv_epi8(stepv, t, keepi),
                );
                count = _mm256_sub_epi32(count, _mm256_andnot_si256(outside, fm));
            }
        };
        let mut done = 0;
        while done + 8 <= c.n {
            group(done, _mm256_setzero_si256());
            done += 8;
        }
        if done < c.n && c.n + c.room >= done + 8 {
            group(
                done,
                _mm256_cmpgt_epi32(lane, _mm256_set1_epi32((c.n - done) as i32 - 1)),
            );
            done = c.n;
        } else if done < c.n {
            // No room past the range (the end of a grid row, where the window wraps):
            // masked loads and stores, which touch only the lanes inside.
            let inside = _mm256_cmpgt_epi32(_mm256_set1_epi32((c.n - done) as i32), lane);
            let i = done;
            let x = _mm256_maskload_ps(c.mean.add(i), inside);
            let v = _mm256_maskload_ps(c.variance.add(i), inside);
            let t = _mm256_maskload_epi32(c.stamp.add(i) as *const i32, inside);
            let z = _mm256_maskload_ps(c.z.add(i), inside);
            let r = _mm256_maskload_ps(c.r.add(i), inside);
            let fm = _mm256_and_si256(_mm256_cmpeq_epi32(t, frozen_stamp), inside);
            let (xn, vn) = filter(x, v, t, z, r);
            // Stored: the lanes inside that are not frozen.
            let live = _mm256_andnot_si256(fm, inside);
            _mm256_maskstore_ps(c.mean.add(i), live, xn);
            _mm256_maskstore_ps(c.variance.add(i), live, vn);
            _mm256_maskstore_epi32(c.stamp.add(i) as *mut i32, live, stepv);
            count = _mm256_sub_epi32(count, fm);
            done = c.n;
        }
        let mut lanes = [0u32; 8];
        _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, count);
        (done, lanes.iter().sum::<u32>() as usize)
    }
}
