//! The resolved layer: the validated, typed configuration the code uses ([`Config`] and its
//! parts), with units in the names.

use std::path::Path;

use super::raw::RawConfig;
use super::validate::validate;

/// Link lengths of the reference arm (docs/design.md#the-reference-agent), mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmGeometry {
    pub shoulder_height_mm: f64,
    pub upper_arm_mm: f64,
    pub forearm_mm: f64,
    pub tool_mm: f64,
}

/// One fingertip, or two rigidly linked ones `spacing_mm` apart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fingertips {
    One,
    Two { spacing_mm: f64 },
}

impl Fingertips {
    pub fn count(&self) -> usize {
        match self {
            Fingertips::One => 1,
            Fingertips::Two { .. } => 2,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    Sphere,
    Cube,
}

/// The tactile body: its shape, where it is, its receptive fields and its skin.
#[derive(Debug, Clone, PartialEq)]
pub struct BodySpec {
    pub shape: Shape,
    pub center_mm: [f64; 3],
    /// d_body: the sphere's diameter or the cube's edge.
    pub size_mm: f64,
    /// Receptive-field centres C_i relative to the body centre, mm.
    pub field_centers_mm: Vec<[f64; 3]>,
    /// K of Eq. 7.
    pub gain: f64,
    /// Skin thickness e.
    pub skin_mm: f64,
    /// Receptive fields (indices into `field_centers_mm`, ascending) whose sensation stays 0.
    pub dead_fields: Vec<usize>,
}

/// Everything that describes the world the agent meets: the arm, its fingertips and the body.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSpec {
    pub arm: ArmGeometry,
    pub fingertips: Fingertips,
    pub body: BodySpec,
}

/// A scheduled change (`[[changes]]`): from sample position `at_samples` on (walk ×
/// `explore.steps` + step), the world is `world`.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldChange {
    pub at_samples: u64,
    /// The keys the change sets, as written (`arm.tool`).
    pub keys: Vec<String>,
    pub world: WorldSpec,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExploreSpec {
    /// L
    pub walks: u64,
    /// V
    pub steps: u64,
    pub sigma_rad: f64,
}

impl ExploreSpec {
    /// The sample counts at which a map's growth is recorded: 10^5, 10^6, ... and the total
    /// (each point costs a farthest-point selection and an embedding, so a decade apart).
    pub fn growth_milestones(&self) -> Vec<u64> {
        let total = self.samples();
        let mut out = Vec::new();
        let mut m = 100_000u64;
        while m < total {
            out.push(m);
            m = m.saturating_mul(10);
        }
        out.push(total);
        out
    }

    pub fn samples(&self) -> u64 {
        self.walks * self.steps
    }
}

/// δ of Eq. 10–11.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delta {
    /// The largest δ Eq. (11) allows: the smallest distance between the N chosen targets.
    Auto,
    Fixed(f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CapPolicy {
    /// Past the cap, a new member replaces a random one with probability cap/seen.
    Reservoir,
    /// Past the cap, new members are dropped.
    KeepFirst,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapSpec {
    /// N: the most kernel sets.
    pub targets: usize,
    pub delta: Delta,
    pub calibration_contacts: usize,
    /// None = unbounded.
    pub member_cap: Option<usize>,
    pub cap_policy: CapPolicy,
    /// K of the online mapper's net: at most K members of a set kept, every member that arrived
    /// within the set's net radius R of a kept one, so that the exact rho ≤ the mapper's rho ≤
    /// the exact rho + R_i + R_j (`map::online`). None = every member kept (rho exact).
    pub net_members: Option<usize>,
    /// None = every member enters rho.
    pub rho_members: Option<usize>,
    /// γ: the agent perceives a sensation s as s^γ, field by field ([`crate::map::perceive`]).
    pub sensation_exponent: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmbedSpec {
    pub dim: usize,
    pub cca_epochs: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanVariant {
    /// Algorithm 2 as published: straight motor interpolation M1→M2→M3.
    Published,
    /// Ours: the same kernel-set route, executed member to member inside its corridor.
    MemberPath,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSpec {
    /// k of the k-nearest-neighbour graph (the largest tried when choosing k).
    pub neighbors: usize,
    /// I: interpolated configurations per segment.
    pub interpolation: usize,
    pub variant: PlanVariant,
    /// Member-path: a hop executed wholly in contact costs less in later moves of the same
    /// planning index, one that lost contact is left out of them.
    pub remember_hops: bool,
    /// Moves between random kernel sets executed (closed loop, through the body) before the
    /// reported move, so that it plans on what their hops showed (`plan::Index::practice`).
    pub practice_moves: usize,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub name: String,
    pub seed: u64,
    pub arm: ArmGeometry,
    pub fingertips: Fingertips,
    pub body: BodySpec,
    pub explore: ExploreSpec,
    pub map: MapSpec,
    pub embed: EmbedSpec,
    pub plan: PlanSpec,
    /// Scheduled changes of the world, `at_samples` increasing (none: the world never changes).
    pub changes: Vec<WorldChange>,
    /// The raw form with every default filled in, as written to a run's `config.toml`.
    pub raw: RawConfig,
}

impl Config {
    /// The world at the start of the run.
    pub fn world(&self) -> WorldSpec {
        WorldSpec { arm: self.arm, fingertips: self.fingertips, body: self.body.clone() }
    }

    /// The sample counts at which `sm-batch` records the map's growth: those of
    /// [`ExploreSpec::growth_milestones`], and for each scheduled change its position and
    /// 1, 2 and 5 × 10^k samples after it (k ≥ 5), so that the curve shows the map meeting the
    /// changed body.
    pub fn growth_milestones(&self) -> Vec<u64> {
        let total = self.explore.samples();
        let mut out = self.explore.growth_milestones();
        for change in &self.changes {
            out.push(change.at_samples);
            let mut decade = 100_000u64;
            'decades: loop {
                for k in [1, 2, 5] {
                    let m = change.at_samples.saturating_add(decade.saturating_mul(k));
                    if m >= total {
                        break 'decades;
                    }
                    out.push(m);
                }
                decade = decade.saturating_mul(10);
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The world in force at the end of the run (after every scheduled change).
    pub fn final_world(&self) -> WorldSpec {
        self.changes.last().map_or_else(|| self.world(), |c| c.world.clone())
    }
}

/// The most receptive fields a body may have (sensations are padded to a fixed width on the hot
/// paths; see `map`).
pub const MAX_FIELDS: usize = 64;

impl Default for Config {
    /// The reference agent: sphere, one fingertip (docs/design.md#the-reference-agent).
    fn default() -> Self {
        validate(RawConfig::default(), Path::new("(defaults)")).expect("the defaults are valid")
    }
}
