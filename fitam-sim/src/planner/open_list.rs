//! D* Lite's open list: a bucket queue over `k1` with fine buckets, exact order inside the
//! bucket being served, and lazy deletion.
//!
//! Within one search the keys D* Lite pops are non-decreasing (LPA*'s monotonicity, for a
//! consistent heuristic), and a relaxation raises a key by at most a few edge costs. Entries
//! are therefore binned by `k1` into buckets of 1/16 of the smallest edge cost (about 30
//! entries each in a first plan on the 1000 × 1000 benchmarks, a few in a replan), kept as
//! singly linked lists in one slot arena (a push is O(1) and allocation-free once the arena
//! has grown; free slots are a stack of indices), with a bitmap of the non-empty buckets.
//! (Measured: finer buckets cost more bucket changes, coarser ones more sorting; buckets of
//! one edge cost with a binary heap inside, and contiguous chunks per bucket, were slower.) The bucket being served is taken out of its list, stripped of stale
//! entries, and sorted; the rare entries pushed into it while it is served are inserted in
//! order. Bucketing is a monotone function of `k1`, so the pop order is exactly the key order.
//!
//! Keys below the bucket being served (cost decreases between searches, rounding) are linked
//! into their own buckets and the cursor moves back to them at the next pop, so a new search
//! never re-bins the queue. Keys beyond the window wait unsorted in `far`, keys below its base
//! in `under`; either is re-binned into a fresh window when it is reached.
//!
//! Stale entries (an entry whose node was pushed again or left the queue since) are dropped
//! when their bucket is served; [`OpenList::compact`] drops the rest when they pile up beyond
//! the last search's frontier over many replans.

use std::cmp::Reverse;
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

/// An open-list entry: a key and the cell it belongs to, with the cell's queue tag at push
/// time (the entry is live while the cell's tag still equals it: lazy deletion).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry {
    /// The key split in two words so that an entry is 24 bytes (a `u128` would align it to 32).
    k1: u64,
    k2: u64,
    pub(crate) idx: u32,
    pub(crate) tag: u32,
}

impl Entry {
    #[inline(always)]
    pub(crate) fn new(key: Key, idx: usize, tag: u32) -> Self {
        Self {
            k1: (key.0 >> 64) as u64,
            k2: key.0 as u64,
            idx: idx as u32,
            tag,
        }
    }

    #[inline(always)]
    pub(crate) fn k1(&self) -> f64 {
        f64::from_bits(self.k1)
    }

    #[inline(always)]
    pub(crate) fn key(&self) -> Key {
        Key(((self.k1 as u128) << 64) | self.k2 as u128)
    }
}

/// End of a slot list.
const NIL: u32 = u32::MAX;
/// Buckets per smallest edge cost.
const FINE: f64 = 16.0;
/// Above this many entries the served bucket takes insertions in a heap instead of in order.
const SORTED_INSERT_MAX: usize = 64;

/// One arena slot: an entry and the next slot of its bucket.
#[derive(Debug, Clone, Copy)]
struct Slot {
    entry: Entry,
    next: u32,
}

/// The open list (see the module docs). Ties pop in no particular order.
#[derive(Debug)]
pub(crate) struct OpenList {
    /// The finest bucket width (the smallest edge cost / [`FINE`]).
    fine: f64,
    /// `1 / bucket width`.
    inv_width: f64,
    /// `k1` at the centre of bucket 0 (bucket `b` holds `t = (k1 − base) / width` rounding
    /// to `b`).
    base: f64,
    /// `heads.len() − 1` as a float: keys with `t` at or beyond it wait in `far`.
    last_bucket: f64,
    /// The bucket being served; its live entries are in `current` (sorted, smallest key last)
    /// and `spill`, never in its list.
    at: usize,
    current: Vec<Entry>,
    /// Insertions into a large served bucket (a min-heap by key).
    spill: BinaryHeap<Reverse<(Key, u32, u32)>>,
    /// Head slot of each bucket's list.
    heads: Vec<u32>,
    /// Bit `b` set when bucket `b`'s list is non-empty.
    occupied: Vec<u64>,
    /// The smallest non-empty bucket below `at` (`usize::MAX` when none).
    lowest: usize,
    slots: Vec<Slot>,
    /// Free slots.
    free: Vec<u32>,
    /// Keys at or beyond the last bucket, unsorted.
    far: Vec<Entry>,
    /// Keys below `base`, unsorted.
    under: Vec<Entry>,
}

