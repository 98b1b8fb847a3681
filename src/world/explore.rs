//! Babbling executed by the world: the walks of Eq. 9 ([`crate::babble::Walk`]) run through the
//! body, keeping the contact samples (motor configuration + sensation) in arrival order.
//!
//! The hot path fuses the walk with the body's kinematics and runs [`LANES`] walks in lock step,
//! one per vector lane. Each joint's sine and cosine are updated incrementally (a rotation by the
//! step μ, with sin μ and cos μ from short series), resynchronised exactly every
//! [`RESYNC_STEPS`] steps and after any large step. A pose that might touch is re-evaluated with
//! exact trigonometry, so which samples are contacts, and their sensations, do not depend on the
//! approximation. Groups of walks are split over threads and merged in walk order: the result is
//! the same for a given seed whatever the thread count.

use std::f64::consts::PI;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::babble::Walk;
use crate::config::ExploreSpec;
use crate::contacts::Contacts;
use crate::lanes::{F64s, LANES};
use crate::motor::{wrap_angle, Motor, JOINTS};
use crate::rng::{LaneRngs, Ziggurat};
use crate::world::body::{Body, TrigLanes};
use crate::world::schedule::BodySchedule;

/// Exact sin/cos recomputation period of the incremental update. Between two, the pose error
/// grows by at most ~1e-11 (relative) a step: 256 steps stay far inside [`NEAR_SKIN_MARGIN_MM`].
pub const RESYNC_STEPS: u64 = 256;

/// A step larger than this (rad, on any joint of any lane) is followed by an exact
/// recomputation: [`small_sin_cos`] is accurate to ~1e-11 up to here, and a large `explore.sigma`
/// (up to π) would otherwise leave its range. The body process (`process::body`) uses it too.
pub(crate) const LARGE_STEP_RAD: f64 = 0.5;

/// A pose within this distance of the skin (mm) is re-evaluated exactly (here and in the body
/// process, `process::body`).
pub(crate) const NEAR_SKIN_MARGIN_MM: f64 = 1e-3;

/// sin μ and cos μ by their series (|μ| ≲ 1: errors below 1e-7; typical steps 1e-15).
#[inline(always)]
pub fn small_sin_cos(mu: f64) -> (f64, f64) {
    // Horner form in μ² with the reciprocal factorials precomputed (a division per term would
    // dominate the hot loop).
    const S3: f64 = -1.0 / 6.0;
    const S5: f64 = 1.0 / 120.0;
    const S7: f64 = -1.0 / 5040.0;
    const S9: f64 = 1.0 / 362_880.0;
    const C2: f64 = -1.0 / 2.0;
    const C4: f64 = 1.0 / 24.0;
    const C6: f64 = -1.0 / 720.0;
    const C8: f64 = 1.0 / 40_320.0;
    const C10: f64 = -1.0 / 3_628_800.0;
    let m2 = mu * mu;
    let sin = mu * (1.0 + m2 * (S3 + m2 * (S5 + m2 * (S7 + m2 * S9))));
    let cos = 1.0 + m2 * (C2 + m2 * (C4 + m2 * (C6 + m2 * (C8 + m2 * C10))));
    (sin, cos)
}

/// [`small_sin_cos`] of [`LANES`] values (the same operations: bit-identical lane by lane).
#[inline(always)]
fn small_sin_cos_lanes(mu: F64s) -> (F64s, F64s) {
    let mut s = F64s::default();
    let mut c = F64s::default();
    for l in 0..LANES {
        (s.0[l], c.0[l]) = small_sin_cos(mu.0[l]);
    }
    (s, c)
}

/// Contacts per chunk handed on while a walk is still running.
const CHUNK_CONTACTS: usize = 8192;

