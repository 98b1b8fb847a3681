//! A chain of members as a plan (the members' configurations with I configurations
//! interpolated between successive ones) and, back, the chain a member-path plan of an
//! [`Index`] goes through (what closed-loop execution and the hop memory follow).

use super::interpolation::{distance, interpolate, largest_jump, to_f64};
use super::member_graph::MemberGraph;
use super::{Command, Index, Plan};

impl Index<'_> {
    /// The plan of a chain of members: I configurations interpolated between successive ones.
    pub(super) fn chain_plan(&self, graph: &MemberGraph, chain: &[usize]) -> Plan {
        let map = &*self.map;
        let motor = |i: usize| to_f64(&map.members[i]);
        let kernel = |i: usize| graph.kernel[i] as usize;
        let mut commands = Vec::with_capacity(1 + chain.len().saturating_sub(1) * (self.spec.interpolation + 1));
        let mut route = Vec::new();
        if let Some(&first) = chain.first() {
            commands.push(Command { q: motor(first), kernel: kernel(first) });
            route.push(kernel(first));
        }
        let mut max_set_jump = 0f64;
        for w in chain.windows(2) {
            max_set_jump = max_set_jump.max(distance(&motor(w[0]), &motor(w[1])));
            interpolate(&motor(w[0]), &motor(w[1]), self.spec.interpolation, kernel(w[1]), &mut commands);
            if route.last() != Some(&kernel(w[1])) {
                route.push(kernel(w[1]));
            }
        }
        let route_rho = self.route_rho(&route);
        let max_jump = largest_jump(&commands);
        Plan { route, route_rho, neighbors: graph.k, commands, max_jump, max_set_jump }
    }

    /// The members a member-path plan of this index goes through, or None if `plan` is not one.
    pub(super) fn chain_of(&self, plan: &Plan) -> Option<Vec<usize>> {
        let stride = self.spec.interpolation + 1;
        if plan.commands.is_empty() || !(plan.commands.len() - 1).is_multiple_of(stride) {
            return None;
        }
        let map = &*self.map;
        plan.commands
            .iter()
            .step_by(stride)
            .map(|c| {
                let set = c.kernel;
                (set < map.len()).then_some(())?;
                let offset = map.set_offsets[set];
                map.set(set).iter().position(|m| to_f64(m) == c.q).map(|i| offset + i)
            })
            .collect()
    }
}