impl Clone for OpenList {
    fn clone(&self) -> Self {
        let mut c = Self::new_empty();
        c.clone_from(self);
        c
    }

    /// Copies into `self`'s allocations (see [`DStarLite`](super::DStarLite)'s `clone_from`).
    fn clone_from(&mut self, source: &Self) {
        let Self {
            fine,
            inv_width,
            base,
            last_bucket,
            at,
            current,
            spill,
            heads,
            occupied,
            lowest,
            slots,
            free,
            far,
            under,
        } = source;
        (self.fine, self.inv_width, self.base) = (*fine, *inv_width, *base);
        (self.last_bucket, self.at, self.lowest) = (*last_bucket, *at, *lowest);
        self.current.clone_from(current);
        self.spill.clone_from(spill);
        self.heads.clone_from(heads);
        self.occupied.clone_from(occupied);
        self.slots.clone_from(slots);
        self.free.clone_from(free);
        self.far.clone_from(far);
        self.under.clone_from(under);
    }
}

impl OpenList {
    /// A list without buckets, to be overwritten by `clone_from`.
    fn new_empty() -> Self {
        Self {
            fine: 1.0,
            inv_width: 1.0,
            base: 0.0,
            at: 0,
            current: Vec::new(),
            spill: BinaryHeap::new(),
            heads: Vec::new(),
            last_bucket: 0.0,
            occupied: Vec::new(),
            lowest: usize::MAX,
            slots: Vec::new(),
            free: Vec::new(),
            far: Vec::new(),
            under: Vec::new(),
        }
    }

    /// An empty list with buckets of `min_edge / FINE` (`min_edge` > 0: the smallest edge cost,
    /// so that one relaxation moves a key by many buckets) and about `cells / 4` buckets.
    pub(crate) fn new(min_edge: f64, cells: usize) -> Self {
        debug_assert!(min_edge > 0.0 && min_edge.is_finite());
        let buckets = (cells / 4).next_power_of_two().clamp(1 << 10, 1 << 18);
        let fine = min_edge / FINE;
        Self {
            fine,
            inv_width: 1.0 / fine,
            base: 0.0,
            at: 0,
            current: Vec::new(),
            spill: BinaryHeap::new(),
            heads: vec![NIL; buckets],
            last_bucket: (buckets - 1) as f64,
            occupied: vec![0; buckets / 64],
            lowest: usize::MAX,
            slots: Vec::new(),
            free: Vec::new(),
            far: Vec::new(),
            under: Vec::new(),
        }
    }

    /// Makes this list what [`OpenList::new`] gives for `min_edge` and `cells`, keeping the
    /// allocations (a search on a 5 km world leaves hundreds of MB of entry slots behind).
    pub(crate) fn reset(&mut self, min_edge: f64, cells: usize) {
        let fresh = Self::new(min_edge, cells);
        (self.fine, self.inv_width, self.base) = (fresh.fine, fresh.inv_width, fresh.base);
        (self.last_bucket, self.at, self.lowest) = (fresh.last_bucket, fresh.at, fresh.lowest);
        self.current.clear();
        self.spill.clear();
        self.heads.clone_from(&fresh.heads);
        self.occupied.clone_from(&fresh.occupied);
        self.slots.clear();
        self.free.clear();
        self.far.clear();
        self.under.clear();
    }

    /// Entries held, stale ones included (counted, not tracked: no bookkeeping per push).
    pub(crate) fn len(&self) -> usize {
        self.current.len()
            + self.spill.len()
            + self.far.len()
            + self.under.len()
            + (self.slots.len() - self.free.len())
    }