/// Runs up to [`LANES`] walks (`walks`, consecutive) through the body in lock step, one walk per
/// lane, appending lane l's contacts to `outs[l]` and handing full chunks to `emit(l, chunk)`.
///
/// Each lane performs exactly the operations of a walk run alone (its own generator, the same
/// draws in the same order, the same incremental sine/cosine and kinematics arithmetic), so the
/// contacts of a walk do not depend on which walks share its steps; the lanes only let the
/// compiler use vector instructions. Lanes beyond `walks.len()` repeat the last walk and are
/// discarded.
///
/// # Safety
/// `AVX2` only where the processor has AVX2.
#[inline(always)]
unsafe fn run_walks_lanes<const AVX2: bool>(
    world: &BodySchedule,
    seed: u64,
    walks: &[u64],
    spec: &ExploreSpec,
    outs: &mut [Contacts],
    progress: &AtomicU64,
    emit: &mut dyn FnMut(usize, &mut Contacts),
) {
    let active = walks.len();
    assert!((1..=LANES).contains(&active) && outs.len() >= active);
    let walkers: [Walk; LANES] = std::array::from_fn(|l| Walk::new(seed, walks[l.min(active - 1)], spec));
    let mut rngs = LaneRngs::new(&std::array::from_fn(|l| walkers[l].rng.clone()));
    let zig = Ziggurat::get();
    let mut q = [F64s::default(); JOINTS];
    for (l, w) in walkers.iter().enumerate() {
        for p in 0..JOINTS {
            q[p].0[l] = w.q[p];
        }
    }
    let sigma_rad = spec.sigma_rad;
    let mut trig = TrigLanes::of(&q);
    let mut sensation = vec![0f32; world.fields()];
    let base_index: [u64; LANES] = std::array::from_fn(|l| walks[l.min(active - 1)] * spec.steps);
    // The form of each body's fingertips (one on the tool axis, a symmetric pair, other).
    let forms: Vec<TipForm> = (0..world.len())
        .map(|b| (world.body(b).single_axis_tip_mm(), world.body(b).symmetric_pair_tips_mm()))
        .collect();
    // One tip on the tool axis does not move with q6: its sine and cosine wait for the resync.
    let spin_matters = forms.iter().any(|(axis_tip, _)| axis_tip.is_none());
    // The body of each lane's sample (a scheduled change may fall inside a walk, and lanes run
    // different walks): `groups` holds each body in force with its lanes, recomputed at the
    // step `next_switch` where some lane meets a change.
    let mut lane_body = [0usize; LANES];
    let mut groups: Vec<(usize, u32)> = Vec::with_capacity(LANES);
    let mut next_switch = 0u64;
    let (pi, two_pi) = (F64s::splat(PI), F64s::splat(2.0 * PI));
    let mut since_report = 0u64;
    for step in 0..spec.steps {
        if step > 0 {
            let mut mu = [F64s::default(); JOINTS];
            for m in mu.iter_mut() {
                #[cfg(target_arch = "x86_64")]
                let draw = if AVX2 {
                    // SAFETY: `AVX2` is true only where the processor has AVX2 (this function's
                    // contract).
                    unsafe { rngs.normals_avx2(zig) }
                } else {
                    rngs.normals(zig)
                };
                #[cfg(not(target_arch = "x86_64"))]
                let draw = rngs.normals(zig);
                *m = draw * sigma_rad;
            }
            // The extremes over joints, tested once a step (a lane test per joint costs more).
            let (mut lowest, mut highest) = (F64s::splat(f64::INFINITY), F64s::splat(f64::NEG_INFINITY));
            let mut largest_step = F64s::default();
            let mut sum = [F64s::default(); JOINTS];
            for p in 0..JOINTS {
                largest_step = largest_step.max(mu[p].abs());
                // wrap_angle's fast path; a lane it does not settle takes the exact one below.
                let x = q[p] + mu[p];
                sum[p] = x;
                let y = x.ge(pi).select(x - two_pi, x);
                let y = y.lt(-pi).select(y + two_pi, y);
                (lowest, highest) = (lowest.min(y), highest.max(y));
                q[p] = y;
                if p < JOINTS - 1 || spin_matters {
                    let (s, c) = small_sin_cos_lanes(mu[p]);
                    let (c0, s0) = (trig.cos[p], trig.sin[p]);
                    trig.cos[p] = c0 * c - s0 * s;
                    trig.sin[p] = s0 * c + c0 * s;
                }
            }
            if lowest.lt(-pi).bits() | highest.ge(pi).bits() != 0 {
                // Only reached from a sum outside [-3π, 3π) (or not finite).
                for p in 0..JOINTS {
                    for l in 0..LANES {
                        if !(-PI..PI).contains(&q[p].0[l]) {
                            q[p].0[l] = wrap_angle(sum[p].0[l]);
                        }
                    }
                }
            }
            if step % RESYNC_STEPS == 0 || largest_step.gt(F64s::splat(LARGE_STEP_RAD)).bits() != 0 {
                trig = TrigLanes::of(&q);
            }
        }
        if step == next_switch {
            next_switch = u64::MAX;
            groups.clear();
            for l in 0..active {
                let position = base_index[l] + step;
                let b = world.index_at(position);
                lane_body[l] = b;
                let next = world.next_change_after(position);
                if next != u64::MAX {
                    next_switch = next_switch.min(next - base_index[l]);
                }
                match groups.iter_mut().find(|g| g.0 == b) {
                    Some(g) => g.1 |= 1 << l,
                    None => groups.push((b, 1 << l)),
                }
            }
        }
        // Cheap test on the approximate poses; exact evaluation only near the skin.
        let mut maybe = match groups.as_slice() {
            [(b, _)] => near_skin_mask(world.body(*b), forms[*b], &trig),
            _ => groups.iter().fold(0, |m, &(b, lanes)| m | (near_skin_mask(world.body(b), forms[b], &trig) & lanes)),
        };
        maybe &= (1u32 << active) - 1;
        while maybe != 0 {
            let l = maybe.trailing_zeros() as usize;
            maybe &= maybe - 1;
            let ql: Motor = std::array::from_fn(|p| q[p].0[l]);
            if world.body(lane_body[l]).sense(&ql, &mut sensation) {
                outs[l].push(ql.map(|v| v as f32), &sensation, base_index[l] + step);
                if outs[l].len() >= CHUNK_CONTACTS {
                    emit(l, &mut outs[l]);
                }
            }
        }
        since_report += active as u64;
        if since_report >= 1 << 16 {
            progress.fetch_add(since_report, Ordering::Relaxed);
            since_report = 0;
        }
    }
    progress.fetch_add(since_report, Ordering::Relaxed);
    for (l, out) in outs.iter_mut().enumerate().take(active) {
        emit(l, out);
    }
}

