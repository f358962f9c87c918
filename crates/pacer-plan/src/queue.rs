//! [`BucketQueue`]: the A* open list, an exact two-level bucket queue for monotone keys; and
//! [`DialQueue`], the unordered buckets of a Dijkstra search whose edges have a least cost.
//!
//! A* with a consistent heuristic pops keys in non-decreasing order and pushes keys at most a
//! known `span` above the last popped one. That lets the open list be a ring of buckets of
//! width `span / RING`: a push into a future bucket is a `Vec::push`, and only the current
//! bucket is ordered, by sorting it once when it becomes current (a few dozen entries) and
//! popping from its end, so pops are exact and O(1). Pushes into the current bucket itself are
//! rare (they need a step that raises `f` by less than a bucket width) and are inserted in
//! order. Profiling the 1024 x 1024 benchmark, one `BinaryHeap` of thousands of entries took
//! half of the search time; this queue takes a small fraction of it.

/// Open-list entry: `f` as its order-preserving bits (`f >= 0`) and the padded cell index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry {
    pub key: u64,
    pub node: u32,
}

impl Entry {
    pub fn new(f: f64, node: u32) -> Self {
        Entry {
            key: f.to_bits(),
            node,
        }
    }

    /// The queue's order: by key, and among equal keys by node. Ties are common (a window
    /// that is mostly unknown terrain has one prior cost), and the order among them picks the
    /// path among equally good ones; by key alone it was whatever the unstable sort left, so it
    /// changed with what else was in the bucket (such as stale entries) and could change with
    /// the standard library's sort.
    #[inline(always)]
    pub fn order(&self) -> (u64, u32) {
        (self.key, self.node)
    }
}

/// Number of buckets the push span is divided into; a few hundred keeps the current bucket
/// small without making empty-bucket skipping noticeable.
const RING: f64 = 512.0;

/// Exact min-queue for keys that never go below the last popped key by more than rounding and
/// never exceed it by more than the `span` given to [`BucketQueue::reset`].
#[derive(Debug, Clone, Default)]
pub(crate) struct BucketQueue {
    buckets: Vec<Vec<Entry>>,
    /// The current bucket, sorted by decreasing key: the next pop is its last entry.
    current: Vec<Entry>,
    /// Absolute number of the bucket in `current`.
    cur: u64,
    inv_width: f64,
    /// Entries in `buckets` (not counting `current`).
    pending: usize,
}

impl BucketQueue {
    /// Empties the queue and sizes it for keys from `first` up, each push at most `span` above
    /// the last popped key.
    pub fn reset(&mut self, first: f64, span: f64) {
        let width = (span / RING).max(1e-9);
        self.inv_width = 1.0 / width;
        reset_ring(&mut self.buckets, span * self.inv_width);
        self.current.clear();
        self.cur = self.bucket_of(first);
        self.pending = 0;
    }

    #[inline(always)]
    fn bucket_of(&self, f: f64) -> u64 {
        // Through i64: x86-64 converts f64 to i64 in one instruction but needs a branchy
        // sequence for u64. Keys are >= 0 and far below 2^63 buckets.
        (f * self.inv_width) as i64 as u64
    }

    #[inline]
    pub fn push(&mut self, f: f64, node: u32) {
        let e = Entry::new(f, node);
        let b = self.bucket_of(f);
        if b <= self.cur {
            // Keys a rounding error below the current bucket are ordered here too.
            let at = self.current.partition_point(|x| x.order() > e.order());
            self.current.insert(at, e);
        } else {
            let n = self.buckets.len() as u64;
            // Never wraps onto an earlier bucket, even if the span promise were broken.
            let b = b.min(self.cur + n - 1);
            self.buckets[(b & (n - 1)) as usize].push(e);
            self.pending += 1;
        }
    }

    /// The entry the next [`BucketQueue::pop`] returns, if it is in the current bucket.
    #[inline]
    pub fn peek(&self) -> Option<&Entry> {
        self.current.last()
    }

    /// The entry of least key (least node among equal keys), among those pushed and not
    /// popped or dropped as stale.
    ///
    /// `live` tells whether an entry still stands for its node (lazy deletion: a node whose key
    /// fell since the push has a newer entry). A bucket's stale entries are dropped when it
    /// becomes current, before it is sorted: in a grid search more than half the entries are
    /// stale by then, and checking them in one pass lets their independent node loads overlap,
    /// where checking each at its pop stalled on one load at a time. An entry can go stale
    /// after that pass too, so the caller still checks what it pops; `live` only drops entries
    /// that the caller would skip, so the entries it acts on, and their order, are unchanged.
    #[inline]
    pub fn pop(&mut self, mut live: impl FnMut(&Entry) -> bool) -> Option<Entry> {
        loop {
            if let Some(e) = self.current.pop() {
                return Some(e);
            }
            if self.pending == 0 {
                return None;
            }
            self.cur += 1;
            let mask = self.buckets.len() as u64 - 1;
            let slot = &mut self.buckets[(self.cur & mask) as usize];
            if !slot.is_empty() {
                // Swap vectors (current is empty) so both keep their capacity: no allocation
                // in steady state.
                std::mem::swap(slot, &mut self.current);
                self.pending -= self.current.len();
                self.current.retain(|e| live(e));
                self.current
                    .sort_unstable_by_key(|e| std::cmp::Reverse(e.order()));
            }
        }
    }
}

