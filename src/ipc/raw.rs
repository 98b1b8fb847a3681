//! Any of an agent's services as raw wire messages: the catalogue of every service (its name, its
//! header and record types) and a subscriber that hands each message over as borrowed bytes
//! (header, then records) without knowing its types. The tools that treat every service alike
//! are built on it: `sm-tap hz` and `echo`, the recorder, the replayer.
//!
//! A single-message service (acknowledgements, snapshot requests, goals, status) has no records:
//! its payload is the "header". Every header and single payload starts with an `Envelope`.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::qos::{attach, Port};
use super::service::{self, names, IpcError, Role, Srv};
use super::wire::*;

/// One service of the agent, as the catalogue knows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceSpec {
    /// The name tools take (`samples`, `status/body`).
    pub short: String,
    /// The iceoryx2 service name (`sm/body/samples`).
    pub name: String,
    /// The `sm::` type of the user header (slices) or of the payload (single messages).
    pub header: &'static str,
    /// The `sm::` type of a record, for slice services.
    pub record: Option<&'static str>,
}

fn spec(short: &str, name: &str, header: &'static str, record: Option<&'static str>) -> ServiceSpec {
    ServiceSpec { short: short.to_string(), name: name.to_string(), header, record }
}

/// Every service of an agent, in the order of the agent loop.
pub fn catalogue() -> Vec<ServiceSpec> {
    let mut out = vec![
        spec("commands", names::COMMANDS, CommandHeader::TYPE_NAME, Some(MotorCommand::TYPE_NAME)),
        spec("samples", names::SAMPLES, SampleHeader::TYPE_NAME, Some(SampleRecord::TYPE_NAME)),
        spec("truth", names::TRUTH, TruthHeader::TYPE_NAME, Some(TruthRecord::TYPE_NAME)),
        spec("ack", names::SAMPLE_ACK, SampleAck::TYPE_NAME, None),
        spec("changes", names::MAP_CHANGES, MapHeader::TYPE_NAME, Some(MapChange::TYPE_NAME)),
        spec("requests", names::SNAPSHOT_REQUESTS, SnapshotRequest::TYPE_NAME, None),
        spec("snapshot", names::SNAPSHOT, SnapshotHeader::TYPE_NAME, Some(MapChange::TYPE_NAME)),
        spec("goals", names::GOALS, Goal::TYPE_NAME, None),
        spec("results", names::PLAN_RESULTS, PlanResultHeader::TYPE_NAME, Some(PlanStep::TYPE_NAME)),
        spec("world-changes", names::WORLD_CHANGES, WorldChange::TYPE_NAME, None),
    ];
    for r in Role::ALL {
        out.push(spec(&format!("status/{}", r.name()), &names::status(r), Status::TYPE_NAME, None));
    }
    out
}

/// The catalogue entry of `which` (short name, or the service name with or without `sm/`).
pub fn find(which: &str) -> Option<ServiceSpec> {
    let bare = which.trim_start_matches("sm/");
    catalogue().into_iter().find(|s| s.short == bare || s.name == which || s.name.trim_start_matches("sm/") == bare)
}

/// The catalogue entries of `names` (each as [`find`] takes it), or the first unknown name and
/// the list of known short names.
pub fn find_all(names: &[String]) -> Result<Vec<ServiceSpec>, (String, String)> {
    names.iter().map(|w| find(w).ok_or_else(|| (w.clone(), known_names()))).collect()
}

/// The short names of every service, comma-separated (for messages).
pub fn known_names() -> String {
    catalogue().iter().map(|s| s.short.clone()).collect::<Vec<_>>().join(", ")
}

/// One received message, borrowed from shared memory for the length of a callback.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    pub envelope: Envelope,
    /// The user header (slices) or the payload (single messages).
    pub header: &'a [u8],
    /// The records, back to back; empty for single messages.
    pub records: &'a [u8],
    pub count: usize,
}