    /// Files `e` by the bucket of its `k1`. The bucket is a monotone non-decreasing function
    /// of `k1` (float subtraction, multiplication and rounding to the nearest integer all
    /// are), which is what keeps the pop order exact.
    #[inline(always)]
    pub(crate) fn push(&mut self, e: Entry) {
        let t = (e.k1() - self.base) * self.inv_width;
        // Below the last bucket (which stays empty: one below it rounds up to it at most)...
        if t >= 0.0 && t < self.last_bucket {
            // ...round to the nearest integer by the 2^52 trick: exact and monotone for
            // 0 ≤ t < 2^52, and cheaper than a saturating cast.
            const MAGIC: f64 = 4_503_599_627_370_496.0; // 2^52
            let b = ((t + MAGIC).to_bits() - MAGIC.to_bits()) as usize;
            if b != self.at {
                self.link(b, e);
                if b < self.at {
                    self.lowest = self.lowest.min(b);
                }
            } else {
                self.insert_current(e);
            }
        } else {
            self.push_outside(e, t);
        }
    }

    /// Keys below the window's base or at or beyond its last bucket.
    #[cold]
    fn push_outside(&mut self, e: Entry, t: f64) {
        if t < 0.0 {
            self.under.push(e);
        } else {
            self.far.push(e);
        }
    }

    #[inline(always)]
    fn link(&mut self, b: usize, entry: Entry) {
        let next = self.heads[b];
        // The free slots are a stack of indices, not a list threaded through the slots: taking
        // one reads no cold slot (a list would chain a cache miss per push).
        let s = if let Some(s) = self.free.pop() {
            self.slots[s as usize] = Slot { entry, next };
            s
        } else {
            self.slots.push(Slot { entry, next });
            (self.slots.len() - 1) as u32
        };
        self.heads[b] = s;
        self.occupied[b / 64] |= 1 << (b % 64);
    }

    /// Into the served bucket: in order while it is small, else into the spill heap.
    #[cold]
    fn insert_current(&mut self, e: Entry) {
        if self.current.len() < SORTED_INSERT_MAX {
            let k = e.key();
            let at = self.current.partition_point(|x| x.key() > k);
            self.current.insert(at, e);
        } else {
            self.spill.push(Reverse((e.key(), e.idx, e.tag)));
        }
    }

    /// Removes and returns a live entry with the smallest key (`live` tells stale entries,
    /// which are dropped on the way).
    #[inline]
    pub(crate) fn pop(&mut self, live: impl Fn(&Entry) -> bool) -> Option<Entry> {
        loop {
            let e = if self.lowest == usize::MAX && self.under.is_empty() && self.spill.is_empty() {
                // The common case: the served bucket's next entry.
                match self.current.pop() {
                    Some(e) => e,
                    None if self.advance(&live) => continue,
                    None => return None,
                }
            } else {
                match self.pop_irregular(&live) {
                    Some(e) => e,
                    None if self.advance(&live) => continue,
                    None => return None,
                }
            };
            if live(&e) {
                return Some(e);
            }
        }
    }

    /// [`pop`](Self::pop) with keys waiting below the served bucket or in the spill heap:
    /// the smallest of the served bucket, or None when it is empty.
    #[cold]
    fn pop_irregular(&mut self, live: &impl Fn(&Entry) -> bool) -> Option<Entry> {
        // `lowest` is only ever set below `at`.
        if self.lowest != usize::MAX || !self.under.is_empty() {
            self.retreat(live);
        }
        match (self.current.last(), self.spill.peek()) {
            (Some(c), Some(Reverse((k, _, _)))) if *k < c.key() => self.pop_spill(),
            (Some(_), _) => self.current.pop(),
            (None, Some(_)) => self.pop_spill(),
            (None, None) => None,
        }
    }

    fn pop_spill(&mut self) -> Option<Entry> {
        self.spill.pop().map(|Reverse((k, idx, tag))| Entry {
            k1: (k.0 >> 64) as u64,
            k2: k.0 as u64,
            idx,
            tag,
        })
    }