/// The form of a body's fingertips: one on the tool axis (its z), a symmetric pair (z, half the
/// spacing), or neither.
type TipForm = (Option<f64>, Option<(f64, f64)>);

/// Which lanes' poses might touch `body` (bit l: lane l), `form` its fingertips' form.
#[inline(always)]
fn near_skin_mask(body: &Body, form: TipForm, trig: &TrigLanes) -> u32 {
    match form {
        (Some(z_mm), _) => body.near_skin_lanes(&body.axis_point_in_base_lanes(trig, z_mm), NEAR_SKIN_MARGIN_MM),
        (None, Some((z_mm, half_mm))) => {
            // Two tips m ± (spacing/2)·x: both must be near.
            let m = body.axis_point_in_base_lanes(trig, z_mm);
            let e = body.tool_x_axis_in_base_lanes(trig);
            let a = [m[0] + e[0] * half_mm, m[1] + e[1] * half_mm, m[2] + e[2] * half_mm];
            let b = [m[0] - e[0] * half_mm, m[1] - e[1] * half_mm, m[2] - e[2] * half_mm];
            body.near_skin_lanes(&a, NEAR_SKIN_MARGIN_MM) & body.near_skin_lanes(&b, NEAR_SKIN_MARGIN_MM)
        }
        (None, None) => {
            let mut mask = 0u32;
            for l in 0..LANES {
                let tips = body.tips_trig(&trig.lane(l));
                if tips.tips().iter().all(|tip| body.near_skin(tip, NEAR_SKIN_MARGIN_MM)) {
                    mask |= 1 << l;
                }
            }
            mask
        }
    }
}

