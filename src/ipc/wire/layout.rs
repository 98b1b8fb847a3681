//! The layout of every wire type as data: its `#[type_name]`, size, alignment and each field's
//! offset and size. Programs in other languages mirror the wire types (the Python package under
//! `python/` does, with ctypes); `sm-tap layout` prints this table as JSON, and their tests
//! compare their mirrors with it, so a layout that drifts fails a test instead of a subscriber.

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use super::*;

/// One field of a wire type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    /// The element: `u8`, `u32`, `u64`, `f32`, `f64`, or another wire type's `sm::` name.
    pub element: &'static str,
    /// Array dimensions, outermost first (NumPy's order); empty for a scalar.
    pub shape: Vec<usize>,
}

/// What a field holds, for the table: its element and its array dimensions.
pub trait FieldType {
    const ELEMENT: &'static str;
    fn shape() -> Vec<usize> {
        Vec::new()
    }
}

macro_rules! scalar {
    ($($t:ty),*) => { $(impl FieldType for $t { const ELEMENT: &'static str = stringify!($t); })* };
}
scalar!(u8, u32, u64, f32, f64);

impl<T: FieldType, const N: usize> FieldType for [T; N] {
    const ELEMENT: &'static str = T::ELEMENT;
    fn shape() -> Vec<usize> {
        let mut shape = vec![N];
        shape.extend(T::shape());
        shape
    }
}

impl FieldType for Envelope {
    const ELEMENT: &'static str = "sm::Envelope";
}

impl FieldType for Counter {
    const ELEMENT: &'static str = "sm::Counter";
}

/// One wire type as another language must lay it out.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TypeLayout {
    /// The name iceoryx2 compares when a port opens a service (`#[type_name]`).
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// In declaration order.
    pub fields: Vec<FieldLayout>,
}

/// The size, element and shape of a field, from a projection onto it.
fn field_type<T, F: FieldType>(_: fn(&T) -> &F) -> (usize, &'static str, Vec<usize>) {
    (std::mem::size_of::<F>(), F::ELEMENT, F::shape())
}

fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: only reads the name the type declares; the layout it promises is what this table
    // reports and the mirrors' tests check.
    unsafe { <T as ZeroCopySend>::type_name() }
}

macro_rules! layout {
    ($t:ty, [$($field:ident),* $(,)?]) => {
        TypeLayout {
            type_name: type_name_of::<$t>(),
            size: std::mem::size_of::<$t>(),
            align: std::mem::align_of::<$t>(),
            fields: vec![$({
                let (size, element, shape) = field_type(|x: &$t| &x.$field);
                FieldLayout { name: stringify!($field), offset: std::mem::offset_of!($t, $field), size, element, shape }
            }),*],
        }
    };
}

/// The numbers a mirror must agree on besides the layouts: sizes of arrays, the protocol
/// version, and the values of `Envelope.kind`, `MapChange.kind` and `Status.state`.
pub fn constants() -> std::collections::BTreeMap<String, u64> {
    let mut out = std::collections::BTreeMap::new();
    let mut put = |name: &str, value: u64| {
        out.insert(name.to_string(), value);
    };
    put("PROTOCOL_VERSION", PROTOCOL_VERSION as u64);
    put("JOINTS", crate::motor::JOINTS as u64);
    put("MAX_FIELDS", crate::config::MAX_FIELDS as u64);
    put("MAX_COUNTERS", MAX_COUNTERS as u64);
    put("COUNTER_NAME", COUNTER_NAME as u64);
    put("WORLD_CHANGE_TEXT", WORLD_CHANGE_TEXT as u64);
    let kinds = [
        ("COMMANDS", Kind::Commands),
        ("SAMPLES", Kind::Samples),
        ("TRUTH", Kind::Truth),
        ("SAMPLE_ACK", Kind::SampleAck),
        ("MAP_CHANGES", Kind::MapChanges),
        ("SNAPSHOT_REQUEST", Kind::SnapshotRequest),
        ("SNAPSHOT", Kind::Snapshot),
        ("GOAL", Kind::Goal),
        ("PLAN_RESULT", Kind::PlanResult),
        ("STATUS", Kind::Status),
        ("WORLD_CHANGE", Kind::WorldChange),
    ];
    for (name, kind) in kinds {
        put(&format!("kind::{name}"), kind as u64);
    }
    let changes = [
        ("TARGET", change::TARGET),
        ("TARGET_SENSATION", change::TARGET_SENSATION),
        ("MEMBER", change::MEMBER),
        ("RHO", change::RHO),
        ("RHO_ROW", change::RHO_ROW),
        ("REMOVE_MEMBER", change::REMOVE_MEMBER),
    ];
    for (name, value) in changes {
        put(&format!("change::{name}"), value as u64);
    }
    let states = [
        ("STARTING", state::STARTING),
        ("READY", state::READY),
        ("RUNNING", state::RUNNING),
        ("WAITING", state::WAITING),
        ("DONE", state::DONE),
        ("STOPPING", state::STOPPING),
    ];
    for (name, value) in states {
        put(&format!("state::{name}"), value as u64);
    }
    out
}

/// Every wire type, the envelope first (built once: decoders read it per message).
pub fn layouts() -> &'static [TypeLayout] {
    static TABLE: std::sync::OnceLock<Vec<TypeLayout>> = std::sync::OnceLock::new();
    TABLE.get_or_init(table)
}

