//! Bookkeeping of message streams: per-sender sequence tracking (gaps, duplicates, restarts) and
//! a bounded latency record with exact percentiles.

use crate::ipc::wire::Envelope;

/// Per-sender sequence tracking: counts gaps (lost messages) and duplicates of one stream.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    incarnation: u64,
    next: Option<u64>,
    pub received: u64,
    pub gaps: u64,
    pub duplicates: u64,
    pub restarts: u64,
}

/// What a tracker saw of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    InOrder,
    /// `missing` messages before this one never arrived.
    AfterGap {
        missing: u64,
    },
    Duplicate,
    /// The first message of a new sender incarnation.
    NewSender,
}

impl SequenceTracker {
    pub fn see(&mut self, envelope: &Envelope) -> Seen {
        self.received += 1;
        if self.next.is_none() || envelope.incarnation != self.incarnation {
            if self.next.is_some() {
                self.restarts += 1;
            }
            self.incarnation = envelope.incarnation;
            self.next = Some(envelope.sequence + 1);
            return Seen::NewSender;
        }
        let next = self.next.unwrap_or(0);
        if envelope.sequence == next {
            self.next = Some(next + 1);
            Seen::InOrder
        } else if envelope.sequence > next {
            let missing = envelope.sequence - next;
            self.gaps += missing;
            self.next = Some(envelope.sequence + 1);
            Seen::AfterGap { missing }
        } else {
            self.duplicates += 1;
            Seen::Duplicate
        }
    }

    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }
}

/// A streaming latency record (ns): exact percentiles over a bounded reservoir.
#[derive(Debug, Clone, Default)]
pub struct Latencies {
    values: Vec<u64>,
    seen: u64,
}

impl Latencies {
    const KEEP: usize = 1 << 16;

    pub fn add(&mut self, ns: u64) {
        self.seen += 1;
        if self.values.len() < Self::KEEP {
            self.values.push(ns);
        } else {
            // Deterministic reservoir (SplitMix64 of the count).
            let r =
                (crate::rng::splitmix64_mix(self.seen.wrapping_mul(crate::rng::SPLITMIX_GAMMA)) % self.seen) as usize;
            if r < Self::KEEP {
                self.values[r] = ns;
            }
        }
    }

    /// The q-quantile (0..=1) in ns, or 0 without data.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.values.is_empty() {
            return 0;
        }
        let mut v = self.values.clone();
        v.sort_unstable();
        v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
    }

    pub fn count(&self) -> u64 {
        self.seen
    }

    pub fn clear(&mut self) {
        self.values.clear();
        self.seen = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_count_gaps_duplicates_and_restarts() {
        let mut t = SequenceTracker::default();
        let e = |inc, seq| Envelope { incarnation: inc, sequence: seq, ..Default::default() };
        assert_eq!(t.see(&e(1, 0)), Seen::NewSender);
        assert_eq!(t.see(&e(1, 1)), Seen::InOrder);
        assert_eq!(t.see(&e(1, 4)), Seen::AfterGap { missing: 2 });
        assert_eq!(t.see(&e(1, 3)), Seen::Duplicate);
        assert_eq!(t.see(&e(2, 9)), Seen::NewSender);
        assert_eq!((t.gaps, t.duplicates, t.restarts), (2, 1, 1));
    }

    #[test]
    fn latency_quantiles() {
        let mut l = Latencies::default();
        for v in 1..=100 {
            l.add(v);
        }
        assert_eq!(l.quantile(0.5), 51);
        assert_eq!(l.quantile(0.99), 99);
        assert_eq!(Latencies::default().quantile(0.5), 0);
    }
}