/// [`run_walks_lanes`] compiled for AVX2 (four f64 lanes per instruction).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_walks_avx2(
    world: &BodySchedule,
    seed: u64,
    walks: &[u64],
    spec: &ExploreSpec,
    outs: &mut [Contacts],
    progress: &AtomicU64,
    emit: &mut dyn FnMut(usize, &mut Contacts),
) {
    // SAFETY: this function is compiled for AVX2 and FMA and runs only where they are present.
    unsafe { run_walks_lanes::<true>(world, seed, walks, spec, outs, progress, emit) }
}

/// Runs `walks` (at most [`LANES`], consecutive) in lock step with the best instructions this
/// processor has; the result does not depend on which are used (no fused multiply-adds: the
/// compiler does not contract, so every lane rounds as scalar code does).
fn run_walks(
    world: &BodySchedule,
    seed: u64,
    walks: &[u64],
    spec: &ExploreSpec,
    outs: &mut [Contacts],
    progress: &AtomicU64,
    emit: &mut dyn FnMut(usize, &mut Contacts),
) {
    #[cfg(target_arch = "x86_64")]
    if crate::isa::isa() >= crate::isa::Isa::Avx2 {
        // SAFETY: the processor has AVX2 and FMA (`isa` checked both): the dispatch.
        return unsafe { run_walks_avx2(world, seed, walks, spec, outs, progress, emit) };
    }
    // SAFETY: `AVX2` is false: no AVX2 instruction is used.
    unsafe { run_walks_lanes::<false>(world, seed, walks, spec, outs, progress, emit) }
}

/// Explores with `threads` threads; `progress` counts motor samples done.
pub fn explore(body: &Body, seed: u64, spec: &ExploreSpec, threads: usize, progress: &AtomicU64) -> Contacts {
    explore_world(&BodySchedule::single(body.clone()), seed, spec, threads, progress)
}

/// [`explore`] in a world that changes: each sample is executed by the body in force at its
/// position ([`BodySchedule::body_at`]), whatever the thread count.
pub fn explore_world(
    world: &BodySchedule,
    seed: u64,
    spec: &ExploreSpec,
    threads: usize,
    progress: &AtomicU64,
) -> Contacts {
    let mut all = Contacts::new(world.fields());
    explore_each_world(world, seed, spec, threads, progress, |_, mut chunk, _| all.append(&mut chunk));
    all
}

/// [`explore_each_world`] with one body for the whole run.
pub fn explore_each(
    body: &Body,
    seed: u64,
    spec: &ExploreSpec,
    threads: usize,
    progress: &AtomicU64,
    sink: impl FnMut(u64, Contacts, bool),
) {
    explore_each_world(&BodySchedule::single(body.clone()), seed, spec, threads, progress, sink)
}

