//! A monotone priority queue for the member graph's Dijkstra (see [`RadixHeap`]).

/// A monotone priority queue for Dijkstra's costs (a radix heap, Ahuja, Mehlhorn, Orlin & Tarjan
/// 1990): the bit patterns of non-negative finite f32 order as their values, and Dijkstra never
/// pushes a key below the last one popped, so entries sit in 33 buckets by the highest bit in
/// which they differ from it; a pop empties the lowest non-empty bucket into lower ones. Against
/// `BinaryHeap`, whose pops were 39% of a practice run's time, it touches each entry O(32) times
/// at most, in sequential memory. Entries of equal cost leave in no particular order.
#[derive(Debug)]
pub(super) struct RadixHeap {
    last: u32,
    len: usize,
    buckets: [Vec<(u32, u32)>; 33],
}

impl Default for RadixHeap {
    fn default() -> RadixHeap {
        RadixHeap { last: 0, len: 0, buckets: std::array::from_fn(|_| Vec::new()) }
    }
}

impl RadixHeap {
    fn bucket(&self, key: u32) -> usize {
        (u32::BITS - (key ^ self.last).leading_zeros()) as usize
    }

    /// Pushes `item` at `cost` (≥ 0, and not below the cost last popped).
    pub(super) fn push(&mut self, cost: f32, item: u32) {
        debug_assert!(cost >= 0.0 && cost.to_bits() >= self.last, "radix heap: {cost} pushed below the last pop");
        let key = cost.to_bits().max(self.last);
        let b = self.bucket(key);
        self.buckets[b].push((key, item));
        self.len += 1;
    }

    /// The entry of least cost, or None when empty.
    pub(super) fn pop(&mut self) -> Option<(f32, u32)> {
        if self.len == 0 {
            return None;
        }
        if self.buckets[0].is_empty() {
            let i = (1..self.buckets.len()).find(|&i| !self.buckets[i].is_empty())?;
            let mut moved = std::mem::take(&mut self.buckets[i]);
            self.last = moved.iter().map(|e| e.0).min()?;
            for &e in &moved {
                let b = self.bucket(e.0);
                self.buckets[b].push(e);
            }
            // Every entry went to a lower bucket: keep the allocation.
            moved.clear();
            self.buckets[i] = moved;
        }
        self.len -= 1;
        self.buckets[0].pop().map(|(key, item)| (f32::from_bits(key), item))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_radix_heap_pops_in_cost_order() {
        let mut heap = RadixHeap::default();
        // What was pushed and not popped yet, to check every pop against.
        let mut pending: Vec<(f32, u32)> = Vec::new();
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut popped = 0;
        let mut last = 0f32;
        let mut check = |heap: &mut RadixHeap, pending: &mut Vec<(f32, u32)>, last: &mut f32| {
            let (c, item) = heap.pop().unwrap();
            let least = pending.iter().map(|e| e.0).fold(f32::INFINITY, f32::min);
            assert_eq!(c, least, "popped {c} while {least} was pending");
            let at = pending.iter().position(|&e| e == (c, item)).expect("the popped entry was pushed");
            pending.swap_remove(at);
            assert!(c >= *last, "{c} popped after {last}");
            *last = c;
            popped += 1;
        };
        // Dijkstra-like: every push at or above the last pop, some pushes of equal cost.
        for round in 0..2000u32 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let cost = if round % 7 == 3 { last } else { last + (state >> 40) as f32 * 1e-4 };
            heap.push(cost, round);
            pending.push((cost, round));
            if round % 3 == 2 {
                check(&mut heap, &mut pending, &mut last);
            }
        }
        while !pending.is_empty() {
            check(&mut heap, &mut pending, &mut last);
        }
        assert_eq!(popped, 2000);
        assert!(heap.pop().is_none());
    }
}
