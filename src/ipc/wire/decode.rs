//! Wire values as bytes and back, and any wire value as JSON, read through the layout table
//! (`layout.rs`): one decoder for every type, used by `sm-tap echo`, the recorder's JSON
//! channels and the exporter, so that what a person reads is what crossed the wire.
//!
//! Every wire type is plain numbers laid out without padding (the layout table's test checks it),
//! so its bytes are all initialised and any bytes of the right length are a valid value.

use serde_json::{json, Map, Value};

use super::*;

/// A wire type: `#[repr(C)]`, numbers only, no padding (see the layout table's test).
pub trait WireValue: Copy + 'static {
    /// The `sm::` name iceoryx2 and the layout table know it by.
    const TYPE_NAME: &'static str;
}

macro_rules! wire_values {
    ($($t:ident),*) => { $(impl WireValue for $t { const TYPE_NAME: &'static str = concat!("sm::", stringify!($t)); })* };
}
wire_values!(
    Envelope,
    MotorCommand,
    CommandHeader,
    SampleRecord,
    SampleHeader,
    TruthRecord,
    TruthHeader,
    SampleAck,
    MapChange,
    MapHeader,
    SnapshotRequest,
    SnapshotHeader,
    Goal,
    PlanStep,
    PlanResultHeader,
    Counter,
    Status,
    WorldChange
);

/// The bytes of a slice of wire values, as they lie in shared memory.
pub fn bytes_of<T: WireValue>(values: &[T]) -> &[u8] {
    // SAFETY: a wire value has no padding (the layout table's test), so all its bytes are
    // initialised; the slice is borrowed for the result's lifetime.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values)) }
}

/// Wire values from bytes (a whole number of them), or `None` if the length does not divide.
pub fn values_from<T: WireValue>(bytes: &[u8]) -> Option<Vec<T>> {
    let size = std::mem::size_of::<T>();
    if size == 0 || !bytes.len().is_multiple_of(size) {
        return None;
    }
    let values = bytes
        .chunks_exact(size)
        // SAFETY: the chunk has size_of::<T>() bytes, and every bit pattern is a valid wire value
        // (numbers only); read_unaligned takes no alignment.
        .map(|chunk| unsafe { std::ptr::read_unaligned(chunk.as_ptr().cast::<T>()) })
        .collect();
    Some(values)
}

/// The envelope a header (or single payload) starts with; the default if the bytes are too few.
pub fn envelope_of(header: &[u8]) -> Envelope {
    let size = std::mem::size_of::<Envelope>();
    header.get(..size).and_then(values_from::<Envelope>).and_then(|v| v.first().copied()).unwrap_or_default()
}

/// One value as JSON: an object of its fields, arrays for arrays, nested objects for nested wire
/// types, and byte arrays (a counter's name) as text up to the first NUL.
pub fn to_json<T: WireValue>(value: &T) -> Value {
    let table = layouts();
    decode(table, T::TYPE_NAME, bytes_of(std::slice::from_ref(value)))
}

/// A slice message as JSON: `{"header": ..., "records": [...]}`.
pub fn message_json<H: WireValue, T: WireValue>(header: &H, records: &[T]) -> Value {
    let table = layouts();
    let records: Vec<Value> = bytes_of(records)
        .chunks_exact(std::mem::size_of::<T>().max(1))
        .map(|bytes| decode(table, T::TYPE_NAME, bytes))
        .collect();
    json!({ "header": decode(table, H::TYPE_NAME, bytes_of(std::slice::from_ref(header))), "records": records })
}

/// The value of type `type_name` in `bytes` (its size), through the layout table.
pub fn decode(table: &[TypeLayout], type_name: &str, bytes: &[u8]) -> Value {
    let Some(layout) = table.iter().find(|t| t.type_name == type_name) else {
        return Value::Null;
    };
    let mut out = Map::new();
    for f in &layout.fields {
        let Some(field) = bytes.get(f.offset..f.offset + f.size) else {
            return Value::Null;
        };
        out.insert(f.name.to_string(), field_json(table, f.element, &f.shape, field));
    }
    Value::Object(out)
}

fn field_json(table: &[TypeLayout], element: &str, shape: &[usize], bytes: &[u8]) -> Value {
    if element == "u8" && shape.len() == 1 {
        let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
        return Value::String(String::from_utf8_lossy(&bytes[..end]).into_owned());
    }
    match shape.split_first() {
        Some((&n, inner)) => {
            let step = bytes.len() / n.max(1);
            Value::Array((0..n).map(|i| field_json(table, element, inner, &bytes[i * step..(i + 1) * step])).collect())
        }
        None => scalar_json(table, element, bytes),
    }
}

fn scalar_json(table: &[TypeLayout], element: &str, b: &[u8]) -> Value {
    match element {
        "u8" => json!(b.first().copied().unwrap_or(0)),
        "u32" => json!(u32::from_ne_bytes(take(b))),
        "u64" => json!(u64::from_ne_bytes(take(b))),
        "f32" => json!(f32::from_ne_bytes(take(b))),
        "f64" => json!(f64::from_ne_bytes(take(b))),
        nested => decode(table, nested, b),
    }
}

/// The first `N` bytes (zeros past the end; the table's sizes make that never happen).
fn take<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut out = [0u8; N];
    let n = b.len().min(N);
    out[..n].copy_from_slice(&b[..n]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_batch_decodes_field_by_field_and_round_trips_through_bytes() {
        let mut record = SampleRecord { index: 7, ..SampleRecord::default() };
        record.motor = [0.5, -1.0, 2.0, 0.0, 0.25, -3.0];
        record.sensation[0] = 0.75;
        let header = SampleHeader {
            envelope: Envelope::new(Kind::Samples, 0xfeed, 3, 41),
            fields: 20,
            executed: 64,
            ..Default::default()
        };
        let json = message_json(&header, &[record, record]);
        assert_eq!(json["header"]["envelope"]["sequence"], 41);
        assert_eq!(json["header"]["envelope"]["fingerprint"], 0xfeed);
        assert_eq!(json["header"]["executed"], 64);
        assert_eq!(json["records"].as_array().unwrap().len(), 2);
        assert_eq!(json["records"][1]["index"], 7);
        assert_eq!(json["records"][0]["motor"][5], -3.0);
        assert_eq!(json["records"][0]["sensation"][0], 0.75);
        assert_eq!(json["records"][0]["sensation"].as_array().unwrap().len(), crate::config::MAX_FIELDS);

        let back: Vec<SampleRecord> = values_from(bytes_of(&[record, record])).unwrap();
        assert_eq!(back, vec![record, record]);
        assert!(values_from::<SampleRecord>(&bytes_of(&[record])[1..]).is_none());
    }

    #[test]
    fn nested_arrays_and_counter_names_decode() {
        let truth = TruthRecord { index: 2, tips: 2, tip_mm: [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]] };
        assert_eq!(to_json(&truth)["tip_mm"][1][2], 6.0);
        let mut status = Status::default();
        status.set_counters(&[("samples", 5), ("lost", 0)]);
        let json = to_json(&status);
        assert_eq!(json["counters"][0]["name"], "samples");
        assert_eq!(json["counters"][0]["value"], 5);
        assert_eq!(json["counters"].as_array().unwrap().len(), MAX_COUNTERS);
    }
}
