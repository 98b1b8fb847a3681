//! Checking a sample batch of the body's stream before it enters the map: its shape against its
//! header and the scenario (malformed), its values (non-finite), and their ranges (joint angles
//! on the motor torus, sensations of `exp(-gain · d / size)` in [0, 1]). A refused batch keeps
//! its place in the stream and is counted in the ledger by its [`Refusal`].

use crate::ipc::wire::{SampleHeader, SampleRecord};

/// The most commands one batch may say it executed (the planner's batches hold at most a walk's
/// `explore.batch_steps`, far below): a larger count is not a batch the body made.
pub const MAX_EXECUTED: u64 = 1 << 24;

/// Joint angles travel wrapped to [-π, π); a little more is allowed for rounding to f32.
const ANGLE_LIMIT_RAD: f32 = std::f32::consts::PI + 1e-3;

/// Why a batch of the stream was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Widths or counts that disagree with the header or the scenario.
    Malformed,
    /// A NaN or an infinity among the values.
    NonFinite,
    /// A joint angle off the torus or a sensation outside [0, 1].
    OutOfRange,
    /// Babbling the map already holds: the batch starts before the walk position already
    /// ingested (the same motor commands executed again after a restart).
    Duplicate,
}

impl Refusal {
    pub const ALL: [Refusal; 4] = [Refusal::Malformed, Refusal::NonFinite, Refusal::OutOfRange, Refusal::Duplicate];

    /// The reason's name in statuses and `metrics.json`.
    pub fn name(self) -> &'static str {
        match self {
            Refusal::Malformed => "malformed",
            Refusal::NonFinite => "non_finite",
            Refusal::OutOfRange => "out_of_range",
            Refusal::Duplicate => "duplicate",
        }
    }
}

