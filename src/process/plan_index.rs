//! The planner process's planning index: `plan::Index` (the graphs `plan::plan` needs — the member
//! k-NN graph of the member-path variant, the set k-NN graphs of the published one — built once
//! per version of the map) tagged with the version of the map copy it was built from, so the
//! planner knows when it is stale and can build the next one on another thread. The index is
//! shared (`Arc`) with the thread that executes the planner's moves closed loop; what the moves'
//! hops showed is kept on it (atomics) and taken over by the index of the next map version.

use crate::config::{Config, PlanSpec, PlanVariant};
use crate::map::KernelMap;
use crate::metric::SquareMatrix;
use crate::plan::{self, Plan, PlanError};

/// `plan::Index` for one version of the planner's map copy.
pub struct PlanIndex {
    index: plan::Index<'static>,
    /// The replica version this index was built from.
    pub version: u64,
    /// How long building it took, ns.
    pub build_ns: u64,
    /// Its members by motor configuration, for taking over an older index's experience.
    members: plan::MemberLookup,
}

impl PlanIndex {
    pub fn build(map: KernelMap, rho: SquareMatrix, spec: &PlanSpec, version: u64) -> PlanIndex {
        let t = std::time::Instant::now();
        let index = plan::Index::owned(map, rho, spec);
        let members = if spec.remember_hops && spec.variant == PlanVariant::MemberPath {
            index.member_lookup()
        } else {
            plan::MemberLookup::default()
        };
        PlanIndex { index, version, build_ns: t.elapsed().as_nanos() as u64, members }
    }

    pub fn map(&self) -> &KernelMap {
        self.index.map()
    }

    /// The planning index itself (closed-loop execution, practice).
    pub fn index(&self) -> &plan::Index<'static> {
        &self.index
    }

    /// Takes over what `older` learned of its hops (`plan::Index::adopt_experience`).
    pub fn adopt_experience(&self, older: &PlanIndex) -> usize {
        self.index.adopt_experience(&older.index, &self.members)
    }

    /// Plans from kernel set `start` to kernel set `goal`, as `plan::plan` does.
    pub fn plan(&self, start: usize, goal: usize, starts: usize) -> Result<Plan, PlanError> {
        self.index.plan(start, goal, starts)
    }

    /// Records what the body's answers to a plan of this index showed of its hops
    /// (`plan::Index::remember_open_loop`): the next goals on this index plan on it.
    pub fn remember_open_loop(&self, plan: &Plan, contact: &[bool]) -> usize {
        self.index.remember_open_loop(plan, contact)
    }
}

/// The map the planner plans on: at most `plan::PLANNING_MEMBERS` members per kernel set for the
/// member-path variant (or `map.rho_members` if more), at most `map.rho_members` for the published
/// one, spread by farthest-point selection (`KernelMap::spread_capped`): the rule of the
/// in-process pipeline's planning map, so that both plan on the same members.
pub fn planning_map(config: &Config, map: KernelMap) -> KernelMap {
    let cap = match config.plan.variant {
        PlanVariant::Published => config.map.rho_members,
        PlanVariant::MemberPath => config.map.rho_members.map(|c| c.max(plan::PLANNING_MEMBERS)),
    };
    match cap {
        Some(cap) if (0..map.len()).any(|i| map.set_size(i) > cap) => map.spread_capped(cap),
        _ => map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, PlanVariant};
    use crate::map::online::OnlineMapper;
    use std::path::Path;

    #[test]
    fn same_plans_as_plan_plan() {
        let sets: Vec<String> =
            ["explore.walks=4", "explore.steps=50000", "map.targets=120", "map.calibration_contacts=400"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        let config = Config::from_toml_str("", Path::new("test.toml"), &sets).unwrap();
        let c = crate::world::explore(
            &crate::world::Body::new(&config),
            1,
            &config.explore,
            2,
            &std::sync::atomic::AtomicU64::new(0),
        );
        let mut m = OnlineMapper::new(&config).unwrap();
        m.ingest_contacts(&c, 64).unwrap();
        m.finish_calibration();
        let (map, rho) = (m.to_kernel_map(), m.rho());
        for variant in [PlanVariant::MemberPath, PlanVariant::Published] {
            let spec = PlanSpec { variant, ..config.plan };
            let index = PlanIndex::build(map.clone(), rho.clone(), &spec, 0);
            for (s, g) in [(0, map.len() - 1), (3, 40), (17, 5), (8, 8), (2, map.len() + 3)] {
                assert_eq!(index.plan(s, g, 16), plan::plan(&map, &rho, s, g, &spec, 16), "{variant:?} {s} -> {g}");
            }
        }
    }
}
