//! D* Lite's open list: a bucket queue over `k1` with an exact heap inside the current bucket.
//!
//! Profiling the 1000 × 1000 first plan with one `std::collections::BinaryHeap` showed the
//! heap at about 40 % of the instructions. Within one search the keys D* Lite pops are
//! non-decreasing (LPA*'s monotonicity, for a consistent heuristic), and a relaxation raises a
//! key by at most a few edge costs, so entries are binned by `k1` into buckets of one minimal
//! edge cost: pushes into later buckets are O(1), and only the current bucket (~400 entries
//! on the 1000 × 1000 benchmark) is heap-ordered. Bucketing is a monotone function of `k1`, so the pop order is
//! exactly the key order. Keys below the current bucket (cost decreases between searches,
//! rounding) go to a fallback heap that is always served first; [`OpenList::rebase`] re-bins
//! everything when a new search starts below where the last one stopped.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A priority `(k1, k2)`, packed as `k1_bits · 2^64 + k2_bits` where both are bit patterns of
/// non-negative, non-NaN `f64`s: their unsigned order is their numeric order (`+inf`
/// included), so one `u128` comparison is the lexicographic key comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Key(pub(crate) u128);

impl Key {
    #[inline(always)]
    pub(crate) fn new(k1: f64, k2: f64) -> Self {
        debug_assert!(
            k1 >= 0.0 && k2 >= 0.0,
            "key ({k1}, {k2}) is negative or NaN"
        );
        Self(((k1.to_bits() as u128) << 64) | k2.to_bits() as u128)
    }
}

/// An open-list entry: a key and the cell it belongs to, with the cell's version at push time
/// (the planner drops entries whose version is no longer current: lazy deletion).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry {
    /// The key split in two words so that an entry is 24 bytes (a `u128` would align it to 32).
    k1: u64,
    k2: u64,
    pub(crate) idx: u32,
    pub(crate) version: u32,
}

impl Entry {
    #[inline(always)]
    pub(crate) fn new(key: Key, idx: usize, version: u32) -> Self {
        Self {
            k1: (key.0 >> 64) as u64,
            k2: key.0 as u64,
            idx: idx as u32,
            version,
        }
    }

    #[inline(always)]
    fn k1(&self) -> f64 {
        f64::from_bits(self.k1)
    }

    #[inline(always)]
    pub(crate) fn key(&self) -> Key {
        Key(((self.k1 as u128) << 64) | self.k2 as u128)
    }
}

/// Buckets in the window; keys beyond it wait unsorted in `far` until the window moves.
const WINDOW: usize = 1 << 12;

/// [`Entry`] ordered (and compared) by key only, reversed so that `BinaryHeap` (a max-heap)
/// pops the smallest key.
#[derive(Debug, Clone, Copy)]
struct MinFirst(Entry);

impl PartialEq for MinFirst {
    fn eq(&self, other: &Self) -> bool {
        self.0.key() == other.0.key()
    }
}

impl Eq for MinFirst {}

impl Ord for MinFirst {
    #[inline(always)]
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.key().cmp(&self.0.key())
    }
}

impl PartialOrd for MinFirst {
    #[inline(always)]
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The open list (see the module docs). Ties pop in no particular order.
#[derive(Debug, Clone)]
pub(crate) struct OpenList {
    /// The narrowest bucket: the smallest possible edge cost.
    min_width: f64,
    /// `1 / bucket width`.
    inv_width: f64,
    /// `k1` at the start of bucket 0.
    base: f64,
    /// The bucket being served; its entries live in `current`.
    at: usize,
    current: BinaryHeap<MinFirst>,
    /// Buckets `at + 1 .. WINDOW`, unsorted (lower indices are empty); stored as `MinFirst`
    /// so that a bucket becomes the current heap in place.
    buckets: Vec<Vec<MinFirst>>,
    /// Keys at or beyond bucket `WINDOW`, unsorted.
    far: Vec<MinFirst>,
    /// Keys below bucket `at`, served before everything else.
    below: BinaryHeap<MinFirst>,
    len: usize,
}

impl OpenList {
    /// An empty list binning `k1` in buckets of at least `min_width` (> 0; the smallest edge
    /// cost, so that one relaxation moves a key by about a bucket or more).
    pub(crate) fn new(min_width: f64) -> Self {
        debug_assert!(min_width > 0.0 && min_width.is_finite());
        Self {
            min_width,
            inv_width: 1.0 / min_width,
            base: 0.0,
            at: 0,
            current: BinaryHeap::new(),
            buckets: vec![Vec::new(); WINDOW],
            far: Vec::new(),
            below: BinaryHeap::new(),
            len: 0,
        }
    }