/// Explores with `threads` threads and hands the contacts to `sink` in arrival order (walk by
/// walk, chunk by chunk, on the calling thread), so that a consumer such as the online mapper
/// sees the order of the experience while memory holds only what is in flight: the walk being
/// consumed streams through, walks that finish early wait whole. `sink(walk, chunk, last)`.
/// Each sample is executed by the body in force at its position.
pub fn explore_each_world(
    world: &BodySchedule,
    seed: u64,
    spec: &ExploreSpec,
    threads: usize,
    progress: &AtomicU64,
    mut sink: impl FnMut(u64, Contacts, bool),
) {
    let threads = threads.clamp(1, spec.walks.div_ceil(LANES as u64).max(1) as usize);
    let next = AtomicU64::new(0);
    // One worker: groups of up to LANES consecutive walks, run in lock step, until none is left;
    // every chunk goes to `sender` as (walk, chunk, last chunk of the walk).
    let work = |sender: crossbeam_channel::Sender<(u64, Contacts, bool)>| loop {
        let first = next.fetch_add(LANES as u64, Ordering::Relaxed);
        if first >= spec.walks {
            break;
        }
        let walks: Vec<u64> = (first..spec.walks.min(first + LANES as u64)).collect();
        let mut outs: Vec<Contacts> = walks.iter().map(|_| Contacts::new(world.fields())).collect();
        let mut open = true;
        let mut emit = |l: usize, c: &mut Contacts| {
            if open && !c.is_empty() {
                open = sender.send((walks[l], std::mem::replace(c, Contacts::new(world.fields())), false)).is_ok();
            }
        };
        run_walks(world, seed, &walks, spec, &mut outs, progress, &mut emit);
        if !open || walks.iter().any(|&w| sender.send((w, Contacts::new(world.fields()), true)).is_err()) {
            break;
        }
    };
    // Not `threads::on_threads`: there the caller is worker 0 and results come back at the end,
    // but here the caller is the consumer, handing chunks to `sink` in walk order while the
    // workers run (memory holds only what is in flight). The policy is the same: named threads
    // `explore-{t}`, a worker panic resumed on the caller, and a thread that cannot be spawned
    // leaves its walks to the others (the walks are claimed from a shared counter, so the result
    // does not change); if none can be spawned, the caller explores first and consumes after.
    std::thread::scope(|scope| {
        let work = &work;
        let (sender, receiver) = crossbeam_channel::bounded::<(u64, Contacts, bool)>(4 * threads);
        let handles: Vec<_> = (0..threads)
            .filter_map(|t| {
                let sender = sender.clone();
                std::thread::Builder::new().name(format!("explore-{t}")).spawn_scoped(scope, move || work(sender)).ok()
            })
            .collect();
        drop(sender);
        if handles.is_empty() {
            let (sender, receiver) = crossbeam_channel::unbounded();
            work(sender);
            deliver_in_walk_order(world.fields(), receiver, &mut sink);
        } else {
            deliver_in_walk_order(world.fields(), receiver, &mut sink);
        }
        for h in handles {
            if let Err(panic) = h.join() {
                std::panic::resume_unwind(panic);
            }
        }
    });
}

