//! Babbling (explore mode): the next batch of the walk, generated ahead by the babbling thread,
//! sent to the body when no planned move is using the arm and the credits allow; a batch that
//! could not be sent stays pending, so the walk never skips a step.

use std::time::{Duration, Instant};

use super::state::PlannerState;
use super::step::Ports;
use crate::agent_log;
use crate::ipc::service::{self, flow};
use crate::ipc::wire::{CommandHeader, Kind, Origin};
use crate::process::{Runtime, INFO, WARN};

impl PlannerState<'_> {
    /// Babbling, when no planned move is using the arm. True if there was work (a batch went
    /// out, or the generator has not caught up yet).
    pub(super) fn babble(&mut self, rt: &Runtime, ports: &Ports) -> bool {
        let mut busy = false;
        let outstanding = self.outstanding();
        if self.arm_free()
            && self.queue.is_empty()
            && self.body_ready
            && outstanding < flow::COMMAND_WINDOW
            && self.last_babble.elapsed() >= self.options.babble_interval
        {
            if let Some(b) = self.babbler.as_mut() {
                // The next batch, generated ahead by the babbling thread; copied into the loan in
                // one go. A batch that could not be sent stays pending: the walk never skips a step.
                let t_babble = Instant::now();
                if self.pending_babble.is_none() {
                    // Waiting briefly for the generator rather than sleeping on the inbox: the body
                    // is idle until this batch goes out.
                    self.pending_babble = if b.exhausted() { None } else { b.next_timeout(Duration::from_millis(2)) };
                    busy |= self.pending_babble.is_none() && !b.done();
                }
                if let Some((info, batch)) = self.pending_babble.take() {
                    let header = CommandHeader {
                        envelope: rt.envelope(Kind::Commands, self.sequence),
                        origin: Origin::Babble as u32,
                        _reserved: 0,
                        request_id: 0,
                        walk: info.walk,
                        first_step: info.first_step,
                        count: info.count as u64,
                    };
                    if service::send_slice(&ports.commands, header, &batch) {
                        let c = &mut self.counters;
                        c.babble_ns += t_babble.elapsed().as_nanos() as u64;
                        self.sequence += 1;
                        c.babble_batches += 1;
                        c.command_batches += 1;
                        c.babble_samples += info.count as u64;
                        self.last_commanded = batch.last().map(|m| m.q);
                        b.issued(info.count);
                        b.recycle(batch);
                        ports.wake_body.notify();
                        busy = true;
                        self.last_babble = Instant::now();
                        if b.done() {
                            agent_log!(
                                INFO,
                                "planner",
                                "babbling issued: {} walks, {} samples",
                                b.walks_done(),
                                b.issued
                            );
                        }
                    } else {
                        self.counters.failed_sends += 1;
                        self.pending_babble = Some((info, batch));
                        agent_log!(WARN, "planner", "a babbling batch could not be sent; retrying");
                        rt.sleep(Duration::from_millis(10));
                    }
                }
            }
        }
        busy
    }
}
