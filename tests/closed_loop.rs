//! The planner process executes its member-path moves closed loop and practises while it has no
//! goal: the real binaries as separate processes under their own iceoryx2 prefix, the goals and
//! their results through `process::goal` (what `sm-goal` runs).

mod util;

use std::time::Duration;

use sensorimotor::config::Config;
use sensorimotor::ipc::service::Role;
use sensorimotor::ipc::wire::plan_status;
use sensorimotor::pipeline::BodyWorld;
use sensorimotor::plan::World;
use sensorimotor::process::{goal, CommonOptions};
use sensorimotor::world::Body;
use util::*;

/// A thin skin (0.5 mm): the naive planner loses contact on many hops, so moves back are met.
const SETS: &[&str] =
    &["explore.walks=4", "explore.steps=50000", "map.targets=200", "body.skin=0.5", "plan.practice_moves=6"];

/// Practice after the babbling, counted; then goals whose results hold every command executed —
/// each one's contact as the body feels it, a contact loss followed by the move back over the
/// configuration just felt —, the planner's counters adding up to them.
#[test]
fn the_planner_moves_back_on_a_lost_contact_and_practises() {
    let mut p = Procs::new("closed-loop");
    let args = common_args(&p.agent, SETS);
    p.spawn("sm-body", &args, "body");
    p.spawn("sm-mapper", &args, "mapper");
    p.spawn("sm-planner", &args, "planner");
    wait_ready(&p, &[Role::Body, Role::Mapper, Role::Planner]);
    // The practice moves follow the babbling, before any goal.
    wait_until(&p, "the practice moves", Duration::from_secs(120), |s| {
        counter(s, "mapper", "exploration_complete") == 1 && counter(s, "planner", "practice_moves") == 6
    });
    let sets: Vec<String> = SETS.iter().map(|s| s.to_string()).collect();
    let config = Config::load(&repo("config/sphere-one-finger.toml"), &sets).expect("config");
    let common = CommonOptions {
        agent: p.agent.clone(),
        iceoryx_config: Some(repo("config/iceoryx2.toml")),
        ..CommonOptions::default()
    };
    let answers = goal::run(&config, &common, &goal::GoalSpec::Random { count: 12, seed: 3 }, Duration::from_secs(60))
        .unwrap_or_else(|e| panic!("{e}\n{}", p.logs()));
    assert_eq!(answers.len(), 12);
    let body = Body::new(&config);
    let mut world = BodyWorld::new(&config, &body);
    let (mut commands, mut lost, mut moves_back) = (0u64, 0u64, 0usize);
    // A goal between sets the map links by no route gets "no plan" (and no command).
    let moved: Vec<&goal::Answer> = answers.iter().filter(|a| a.header.status != plan_status::NO_PLAN).collect();
    assert!(moved.len() >= 8, "{} moves of 12", moved.len());
    for a in &moved {
        let h = &a.header;
        assert!(h.status == plan_status::REACHED || h.status == plan_status::NOT_REACHED, "{h:?}");
        assert!(!a.steps.is_empty());
        for (k, s) in a.steps.iter().enumerate() {
            let felt = world.execute(&s.q).iter().any(|&v| v != 0.0);
            assert_eq!(s.contact != 0, felt, "goal {}: command {k}", h.request_id);
            // A loss recovered from: the next command goes back to the one before.
            if s.contact == 0 && k >= 1 && a.steps.get(k + 1).is_some_and(|n| n.q == a.steps[k - 1].q) {
                moves_back += 1;
            }
        }
        let in_contact = a.steps.iter().filter(|s| s.contact != 0).count();
        assert!((h.contact_fraction - in_contact as f64 / a.steps.len() as f64).abs() < 1e-9);
        commands += a.steps.len() as u64;
        lost += (a.steps.len() - in_contact) as u64;
    }
    assert!(moves_back > 0, "no move back over {commands} commands ({lost} out of contact)");
    let st = wait_until(&p, "the last result counted", Duration::from_secs(10), |s| {
        counter(s, "planner", "plans") + counter(s, "planner", "no_plan") >= 12
    });
    assert_eq!(counter(&st, "planner", "closed_loop_moves"), moved.len() as u64);
    assert_eq!(counter(&st, "planner", "plan_commands"), commands);
    assert_eq!(counter(&st, "planner", "plan_commands_lost"), lost);
    assert!(counter(&st, "planner", "recoveries") >= 1 && counter(&st, "planner", "retreat_commands") >= 1, "{st:?}");
    let recoveries: u64 = moved.iter().map(|a| a.header.recoveries as u64).sum();
    assert_eq!(counter(&st, "planner", "recoveries"), recoveries);
    // Practice stops at plan.practice_moves.
    assert_eq!(counter(&st, "planner", "practice_moves"), 6);
    assert!(counter(&st, "planner", "practice_commands") > 0);
    for (role, status) in p.stop_all() {
        assert!(status.is_some_and(|s| s.success()), "{role}: {status:?}");
    }
    assert_nothing_left(&p.agent);
}