    /// The entry the next [`pop`](Self::pop) will most likely return (stale or not), as a
    /// prefetch hint.
    #[inline(always)]
    pub(crate) fn peek_hint(&self) -> Option<&Entry> {
        self.current.last()
    }

    /// Puts back the entry [`pop`](Self::pop) just returned (the search stops before it).
    #[inline]
    pub(crate) fn unpop(&mut self, e: Entry) {
        self.current.push(e);
    }

    /// Serves the next non-empty bucket after `at`, or re-bins the far keys when the window is
    /// exhausted (`current` and `spill` are empty); false when nothing is left.
    #[cold]
    fn advance(&mut self, live: &impl Fn(&Entry) -> bool) -> bool {
        match self.next_occupied(self.at + 1) {
            Some(b) => self.serve(b, live),
            None if self.far.is_empty() => return false,
            None => {
                debug_assert!(self.under.is_empty() && self.lowest == usize::MAX);
                let far = std::mem::take(&mut self.far);
                self.rebuild(far, live);
            }
        }
        true
    }

    /// The first non-empty bucket at or after `from`.
    #[inline]
    fn next_occupied(&self, from: usize) -> Option<usize> {
        let mut w = from / 64;
        if w >= self.occupied.len() {
            return None;
        }
        let mut bits = self.occupied[w] & (!0u64 << (from % 64));
        loop {
            if bits != 0 {
                return Some(w * 64 + bits.trailing_zeros() as usize);
            }
            w += 1;
            if w == self.occupied.len() {
                return None;
            }
            bits = self.occupied[w];
        }
    }

    /// Makes bucket `b` (with an empty `current` and `spill`) the served one: its live entries,
    /// sorted, into `current`.
    fn serve(&mut self, b: usize, live: &impl Fn(&Entry) -> bool) {
        debug_assert!(self.current.is_empty() && self.spill.is_empty());
        self.at = b;
        let mut s = std::mem::replace(&mut self.heads[b], NIL);
        self.occupied[b / 64] &= !(1 << (b % 64));
        while s != NIL {
            let slot = self.slots[s as usize];
            self.free.push(s);
            s = slot.next;
            if live(&slot.entry) {
                self.current.push(slot.entry);
            }
        }
        if self.current.len() <= 16 {
            // Insertion sort, descending: a served bucket holds a handful of entries.
            for i in 1..self.current.len() {
                let e = self.current[i];
                let k = e.key();
                let mut j = i;
                while j > 0 && self.current[j - 1].key() < k {
                    self.current[j] = self.current[j - 1];
                    j -= 1;
                }
                self.current[j] = e;
            }
        } else {
            self.current
                .sort_unstable_by_key(|e| std::cmp::Reverse(e.key()));
        }
    }

    /// Moves the cursor back to the lowest non-empty bucket below it (keys pushed below the
    /// served bucket), or re-bins everything when keys wait below the window's base.
    #[cold]
    fn retreat(&mut self, live: &impl Fn(&Entry) -> bool) {
        if !self.under.is_empty() {
            let all = self.drain_all();
            self.rebuild(all, live);
            return;
        }
        let b = std::mem::replace(&mut self.lowest, usize::MAX);
        let held: Vec<Entry> = self
            .current
            .drain(..)
            .chain(
                std::mem::take(&mut self.spill)
                    .into_iter()
                    .map(|Reverse((k, idx, tag))| Entry {
                        k1: (k.0 >> 64) as u64,
                        k2: k.0 as u64,
                        idx,
                        tag,
                    }),
            )
            .collect();
        let at = self.at;
        for e in held {
            self.link(at, e);
        }
        self.serve(b, live);
    }