/// Empties a ring of buckets and sizes it for pushes up to `widths` bucket widths ahead.
fn reset_ring(buckets: &mut Vec<Vec<Entry>>, widths: f64) {
    // +1 for the current bucket, +1 for where in its bucket the popped key lies, and slack for
    // rounding in the span. A power of two, so the ring position is a mask rather than a 64-bit
    // division.
    let n = (widths.ceil() as usize + 4).next_power_of_two();
    for b in buckets.iter_mut() {
        b.clear();
    }
    // Kept buckets keep their capacity: no allocation in steady state.
    buckets.resize_with(n.max(buckets.len()), Vec::new);
    buckets.truncate(n);
}

/// Open list of a Dijkstra search in which every edge costs at least a known `least` (Dial's
/// buckets): with buckets narrower than that, no entry of a bucket can improve another entry of
/// the same bucket, so a bucket's nodes are final in any order and it is taken whole, unsorted.
///
/// The distances that such a search finds are Dijkstra's bit for bit: a node's final value is
/// the least of `d(p) + w(p, q)` over all its neighbours either way (a neighbour that could
/// lower it lies at least one bucket earlier, so it was taken first). A push that rounding puts
/// into the bucket being worked on goes back into its slot, which is taken again, so even then
/// the distances stay exact (the node is only worked on twice). The coarse lattice search spent
/// most of its time ordering the exact queue's buckets.
#[derive(Debug, Clone, Default)]
pub(crate) struct DialQueue {
    buckets: Vec<Vec<Entry>>,
    /// Absolute number of the next bucket to take.
    cur: u64,
    inv_width: f64,
    /// Entries in `buckets`.
    pending: usize,
}

impl DialQueue {
    /// Empties the queue for keys from 0 up, each push at most `span` above the key of the
    /// bucket being worked on, and every edge costing at least `least > 0`.
    pub fn reset(&mut self, span: f64, least: f64) {
        // Narrower than the cheapest edge by a margin far above the rounding of the sums.
        let width = least * (1.0 - 1e-6);
        self.inv_width = 1.0 / width;
        reset_ring(&mut self.buckets, span * self.inv_width);
        self.cur = 0;
        self.pending = 0;
    }

    /// Queues `node` at distance `d`.
    #[inline]
    pub fn push(&mut self, d: f64, node: u32) {
        let n = self.buckets.len() as u64;
        // Through i64, as in `BucketQueue::bucket_of`. A push is never into a bucket already
        // taken: even one rounded into the current bucket goes into its (refilled) slot.
        let b = ((d * self.inv_width) as i64 as u64).clamp(self.cur, self.cur + n - 1);
        self.buckets[(b & (n - 1)) as usize].push(Entry::new(d, node));
        self.pending += 1;
    }

    /// Moves the next non-empty bucket's entries into `out` (emptied first); `false` when the
    /// queue is empty. Entries pushed while `out` is worked on land in later buckets (or in
    /// the same slot, which the next call takes again).
    pub fn take_bucket(&mut self, out: &mut Vec<Entry>) -> bool {
        out.clear();
        if self.pending == 0 {
            return false;
        }
        let mask = self.buckets.len() as u64 - 1;
        loop {
            let slot = &mut self.buckets[(self.cur & mask) as usize];
            if !slot.is_empty() {
                // Swapped, so both vectors keep their capacity.
                std::mem::swap(slot, out);
                self.pending -= out.len();
                return true;
            }
            self.cur += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Interleaved pushes (each within `span` of the last pop) come out in key order.
        #[test]
        fn pops_in_key_order(
            span in 0.5f64..40.0,
            steps in prop::collection::vec((0.0f64..1.0, 0usize..4), 1..300),
        ) {
            let mut q = BucketQueue::default();
            let mut model: Vec<u64> = Vec::new();
            let first = 100.0;
            q.reset(first, span);
            q.push(first, 0);
            model.push(first.to_bits());
            let mut last = first;
            for (frac, pushes) in steps {
                for k in 0..pushes {
                    let f = last + span * frac * (k as f64 + 1.0) / 4.0;
                    q.push(f, 1);
                    model.push(f.to_bits());
                }
                model.sort_unstable();
                let got = q.pop(|_| true).map(|e| e.key);
                let want = (!model.is_empty()).then(|| model.remove(0));
                prop_assert_eq!(got, want);
                if let Some(k) = got {
                    last = f64::from_bits(k);
                }
            }
            while let Some(e) = q.pop(|_| true) {
                prop_assert_eq!(Some(e.key), (!model.is_empty()).then(|| model.remove(0)));
            }
            prop_assert!(model.is_empty());
        }

        /// With a liveness test, the live entries come out in (key, node) order, ties
        /// included, and the dead ones are dropped (all of those in buckets that became
        /// current; any others reach the caller, who checks what it pops).
        #[test]
        fn drops_dead_entries_and_keeps_the_order_of_the_live_ones(
            span in 0.5f64..40.0,
            // Few distinct keys, so that many entries tie.
            keys in prop::collection::vec((0u32..8, any::<bool>()), 1..300),
        ) {
            let mut q = BucketQueue::default();
            let first = 10.0;
            q.reset(first, span);
            let mut live = Vec::new();
            // Pushed in an order unrelated to the nodes' numbers.
            for node in (0..keys.len() as u32).rev() {
                let (step, alive) = keys[node as usize];
                let f = first + span * f64::from(step) / 8.0;
                q.push(f, node);
                if alive {
                    live.push((f.to_bits(), node));
                }
            }
            live.sort_unstable();
            let mut got = Vec::new();
            while let Some(e) = q.pop(|e| keys[e.node as usize].1) {
                if keys[e.node as usize].1 {
                    got.push(e.order());
                }
            }
            prop_assert_eq!(got, live);
        }
    }
}