    /// Entries held, stale ones included.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Files `e` by the bucket of its `k1`. The bucket is a monotone non-decreasing function
    /// of `k1` (float subtraction, multiplication and the saturating cast all are), which is
    /// what keeps the pop order exact.
    #[inline]
    pub(crate) fn push(&mut self, e: Entry) {
        self.len += 1;
        let t = (e.k1() - self.base) * self.inv_width;
        let b = t as usize; // saturating; negative t gives 0, caught by the first test
        if t < 0.0 || b < self.at {
            self.below.push(MinFirst(e));
        } else if b == self.at {
            self.current.push(MinFirst(e));
        } else if b < WINDOW {
            self.buckets[b].push(MinFirst(e));
        } else {
            self.far.push(MinFirst(e));
        }
    }

    /// Removes and returns an entry with the smallest key.
    #[inline]
    pub(crate) fn pop(&mut self) -> Option<Entry> {
        if let Some(MinFirst(e)) = self.below.pop() {
            self.len -= 1;
            return Some(e);
        }
        loop {
            if let Some(MinFirst(e)) = self.current.pop() {
                self.len -= 1;
                return Some(e);
            }
            if self.len == 0 {
                return None;
            }
            self.advance();
        }
    }

    /// Moves `current` to the next non-empty bucket, or the window to the far keys.
    #[cold]
    fn advance(&mut self) {
        let mut b = self.at + 1;
        while b < WINDOW && self.buckets[b].is_empty() {
            b += 1;
        }
        if b < WINDOW {
            self.at = b;
            let bucket = std::mem::take(&mut self.buckets[b]);
            let spent = std::mem::replace(&mut self.current, BinaryHeap::from(bucket));
            // Hand the spent (empty) heap's allocation to the bucket just emptied.
            self.buckets[b] = spent.into_vec();
        } else {
            let far = std::mem::take(&mut self.far);
            self.rebin(far);
        }
    }

    /// Re-bins `entries` (everything held) into a window starting at their smallest `k1`,
    /// with buckets wide enough that they all fit in its first half: a window is never
    /// exhausted faster than the keys double their spread, so re-binning stays amortised
    /// O(1) per entry even for a tiny `min_width`.
    fn rebin(&mut self, mut entries: Vec<MinFirst>) {
        let (lo, hi) = entries.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), m| {
            (lo.min(m.0.k1()), hi.max(m.0.k1()))
        });
        self.base = if lo.is_finite() { lo } else { 0.0 };
        let spread = (hi - self.base).max(0.0);
        let width = self.min_width.max(spread * 2.0 / WINDOW as f64);
        self.inv_width = if width.is_finite() { 1.0 / width } else { 0.0 };
        self.at = 0;
        self.len = 0;
        for m in entries.drain(..) {
            self.push(m.0);
        }
        if self.far.is_empty() {
            self.far = entries; // keep the allocation
        }
    }

    /// Re-bins everything when entries wait below the current bucket, so that a new search
    /// (which starts lower than the last one stopped after cost decreases) is served from the
    /// buckets again. O(len + WINDOW); a no-op otherwise.
    pub(crate) fn rebase(&mut self) {
        if self.below.is_empty() {
            return;
        }
        let mut all = std::mem::take(&mut self.far);
        all.extend(self.below.drain());
        all.extend(self.current.drain());
        for b in self.at + 1..WINDOW {
            all.append(&mut self.buckets[b]);
        }
        self.rebin(all);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random interleavings of pushes (mostly above the last pop, some below, some far beyond
    /// the window, many ties) and pops, with rebases, against a sorted reference.
    #[test]
    fn planner_open_list_pops_in_key_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for round in 0..200 {
            let mut q = OpenList::new([0.2, 1.0, 0.05, 1e-12][round % 4]);
            let mut reference: Vec<(u128, u32)> = Vec::new();
            let mut floor = 0.0f64;
            let mut serial = 0u32;
            for _ in 0..rng.random_range(1..400) {
                match rng.random_range(0..10) {
                    0..6 => {
                        let k1 = if rng.random_bool(0.15) {
                            (floor - rng.random_range(0.0..5.0)).max(0.0)
                        } else if rng.random_bool(0.3) {
                            floor
                        } else if rng.random_bool(0.05) {
                            floor + rng.random_range(0.0..1e6)
                        } else {
                            floor + rng.random_range(0.0..50.0)
                        };
                        let k2 = [0.0, 1.0, k1][rng.random_range(0..3)];
                        let key = Key::new(k1, k2);
                        q.push(Entry::new(key, serial as usize, 0));
                        reference.push((key.0, serial));
                        serial += 1;
                    }
                    6..9 => {
                        reference.sort();
                        let got = q.pop();
                        match reference.first().copied() {
                            None => assert_eq!(got, None),
                            Some((k, _)) => {
                                let got = got.expect("non-empty");
                                assert_eq!(got.key().0, k, "round {round}");
                                let at = reference
                                    .iter()
                                    .position(|&(rk, id)| rk == k && id == got.idx)
                                    .expect("popped entry was pushed");
                                reference.remove(at);
                                floor = f64::from_bits((k >> 64) as u64);
                            }
                        }
                    }
                    _ => q.rebase(),
                }
                assert_eq!(q.len(), reference.len());
            }
        }
    }
}