    /// Every entry held, the structure left empty (the arena and the buckets keep their
    /// allocations).
    fn drain_all(&mut self) -> Vec<Entry> {
        let mut all = std::mem::take(&mut self.far);
        all.append(&mut self.under);
        all.append(&mut self.current);
        all.extend(self.spill.drain().map(|Reverse((k, idx, tag))| Entry {
            k1: (k.0 >> 64) as u64,
            k2: k.0 as u64,
            idx,
            tag,
        }));
        let mut b = 0;
        while let Some(found) = self.next_occupied(b) {
            let mut s = std::mem::replace(&mut self.heads[found], NIL);
            while s != NIL {
                all.push(self.slots[s as usize].entry);
                s = self.slots[s as usize].next;
            }
            b = found + 1;
        }
        self.occupied.fill(0);
        self.slots.clear();
        self.free.clear();
        self.lowest = usize::MAX;
        all
    }

    /// Re-bins the live ones of `entries`, with nothing else held, into a window whose base
    /// lies a quarter-window below their smallest `k1` (room for the lower keys of later
    /// searches) and whose buckets are wide enough that they all fit in its first half: a
    /// window is never exhausted faster than the keys double their spread, so re-binning stays
    /// amortised O(1) per entry even for a tiny smallest edge cost.
    fn rebuild(&mut self, mut entries: Vec<Entry>, live: &impl Fn(&Entry) -> bool) {
        debug_assert!(self.current.is_empty() && self.spill.is_empty() && self.under.is_empty());
        debug_assert!(self.next_occupied(0).is_none() && self.far.is_empty());
        entries.retain(|e| live(e));
        let (lo, hi) = entries.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), e| {
            (lo.min(e.k1()), hi.max(e.k1()))
        });
        let lo = if lo.is_finite() { lo } else { 0.0 };
        let n = self.heads.len() as f64;
        let width = self.fine.max((hi - lo).max(0.0) * 2.0 / n);
        self.inv_width = 1.0 / width;
        self.base = lo - width * (n / 4.0);
        self.at = 0;
        self.lowest = usize::MAX;
        self.slots.clear();
        self.free.clear();
        for e in entries {
            self.push(e);
        }
    }

    /// Drops every stale entry (O(entries held)); for the planner to call between searches
    /// when stale entries beyond the frontier pile up.
    pub(crate) fn compact(&mut self, live: impl Fn(&Entry) -> bool) {
        let all = self.drain_all();
        self.rebuild(all, &live);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random interleavings of pushes (mostly above the last pop, some below, some far beyond
    /// the window, many ties), pops, stale marks, put-backs and compactions, against a sorted
    /// reference.
    #[test]
    fn planner_open_list_pops_in_key_order() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for round in 0..300 {
            let mut q = OpenList::new(
                [0.2, 1.0, 0.05, 1e-12][round % 4],
                [16, 5000, 1 << 22][round % 3],
            );
            // (key, serial); serials marked stale are dropped by `live`.
            let mut reference: Vec<(u128, u32)> = Vec::new();
            let mut stale = std::collections::HashSet::new();
            let mut floor = 0.0f64;
            let mut serial = 0u32;
            for _ in 0..rng.random_range(1..600) {
                match rng.random_range(0..12) {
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
                        reference.retain(|(_, id)| !stale.contains(id));
                        reference.sort();
                        let got = q.pop(|e: &Entry| !stale.contains(&e.idx));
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
                                if rng.random_bool(0.2) {
                                    q.unpop(got);
                                    reference.push((k, got.idx));
                                }
                            }
                        }
                    }
                    9 => {
                        if let Some(&(_, id)) =
                            reference.get(rng.random_range(0..reference.len().max(1)))
                        {
                            stale.insert(id);
                        }
                    }
                    10 => q.compact(|e: &Entry| !stale.contains(&e.idx)),
                    _ => {
                        // A burst of keys in the served bucket (exercises the in-order insert
                        // and the spill heap).
                        for _ in 0..rng.random_range(0..100) {
                            let key = Key::new(floor, rng.random_range(0.0..3.0));
                            q.push(Entry::new(key, serial as usize, 0));
                            reference.push((key.0, serial));
                            serial += 1;
                        }
                    }
                }
                let held = reference
                    .iter()
                    .filter(|(_, id)| !stale.contains(id))
                    .count();
                assert!(q.len() >= held, "round {round}: {} < {held}", q.len());
            }
        }
    }
}
