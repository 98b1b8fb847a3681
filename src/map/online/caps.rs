//! Admitting a member: through the net of `map.net_members` (`net`), or past `map.member_cap`:
//! "keep-first" drops new members, "reservoir" keeps a
//! uniform sample of the set's contacts with counter-based SplitMix64 draws (so a restarted
//! mapper draws the same numbers). A replaced slot is noted for the flush, which recomputes the
//! rho entries whose closest pair it held.

use crate::config::CapPolicy;
use crate::motor::{chordal, JOINTS};
use crate::rng::{splitmix64_mix, SPLITMIX_GAMMA};

use super::{MapEvent, OnlineMapper};

impl OnlineMapper {
    /// Admits a member (subject to the cap); rho is brought up to date by the next flush.
    pub(super) fn add_member(&mut self, set: usize, q: [f32; JOINTS]) {
        self.sets[set].seen += 1;
        let c = chordal(&q);
        if self.net_members.is_some() && !self.net_admits(set, &c) {
            return;
        }
        let len = self.sets[set].members.len();
        let slot = match self.member_cap {
            Some(cap) if len >= cap => match self.cap_policy {
                CapPolicy::KeepFirst => None,
                CapPolicy::Reservoir => {
                    // Draw number `draws` of the run: SplitMix64 of the seed and the counter.
                    self.draws += 1;
                    let draw = splitmix64_mix(self.seed ^ self.draws.wrapping_mul(SPLITMIX_GAMMA));
                    let r = draw % self.sets[set].seen;
                    (r < cap as u64).then_some(r as usize)
                }
            },
            _ => Some(len),
        };
        let Some(slot) = slot else {
            self.stats.dropped_by_cap += 1;
            return;
        };
        let replaced = slot < len;
        let s = &mut self.sets[set];
        if replaced {
            s.members[slot] = q;
            s.radii[slot] = 0.0;
            s.columns.replace(slot, c);
            s.replaced.push(slot as u32);
            self.stats.replaced_by_cap += 1;
        } else {
            s.members.push(q);
            s.radii.push(0.0);
            s.columns.push(c);
        }
        if s.pending.is_empty() {
            self.touched.push(set as u32);
        }
        s.pending.push(slot as u32);
        self.stats.members += 1;
        if self.record_events {
            self.events.push(MapEvent::NewMember {
                set: set as u32,
                motor: q,
                replaced: replaced.then_some(slot as u32),
            });
        }
        self.net_thin_if_full(set);
    }
}