/// A subscriber on one service of the catalogue that does not need its types.
pub trait RawSubscriber {
    fn spec(&self) -> &ServiceSpec;
    /// Takes the next message, if one is waiting, and hands it to `f`; false when none was.
    fn receive_with(&mut self, f: &mut dyn FnMut(View<'_>)) -> Result<bool, IpcError>;
}

struct Slices<T: WireValue + std::fmt::Debug + ZeroCopySend, H: WireValue + std::fmt::Debug + ZeroCopySend> {
    spec: ServiceSpec,
    sub: Subscriber<Srv, [T], H>,
}

impl<T, H> RawSubscriber for Slices<T, H>
where
    T: WireValue + std::fmt::Debug + ZeroCopySend,
    H: WireValue + std::fmt::Debug + ZeroCopySend,
{
    fn spec(&self) -> &ServiceSpec {
        &self.spec
    }

    fn receive_with(&mut self, f: &mut dyn FnMut(View<'_>)) -> Result<bool, IpcError> {
        let sample = self.sub.receive().map_err(|e| port_error(&self.spec, e))?;
        let Some(sample) = sample else { return Ok(false) };
        let header = bytes_of(std::slice::from_ref(sample.user_header()));
        let envelope = envelope_of(header);
        f(View { envelope, header, records: bytes_of(sample.payload()), count: sample.payload().len() });
        Ok(true)
    }
}

struct Single<T: WireValue + std::fmt::Debug + ZeroCopySend> {
    spec: ServiceSpec,
    sub: Subscriber<Srv, T, ()>,
}

impl<T: WireValue + std::fmt::Debug + ZeroCopySend> RawSubscriber for Single<T> {
    fn spec(&self) -> &ServiceSpec {
        &self.spec
    }

    fn receive_with(&mut self, f: &mut dyn FnMut(View<'_>)) -> Result<bool, IpcError> {
        let sample = self.sub.receive().map_err(|e| port_error(&self.spec, e))?;
        let Some(sample) = sample else { return Ok(false) };
        let header = bytes_of(std::slice::from_ref(sample.payload()));
        f(View { envelope: envelope_of(header), header, records: &[], count: 0 });
        Ok(true)
    }
}

fn port_error(spec: &ServiceSpec, e: impl std::fmt::Display) -> IpcError {
    IpcError::Port { name: spec.name.clone(), port: "subscriber", detail: e.to_string() }
}

fn slices<T, H>(node: &Node<Srv>, spec: ServiceSpec, buffer: Option<usize>) -> Result<Box<dyn RawSubscriber>, IpcError>
where
    T: WireValue + std::fmt::Debug + ZeroCopySend,
    H: WireValue + std::fmt::Debug + ZeroCopySend,
{
    let factory = service::open_existing_slices::<T, H>(node, &spec.name)?;
    let builder = factory.subscriber_builder();
    let builder = match buffer {
        Some(n) => builder.buffer_size(n.min(factory.static_config().subscriber_max_buffer_size())),
        None => builder,
    };
    let sub =
        attach(node, &factory, &spec.name, Port::Subscriber, || builder.create().map_err(|e| port_error(&spec, e)))?;
    Ok(Box::new(Slices { spec, sub }))
}

fn single<T>(node: &Node<Srv>, spec: ServiceSpec, buffer: Option<usize>) -> Result<Box<dyn RawSubscriber>, IpcError>
where
    T: WireValue + std::fmt::Debug + ZeroCopySend,
{
    let factory = service::open_existing_single::<T>(node, &spec.name)?;
    let builder = factory.subscriber_builder();
    let builder = match buffer {
        Some(n) => builder.buffer_size(n.min(factory.static_config().subscriber_max_buffer_size())),
        None => builder,
    };
    let sub =
        attach(node, &factory, &spec.name, Port::Subscriber, || builder.create().map_err(|e| port_error(&spec, e)))?;
    Ok(Box::new(Single { spec, sub }))
}

/// Subscribes to an existing service of the catalogue (never creates one), within the
/// outsiders' places of a process that is not the agent's own (`qos::attach`). `buffer`: the
/// subscriber's queue, at most the service's; `None` takes the service's default.
pub fn subscribe(
    node: &Node<Srv>,
    spec: &ServiceSpec,
    buffer: Option<usize>,
) -> Result<Box<dyn RawSubscriber>, IpcError> {
    let s = spec.clone();
    match spec.header {
        CommandHeader::TYPE_NAME => slices::<MotorCommand, CommandHeader>(node, s, buffer),
        SampleHeader::TYPE_NAME => slices::<SampleRecord, SampleHeader>(node, s, buffer),
        TruthHeader::TYPE_NAME => slices::<TruthRecord, TruthHeader>(node, s, buffer),
        MapHeader::TYPE_NAME => slices::<MapChange, MapHeader>(node, s, buffer),
        SnapshotHeader::TYPE_NAME => slices::<MapChange, SnapshotHeader>(node, s, buffer),
        PlanResultHeader::TYPE_NAME => slices::<PlanStep, PlanResultHeader>(node, s, buffer),
        SampleAck::TYPE_NAME => single::<SampleAck>(node, s, buffer),
        SnapshotRequest::TYPE_NAME => single::<SnapshotRequest>(node, s, buffer),
        Goal::TYPE_NAME => single::<Goal>(node, s, buffer),
        WorldChange::TYPE_NAME => single::<WorldChange>(node, s, buffer),
        _ => single::<Status>(node, s, buffer),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_catalogue_names_every_service_once_with_types_of_the_layout_table() {
        let all = catalogue();
        assert_eq!(all.len(), 14);
        let table = layouts();
        let known = |t: &str| table.iter().any(|l| l.type_name == t);
        for s in &all {
            assert!(known(s.header), "{}: {}", s.short, s.header);
            assert!(s.record.is_none_or(known), "{}", s.short);
            assert_eq!(find(&s.short).as_ref(), Some(s));
            assert_eq!(find(&s.name).as_ref(), Some(s));
        }
        assert_eq!(find("body/samples").map(|s| s.short), Some("samples".to_string()));
        assert!(find("nonsense").is_none());
    }
}