/// Hands the chunks arriving on `receiver` to `sink` in walk order: the walk due streams through;
/// chunks of later walks wait in order.
fn deliver_in_walk_order(
    fields: usize,
    receiver: crossbeam_channel::Receiver<(u64, Contacts, bool)>,
    sink: &mut impl FnMut(u64, Contacts, bool),
) {
    let mut waiting: std::collections::BTreeMap<u64, (Vec<Contacts>, bool)> = std::collections::BTreeMap::new();
    let mut due = 0u64;
    for (walk, chunk, last) in receiver.iter() {
        if walk == due {
            sink(walk, chunk, last);
            if last {
                due += 1;
                // Deliver walks that already finished, and the start of the next one.
                while let Some((chunks, finished)) = waiting.remove(&due) {
                    let n = chunks.len();
                    for (i, c) in chunks.into_iter().enumerate() {
                        sink(due, c, finished && i + 1 == n);
                    }
                    if finished {
                        if n == 0 {
                            sink(due, Contacts::new(fields), true);
                        }
                        due += 1;
                    } else {
                        break;
                    }
                }
            }
        } else {
            let entry = waiting.entry(walk).or_insert_with(|| (Vec::new(), false));
            if last {
                entry.1 = true;
            } else {
                entry.0.push(chunk);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn series_match_sin_cos() {
        for i in -100..=100 {
            let mu = i as f64 * 0.006;
            let (s, c) = small_sin_cos(mu);
            assert!((s - mu.sin()).abs() < 1e-9 && (c - mu.cos()).abs() < 1e-9, "{mu}");
        }
    }

    /// The reference: every configuration of the plain walks through `Body::sense`.
    fn plain_walk_contacts(body: &Body, seed: u64, spec: &ExploreSpec) -> Contacts {
        plain_walk_contacts_world(&BodySchedule::single(body.clone()), seed, spec)
    }

    /// The same in a changing world: each sample through the body in force at its position.
    fn plain_walk_contacts_world(world: &BodySchedule, seed: u64, spec: &ExploreSpec) -> Contacts {
        let mut slow = Contacts::new(world.fields());
        let mut s = vec![0f32; world.fields()];
        for w in 0..spec.walks {
            for (step, q) in Walk::new(seed, w, spec).enumerate() {
                if world.body_at(w * spec.steps + step as u64).sense(&q, &mut s) {
                    slow.push(q.map(|v| v as f32), &s, w * spec.steps + step as u64);
                }
            }
        }
        slow
    }

    #[test]
    fn fused_walk_equals_plain_walk() {
        // The fast path must find exactly the contacts that the plain walk through body.sense finds.
        let mut config = Config::default();
        config.explore.walks = 3;
        config.explore.steps = 200_000;
        let body = Body::new(&config);
        let fast = explore(&body, 7, &config.explore, 2, &AtomicU64::new(0));
        let slow = plain_walk_contacts(&body, 7, &config.explore);
        assert!(fast.len() > 1000, "{} contacts", fast.len());
        assert_eq!(fast, slow);
    }

    #[test]
    fn fused_walk_equals_plain_walk_with_two_tips() {
        let mut config = Config::default();
        config.fingertips = crate::config::Fingertips::Two { spacing_mm: 50.0 };
        config.explore.walks = 2;
        config.explore.steps = 1_000_000;
        let body = Body::new(&config);
        let fast = explore(&body, 5, &config.explore, 2, &AtomicU64::new(0));
        let slow = plain_walk_contacts(&body, 5, &config.explore);
        assert!(fast.len() > 100, "{} contacts", fast.len());
        assert_eq!(fast, slow);
    }

    #[test]
    fn fused_walk_equals_plain_walk_with_large_steps() {
        // σ = 2 rad: most steps leave the series' range and force an exact recomputation.
        let mut config = Config::default();
        config.explore.walks = 5;
        config.explore.steps = 400_000;
        config.explore.sigma_rad = 2.0;
        let body = Body::new(&config);
        let fast = explore(&body, 11, &config.explore, 2, &AtomicU64::new(0));
        let slow = plain_walk_contacts(&body, 11, &config.explore);
        assert!(fast.len() > 1000, "{} contacts", fast.len());
        assert_eq!(fast, slow);
    }

    #[test]
    fn deterministic_whatever_the_threads() {
        let mut config = Config::default();
        config.explore.walks = 5;
        config.explore.steps = 50_000;
        let body = Body::new(&config);
        let a = explore(&body, 3, &config.explore, 1, &AtomicU64::new(0));
        let b = explore(&body, 3, &config.explore, 2, &AtomicU64::new(0));
        let c = explore(&body, 4, &config.explore, 2, &AtomicU64::new(0));
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    fn changing(text: &str) -> Config {
        let base = "[explore]\nwalks = 5\nsteps = 200_000\n";
        Config::from_toml_str(&format!("{base}{text}"), std::path::Path::new("t.toml"), &[]).unwrap()
    }

    /// A change inside a walk: lanes of one group run different bodies at the same step; the
    /// result is the plain walk through the body in force at each position, on any thread count.
    #[test]
    fn a_changing_world_is_explored_sample_by_sample() {
        let config = changing(
            "[[changes]]\nat_samples = 290_000\nset = { \"arm.tool\" = 50.0 }\n             [[changes]]\nat_samples = 610_000\nset = { \"body.center\" = [45.0, 50.0, 100.0] }\n",
        );
        let world = BodySchedule::new(&config);
        let one = explore_world(&world, 7, &config.explore, 1, &AtomicU64::new(0));
        let two = explore_world(&world, 7, &config.explore, 2, &AtomicU64::new(0));
        let plain = plain_walk_contacts_world(&world, 7, &config.explore);
        assert!(one.len() > 1000, "{} contacts", one.len());
        assert_eq!(one, two);
        assert_eq!(one, plain);
        let unchanged = explore(&Body::new(&config), 7, &config.explore, 2, &AtomicU64::new(0));
        let before = |c: &Contacts, p: u64| c.sample_index.partition_point(|&i| i < p);
        // Identical before the first change, different after.
        assert_eq!(before(&one, 290_000), before(&unchanged, 290_000));
        assert_eq!(one.prefix(before(&one, 290_000)), unchanged.prefix(before(&unchanged, 290_000)));
        assert_ne!(one, unchanged);
    }

    /// By hand: two consecutive contacts, a field killed between them: the first still feels it,
    /// the second does not, everything else as without the change.
    #[test]
    fn a_change_applies_exactly_at_its_sample() {
        let plain = changing("");
        let reference = explore(&Body::new(&plain), 7, &plain.explore, 2, &AtomicU64::new(0));
        let fields = plain.fields();
        let k = (1..reference.len())
            .find(|&k| reference.sample_index[k] == reference.sample_index[k - 1] + 1)
            .expect("two consecutive contacts");
        let at = reference.sample_index[k];
        let row = |c: &Contacts, i: usize| c.sensation[i * fields..(i + 1) * fields].to_vec();
        let felt = row(&reference, k);
        let dead = (0..fields).max_by(|&a, &b| felt[a].total_cmp(&felt[b])).unwrap();
        let config =
            changing(&format!("[[changes]]\nat_samples = {at}\nset = {{ \"body.dead_fields\" = [{dead}] }}\n"));
        let changed = explore_world(&BodySchedule::new(&config), 7, &config.explore, 2, &AtomicU64::new(0));
        assert_eq!(changed.len(), reference.len());
        assert_eq!(changed.sample_index, reference.sample_index);
        assert_eq!(row(&changed, k - 1), row(&reference, k - 1));
        assert!(row(&changed, k - 1)[dead] > 0.0);
        let mut expected = felt.clone();
        expected[dead] = 0.0;
        assert_eq!(row(&changed, k), expected);
        for i in k..changed.len() {
            assert_eq!(changed.sensation[i * fields + dead], 0.0);
        }
    }

    /// Every build of the lock-step walks this processor runs (portable, AVX2) finds the same
    /// contacts.
    #[test]
    fn every_isa_finds_the_same_contacts() {
        use crate::isa::{available, Isa};
        for tips in [crate::config::Fingertips::One, crate::config::Fingertips::Two { spacing_mm: 50.0 }] {
            let mut config = Config { fingertips: tips, ..Config::default() };
            config.explore.steps = 300_000;
            let body = Body::new(&config);
            let world = BodySchedule::single(body.clone());
            let walks = [4u64, 5, 6];
            let run = |isa: Isa| {
                let mut outs: Vec<Contacts> = walks.iter().map(|_| Contacts::new(body.fields())).collect();
                let mut got: Vec<Contacts> = walks.iter().map(|_| Contacts::new(body.fields())).collect();
                let mut emit = |l: usize, c: &mut Contacts| got[l].append(c);
                let progress = AtomicU64::new(0);
                #[cfg(target_arch = "x86_64")]
                if isa >= Isa::Avx2 {
                    // SAFETY: `available` lists AVX2 (with FMA) only where the processor has it.
                    unsafe { run_walks_avx2(&world, 9, &walks, &config.explore, &mut outs, &progress, &mut emit) };
                    return got;
                }
                // SAFETY: `AVX2` is false: no AVX2 instruction is used.
                unsafe {
                    run_walks_lanes::<false>(&world, 9, &walks, &config.explore, &mut outs, &progress, &mut emit)
                };
                got
            };
            let portable = run(Isa::Portable);
            assert!(portable.iter().map(Contacts::len).sum::<usize>() > 100);
            for isa in available() {
                assert_eq!(run(isa), portable, "{}", isa.name());
            }
        }
    }
}