/// Checks one batch (`fields`: the scenario's sensation values per contact); the first reason
/// found, in the order malformed, non-finite, out of range.
pub fn check_batch(h: &SampleHeader, payload: &[SampleRecord], fields: usize) -> Result<(), Refusal> {
    if h.fields as usize != fields
        || fields > crate::config::MAX_FIELDS
        || h.contacts != payload.len() as u64
        || h.executed > MAX_EXECUTED
        || h.contacts > h.executed
        || payload.iter().any(|r| r.index as u64 >= h.executed)
    {
        return Err(Refusal::Malformed);
    }
    let finite = |r: &SampleRecord| r.motor.iter().chain(&r.sensation[..fields]).all(|v| v.is_finite());
    if !payload.iter().all(finite) {
        return Err(Refusal::NonFinite);
    }
    let in_range = |r: &SampleRecord| {
        r.motor.iter().all(|q| q.abs() <= ANGLE_LIMIT_RAD)
            && r.sensation[..fields].iter().all(|s| (0.0..=1.0).contains(s))
    };
    if !payload.iter().all(in_range) {
        return Err(Refusal::OutOfRange);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const FIELDS: usize = 20;

    fn batch(records: usize, executed: u64) -> (SampleHeader, Vec<SampleRecord>) {
        let h = SampleHeader { fields: FIELDS as u32, executed, contacts: records as u64, ..Default::default() };
        let payload = (0..records)
            .map(|i| {
                let mut r =
                    SampleRecord { index: i as u32, motor: [0.5, -3.0, 3.1, 0.0, 1.0, -1.0], ..Default::default() };
                r.sensation[..FIELDS].iter_mut().enumerate().for_each(|(k, s)| *s = k as f32 / FIELDS as f32);
                r
            })
            .collect();
        (h, payload)
    }

    #[test]
    fn a_batch_as_the_body_makes_it_passes() {
        let (h, p) = batch(5, 512);
        assert_eq!(check_batch(&h, &p, FIELDS), Ok(()));
        let (h, p) = batch(0, 512);
        assert_eq!(check_batch(&h, &p, FIELDS), Ok(()));
    }

    #[test]
    fn each_defect_is_refused_for_its_reason() {
        type Spoil = Box<dyn Fn(&mut SampleHeader, &mut Vec<SampleRecord>)>;
        let cases: Vec<(&str, Spoil, Refusal)> = vec![
            ("fields", Box::new(|h, _| h.fields = 12), Refusal::Malformed),
            ("contacts", Box::new(|h, _| h.contacts = 4), Refusal::Malformed),
            ("index", Box::new(|_, p| p[2].index = 512), Refusal::Malformed),
            ("huge executed", Box::new(|h, _| h.executed = u64::MAX), Refusal::Malformed),
            ("more contacts than samples", Box::new(|h, _| h.executed = 4), Refusal::Malformed),
            ("nan angle", Box::new(|_, p| p[1].motor[3] = f32::NAN), Refusal::NonFinite),
            ("infinite sensation", Box::new(|_, p| p[4].sensation[7] = f32::INFINITY), Refusal::NonFinite),
            ("angle off the torus", Box::new(|_, p| p[0].motor[0] = 4.0), Refusal::OutOfRange),
            ("negative sensation", Box::new(|_, p| p[3].sensation[0] = -0.5), Refusal::OutOfRange),
            ("sensation above 1", Box::new(|_, p| p[3].sensation[FIELDS - 1] = 1.5), Refusal::OutOfRange),
        ];
        for (what, spoil, reason) in cases {
            let (mut h, mut p) = batch(5, 512);
            spoil(&mut h, &mut p);
            assert_eq!(check_batch(&h, &p, FIELDS), Err(reason), "{what}");
        }
        // Values past the scenario's fields are not the batch's: they are not looked at.
        let (h, mut p) = batch(5, 512);
        p[0].sensation[FIELDS] = f32::NAN;
        assert_eq!(check_batch(&h, &p, FIELDS), Ok(()));
    }

    fn valid_batch() -> impl Strategy<Value = (SampleHeader, Vec<SampleRecord>)> {
        let record = (
            prop::array::uniform6(-std::f32::consts::PI..std::f32::consts::PI),
            prop::collection::vec(0.0f32..=1.0, FIELDS),
        );
        (1u64..4096, prop::collection::vec(record, 0..12)).prop_map(|(extra, records)| {
            let executed = records.len() as u64 + extra;
            let payload: Vec<SampleRecord> = records
                .iter()
                .enumerate()
                .map(|(i, (motor, s))| {
                    let mut r =
                        SampleRecord { index: (i as u64 * executed / 12) as u32, motor: *motor, ..Default::default() };
                    r.sensation[..FIELDS].copy_from_slice(s);
                    r
                })
                .collect();
            let h =
                SampleHeader { fields: FIELDS as u32, executed, contacts: payload.len() as u64, ..Default::default() };
            (h, payload)
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, rng_seed: proptest::test_runner::RngSeed::Fixed(17), ..ProptestConfig::default() })]

        /// Any batch the body could make passes; one spoiled value anywhere is refused for its
        /// reason.
        #[test]
        fn one_bad_value_anywhere_is_refused_for_its_reason(
            (h, p) in valid_batch(),
            at in any::<prop::sample::Index>(),
            joint in 0usize..6,
            field in 0usize..FIELDS,
            spoil in 0usize..6,
        ) {
            prop_assert_eq!(check_batch(&h, &p, FIELDS), Ok(()));
            prop_assume!(!p.is_empty());
            let mut p = p;
            let i = at.index(p.len());
            let (value, in_motor, reason) = [
                (f32::NAN, true, Refusal::NonFinite),
                (f32::NEG_INFINITY, false, Refusal::NonFinite),
                (3.2, true, Refusal::OutOfRange),
                (-1e30, true, Refusal::OutOfRange),
                (1.0001, false, Refusal::OutOfRange),
                (-1e-6, false, Refusal::OutOfRange),
            ][spoil];
            if in_motor { p[i].motor[joint] = value } else { p[i].sensation[field] = value }
            prop_assert_eq!(check_batch(&h, &p, FIELDS), Err(reason));
        }

        /// Whatever the header and the values, the check answers (never a panic), and passes
        /// nothing with a non-finite value in it.
        #[test]
        fn any_bytes_get_an_answer(
            records in prop::collection::vec((any::<u32>(), prop::array::uniform6(any::<f32>()), prop::collection::vec(any::<f32>(), FIELDS)), 0..8),
            executed in prop_oneof![0u64..16, Just(u64::MAX), any::<u64>()],
            fields in prop_oneof![Just(FIELDS as u32), any::<u32>()],
            contacts in any::<u64>(),
        ) {
            let h = SampleHeader { fields, executed, contacts, ..Default::default() };
            let p: Vec<SampleRecord> = records.iter().map(|(index, motor, s)| {
                let mut r = SampleRecord { index: *index, motor: *motor, ..Default::default() };
                r.sensation[..FIELDS].copy_from_slice(s);
                r
            }).collect();
            let passed = check_batch(&h, &p, FIELDS).is_ok();
            let finite = p.iter().all(|r| r.motor.iter().chain(&r.sensation[..FIELDS]).all(|v| v.is_finite()));
            prop_assert!(!passed || finite);
        }
    }
}