fn table() -> Vec<TypeLayout> {
    vec![
        layout!(Envelope, [protocol, kind, fingerprint, incarnation, sequence, sent_unix_ns]),
        layout!(MotorCommand, [q]),
        layout!(CommandHeader, [envelope, origin, _reserved, request_id, walk, first_step, count]),
        layout!(SampleRecord, [index, _reserved, motor, sensation]),
        layout!(
            SampleHeader,
            [
                envelope,
                command_incarnation,
                command_sequence,
                origin,
                fields,
                request_id,
                walk,
                first_step,
                executed,
                contacts,
                command_sent_unix_ns
            ]
        ),
        layout!(TruthRecord, [index, tips, tip_mm]),
        layout!(TruthHeader, [envelope, command_sequence, origin, tips, request_id, first_step, executed]),
        layout!(SampleAck, [envelope, body_incarnation, next_expected, durable, window, pending]),
        layout!(MapChange, [kind, set, other, count, value, data]),
        layout!(MapHeader, [envelope, ingested_batches, samples, contacts, members, kernel_sets, fields, delta]),
        layout!(SnapshotRequest, [envelope, request_id, first_part, parts_wanted, requester_pid, _reserved]),
        layout!(
            SnapshotHeader,
            [
                envelope,
                request_id,
                part,
                parts,
                as_of_feed_sequence,
                ingested_batches,
                samples,
                contacts,
                members,
                kernel_sets,
                fields,
                delta,
                records,
                exploration_complete,
                _reserved
            ]
        ),
        layout!(Goal, [envelope, request_id, kind, start_set, goal_set, fields, sensation]),
        layout!(PlanStep, [kernel, contact, goal_distance, _reserved, q]),
        layout!(
            PlanResultHeader,
            [
                envelope,
                request_id,
                status,
                start_set,
                goal_set,
                variant,
                neighbors,
                route_sets,
                route_rho,
                max_motor_jump,
                contact_fraction,
                final_sensation_distance,
                map_kernel_sets,
                recoveries,
                map_members,
                plan_ns,
                first_command_ns,
                execute_ns,
                command_incarnation,
                command_sequence
            ]
        ),
        layout!(Counter, [name, value]),
        layout!(Status, [envelope, pid, state, counters_used, _reserved, started_unix_ns, counters]),
        layout!(WorldChange, [envelope, request_id, len, _reserved, text]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_covers_each_type_whole_and_in_order() {
        let all = layouts();
        assert_eq!(all.len(), 18);
        let mut names: Vec<&str> = all.iter().map(|t| t.type_name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "type names are unique");
        for t in all {
            assert!(t.type_name.starts_with("sm::"), "{}", t.type_name);
            // Fields in order, back to back, filling the type: no padding anywhere (the
            // `_reserved` fields fill it), so every byte of a wire value is a field's and the
            // byte view `decode` reads is fully initialised.
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(f.offset, end, "{}.{}: a gap or an overlap", t.type_name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{}: fields end at {end} of {}", t.type_name, t.size);
        }
        let sample = all.iter().find(|t| t.type_name == "sm::SampleRecord").unwrap();
        let motor = FieldLayout { name: "motor", offset: 8, size: 24, element: "f32", shape: vec![6] };
        assert_eq!(sample.fields[2], motor);
        let truth = all.iter().find(|t| t.type_name == "sm::TruthRecord").unwrap();
        assert_eq!(truth.fields.last().unwrap().shape, vec![2, 3]);
        let status = all.iter().find(|t| t.type_name == "sm::Status").unwrap();
        let counters = status.fields.last().unwrap();
        assert_eq!((counters.element, counters.shape.clone()), ("sm::Counter", vec![MAX_COUNTERS]));
        assert_eq!(sample.size, 8 + 24 + 4 * crate::config::MAX_FIELDS);
    }
}
