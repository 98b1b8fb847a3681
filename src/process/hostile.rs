//! A hostile publisher of sample batches, for tests and soaks: it joins an agent's sample stream
//! and sends what a broken or malicious sender would (non-finite values, angles off the torus,
//! wrong lengths, sequence gaps, duplicates, reordering, forged and huge sequence numbers, a wrong
//! scenario fingerprint or protocol version, floods), each batch built by [`Defect::batch`]. The
//! receivers must refuse each one, count it by reason and keep running; the map must not change.

use std::time::{Duration, Instant};

use crate::config::Config;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::ipc::service::{self, names, qos, Agent, IpcError, Srv};
use crate::ipc::wire::{Envelope, Kind, SampleHeader, SampleRecord, PROTOCOL_VERSION};
use crate::rng::WalkRng;

/// What is wrong with a hostile batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Defect {
    /// Nothing: a batch as the body makes it (at the sequence number given).
    None,
    NanAngle,
    InfiniteSensation,
    AngleOffTorus,
    SensationAboveOne,
    /// The header's sensation width is not the scenario's.
    WrongFields,
    /// The header's contact count is not the records'.
    WrongContacts,
    /// A sequence number far beyond the stream (the sender means to move it).
    HugeSequence,
    WrongFingerprint,
    WrongProtocol,
}

impl Defect {
    /// The defects a flood mixes.
    pub const MIX: [Defect; 9] = [
        Defect::NanAngle,
        Defect::InfiniteSensation,
        Defect::AngleOffTorus,
        Defect::SensationAboveOne,
        Defect::WrongFields,
        Defect::WrongContacts,
        Defect::HugeSequence,
        Defect::WrongFingerprint,
        Defect::WrongProtocol,
    ];

    /// A batch of four contacts (of 16 samples) at `sequence`, spoiled as this defect says.
    pub fn batch(self, config: &Config, incarnation: u64, sequence: u64) -> (SampleHeader, Vec<SampleRecord>) {
        let fields = config.fields();
        let fingerprint = if self == Defect::WrongFingerprint { !config.fingerprint() } else { config.fingerprint() };
        let sequence = if self == Defect::HugeSequence { u64::MAX / 2 + sequence } else { sequence };
        let mut envelope = Envelope::new(Kind::Samples, fingerprint, incarnation, sequence);
        if self == Defect::WrongProtocol {
            envelope.protocol = PROTOCOL_VERSION + 1;
        }
        let mut records: Vec<SampleRecord> = (0..4u32)
            .map(|i| {
                let mut r = SampleRecord {
                    index: 4 * i,
                    motor: [0.1 * i as f32, 0.5, -0.5, 1.0, -1.0, 2.0],
                    ..Default::default()
                };
                r.sensation[..fields].iter_mut().for_each(|s| *s = 0.25);
                r
            })
            .collect();
        match self {
            Defect::NanAngle => records[1].motor[2] = f32::NAN,
            Defect::InfiniteSensation => records[2].sensation[0] = f32::INFINITY,
            Defect::AngleOffTorus => records[0].motor[0] = 7.0,
            Defect::SensationAboveOne => records[3].sensation[fields - 1] = 2.0,
            _ => {}
        }
        let header = SampleHeader {
            envelope,
            fields: if self == Defect::WrongFields { fields as u32 + 1 } else { fields as u32 },
            executed: 16,
            contacts: if self == Defect::WrongContacts { 5 } else { 4 },
            ..Default::default()
        };
        (header, records)
    }
}

/// A publisher of the agent's sample service, of an incarnation of its own.
struct Stranger {
    node: Node<Srv>,
    publisher: Publisher<Srv, [SampleRecord], SampleHeader>,
    incarnation: u64,
}

impl Stranger {
    /// Joins as a node named `node_name`: `sm-body` to play a broken body (the mapper follows
    /// it when no body is there), `sm-hostile` for a stranger (never followed).
    fn join(agent: &Agent, node_name: &str) -> Result<Stranger, IpcError> {
        let node = agent.node(node_name)?;
        // A first wait installs iceoryx2's SIGINT/SIGTERM handling: a signal that comes while
        // the ports are still being opened then ends the flood cleanly at its first turn.
        let _ = node.wait(Duration::ZERO);
        let factory = service::open_slices::<SampleRecord, SampleHeader>(&node, names::SAMPLES, qos::SAMPLES)?;
        let publisher = service::slice_publisher(&node, &factory, names::SAMPLES, 512, 2)?;
        Ok(Stranger { node, publisher, incarnation: crate::ipc::wire::new_incarnation() })
    }

    /// One batch with `defect` at `sequence`; true if it went out.
    fn send(&self, config: &Config, defect: Defect, sequence: u64) -> bool {
        let (h, records) = defect.batch(config, self.incarnation, sequence);
        service::send_slice(&self.publisher, h, &records)
    }
}

/// Sends each (defect, sequence) of `script` once, in order, as one publisher of a new
/// incarnation playing the agent's body (a node named `sm-body`); gives the batches sent.
pub fn send_script(agent: &Agent, config: &Config, script: &[(Defect, u64)]) -> Result<u64, IpcError> {
    let stranger = Stranger::join(agent, "sm-body")?;
    let mut sent = 0;
    for &(defect, sequence) in script {
        sent += stranger.send(config, defect, sequence) as u64;
        // Paced below the receivers' queues, so that every batch is seen and judged.
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(sent)
}

/// A flood for `seconds` (0: no end) at `rate_hz` batches a second: seeded random defects and
/// sequence numbers (duplicates, gaps and reordering among them); stops early on SIGINT or
/// SIGTERM. Gives the batches sent.
pub fn flood(agent: &Agent, config: &Config, seconds: f64, rate_hz: f64, seed: u64) -> Result<u64, IpcError> {
    let stranger = Stranger::join(agent, "sm-hostile")?;
    let mut rng = WalkRng::seed_from_u64(seed);
    let start = Instant::now();
    let period = Duration::from_secs_f64(1.0 / rate_hz.max(1e-3));
    let mut sent = 0u64;
    while seconds <= 0.0 || start.elapsed().as_secs_f64() < seconds {
        // Valid-looking batches too: a stranger's well-formed batch must not enter the stream.
        let pick = (rng.next_u64() % (Defect::MIX.len() as u64 + 1)) as usize;
        let defect = Defect::MIX.get(pick).copied().unwrap_or(Defect::None);
        let sequence = rng.next_u64() % 1024;
        sent += stranger.send(config, defect, sequence) as u64;
        if stranger.node.wait(period).is_err() {
            break; // a termination signal
        }
    }
    Ok(sent)
}
