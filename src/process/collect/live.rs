//! The run folder while the agent explores: every `--live` interval, the collector asks the
//! mapper for its map as it stands and rewrites `growth.csv` and `growth.png` with the milestones
//! so far and one more row, that map, and `representation.png` with that map's MDS embedding, so
//! a researcher watches the map take shape. At the end `growth.*` hold the milestones only, as
//! without `--live`, and `representation.png` the final evaluation's embedding. (`plan.png`
//! needs a planned move, which comes after the exploration: it is written once, at the end.)

use std::time::Instant;

use super::phase::Phase;
use super::step::{CollectState, Ports};
use crate::pipeline;
use crate::process::AgentError;

impl CollectState<'_> {
    /// Every interval while exploring: asks the mapper for its map as it stands (when no growth
    /// snapshot is on its way), and once it is in, rewrites the growth files.
    pub(super) fn refresh_live(&mut self, ports: &mut Ports) -> Result<(), AgentError> {
        let Some(every) = self.options.live else { return Ok(()) };
        let follower = &mut ports.follower;
        if self.live_pending {
            if follower.loading() {
                return Ok(());
            }
            self.live_pending = false;
            let Some(h) = follower.last_snapshot().copied() else { return Ok(()) };
            let map = follower.replica().to_kernel_map();
            if map.len() < 2 {
                return Ok(());
            }
            let (mut now, mds) = pipeline::growth_point_with_mds(
                self.config,
                self.world.body_after(h.samples),
                &map,
                &follower.replica().rho(),
                h.samples,
                h.contacts as usize,
                self.options.threads,
            );
            now.body = self.world.index_at(h.samples.saturating_sub(1));
            let mut rows: Vec<_> = self.growth.iter().filter(|g| g.samples < h.samples).cloned().collect();
            rows.push(now.clone());
            pipeline::write_growth(self.config, &self.options.out, &rows)?;
            if let Some(mds) = mds {
                let tips = self.body.fingertip_count();
                let (q, aligned, truth) =
                    pipeline::measure_embedding(self.config, tips, &mds.points, &mds.truth, &mds.truth_distances);
                let title = format!(
                    "{}: live at {} samples, {} kernel sets, MDS embedding, trustworthiness {:.3}, continuity {:.3}",
                    self.config.name, now.samples, now.kernel_sets, q.trustworthiness, q.continuity
                );
                pipeline::write_representation(
                    self.world.body_after(h.samples),
                    &self.options.out,
                    &truth,
                    &aligned,
                    &title,
                )?;
            }
            self.live_refreshes += 1;
            return Ok(());
        }
        let due = self.last_live.is_none_or(|t| t.elapsed() >= every);
        if due && self.phase == Phase::Exploring && !self.growth_pending && !follower.loading() {
            self.last_live = Some(Instant::now());
            follower.request();
            self.live_pending = true;
        }
        Ok(())
    }
}
