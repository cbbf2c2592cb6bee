//! Large per-cell buffers backed by transparent huge pages where the kernel offers them.
//!
//! A 5 km world has 25 M cells: the planner's search state alone is 600 MB, touched at random
//! by the search. With 4 KiB pages, faulting it in and the TLB misses of the search were about
//! a tenth of a paper-scale trial's time; 2 MiB pages remove most of both. On Linux with
//! `transparent_hugepage` set to `madvise` (the common default) only advised memory gets them,
//! so these constructors advise their allocation before its first touch. Elsewhere, when the
//! kernel refuses, or with `FITAM_HUGE_PAGES=0` in the environment (to compare, or where huge
//! pages are unwanted), they are plain `Vec`s: the contents never differ.

/// Below this, a buffer is not worth advising (a few huge pages at most).
const MIN_ADVISED_BYTES: usize = 8 << 20;

/// Asks the kernel to back the whole 2 MiB pages inside `v`'s allocation with huge pages.
/// Call it before the memory is first written.
fn advise_huge<T>(v: &mut Vec<T>) {
    #[cfg(all(target_os = "linux", not(miri)))]
    {
        const HUGE: usize = 2 << 20;
        let bytes = v.capacity().saturating_mul(size_of::<T>());
        static ENABLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        let enabled = || std::env::var_os("FITAM_HUGE_PAGES").is_none_or(|v| v != "0");
        if bytes < MIN_ADVISED_BYTES || !*ENABLED.get_or_init(enabled) {
            return;
        }
        let start = v.as_mut_ptr() as usize;
        let (lo, hi) = (start.next_multiple_of(HUGE), (start + bytes) / HUGE * HUGE);
        if hi > lo {
            // SAFETY: [lo, hi) lies inside the Vec's allocation; MADV_HUGEPAGE changes only how
            // the kernel backs those pages, never their contents or the mapping's validity. A
            // failure (old kernel, THP off) leaves normal pages, so its result is ignored.
            unsafe {
                libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(all(target_os = "linux", not(miri))))]
    let _ = (v, MIN_ADVISED_BYTES);
}

/// `vec![value; n]`, huge-page backed.
pub(crate) fn filled<T: Clone>(n: usize, value: T) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise_huge(&mut v);
    v.resize(n, value);
    v
}

/// `iter.collect()` for an iterator of exactly `n` items, huge-page backed.
pub(crate) fn collected<T>(n: usize, iter: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise_huge(&mut v);
    v.extend(iter);
    v
}

/// `src.to_vec()`, huge-page backed.
pub(crate) fn copied<T: Copy>(src: &[T]) -> Vec<T> {
    let mut v = Vec::with_capacity(src.len());
    advise_huge(&mut v);
    v.extend_from_slice(src);
    v
}

/// Asks the cache for the line at `p` (a hint: any address will do, a prefetch never faults
/// and changes no result; a no-op where the target has no prefetch instruction).
#[inline(always)]
pub(crate) fn prefetch<T>(p: *const T) {
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    // SAFETY: PREFETCHT0 reads nothing architecturally and cannot fault, whatever the address.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>(p.cast());
    }
    #[cfg(not(all(target_arch = "x86_64", not(miri))))]
    let _ = p;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_page_buffers_hold_what_plain_vecs_hold() {
        // Above and below the advised size, and an odd element size.
        for n in [0, 3, (MIN_ADVISED_BYTES / 4) + 12_345] {
            assert_eq!(filled(n, 1.5f32), vec![1.5f32; n]);
            let odd: Vec<[u8; 3]> = (0..n).map(|i| [i as u8, (i >> 8) as u8, 7]).collect();
            assert_eq!(collected(n, odd.iter().copied()), odd);
            assert_eq!(copied(&odd), odd);
        }
    }
}
