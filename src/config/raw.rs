//! The raw layer: the scenario file as written, every key defaulted to the reference agent
//! (`deny_unknown_fields`, so a misspelt key is refused by name).

use serde::{Deserialize, Serialize};

/// The file as written (docs/design.md#configuration). Every key has a default: the reference agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    pub name: String,
    pub seed: u64,
    pub arm: RawArm,
    pub end_effector: RawEndEffector,
    pub body: RawBody,
    pub explore: RawExplore,
    pub map: RawMap,
    pub embed: RawEmbed,
    pub plan: RawPlan,
    /// Scheduled changes of the world (`[[changes]]`), in sample order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<RawChange>,
}

/// `[[changes]]`: from sample `at_samples` on, the world keys of `set` hold
/// (`set = { "arm.tool" = 50.0 }`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawChange {
    pub at_samples: i64,
    pub set: toml::Table,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawArm {
    pub shoulder_height: f64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub tool: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawEndEffector {
    pub fingertips: i64,
    pub spacing: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawBody {
    pub shape: String,
    pub center: Vec<f64>,
    pub size: f64,
    pub fields: RawFields,
    pub gain: f64,
    pub skin: f64,
    /// Receptive fields (0-based) whose sensation stays 0.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub dead_fields: Vec<i64>,
}

/// `fields = "icosahedron" | "two-per-face" | [[x, y, z], ...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawFields {
    Named(String),
    List(Vec<Vec<f64>>),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawExplore {
    pub walks: i64,
    pub steps: i64,
    pub sigma: f64,
}

/// `delta = "auto" | <number>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawDelta {
    Number(f64),
    Word(String),
}

/// The online mapper's net by default (`map.net_members`, docs/choices.md).
pub const DEFAULT_NET_MEMBERS: i64 = 64;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawMap {
    pub targets: i64,
    pub delta: RawDelta,
    /// Online mapper: contacts gathered before δ = "auto" is fixed by the batch rule.
    pub calibration_contacts: i64,
    /// Online mapper: the most members kept per kernel set (0 = no cap).
    pub member_cap: i64,
    /// Online mapper: what to do with a member past the cap: "reservoir" | "keep-first".
    pub cap_policy: String,
    /// Online mapper: the most members of a kernel set kept, as a net that covers every member
    /// that arrived (docs/design.md#online-the-mapper); 0 = every member kept (rho exact).
    pub net_members: i64,
    /// Members per kernel set that enter rho, spread by farthest-point selection (0 = all: Eq. 14
    /// exactly).
    pub rho_members: i64,
    /// The agent perceives each sensation value s as s^γ (γ = this; 1 = the sensation itself,
    /// Eq. 10 on Eq. 7's values).
    pub sensation_exponent: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawEmbed {
    /// Dimension of the embedding; absent means 3 for one fingertip, 6 for two.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dim: Option<i64>,
    /// CCA passes over the data.
    pub cca_epochs: i64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawPlan {
    pub neighbors: i64,
    pub interpolation: i64,
    /// "member-path" (ours, default) | "published" (the paper's Algorithm 2 as printed).
    pub variant: String,
    /// Member-path: keep what executed hops showed for later moves of the same map.
    pub remember_hops: bool,
    /// Member-path: practice moves between random kernel sets before the reported move.
    pub practice_moves: i64,
}

impl Default for RawConfig {
    fn default() -> Self {
        RawConfig {
            name: "sphere-one-finger".into(),
            seed: 1,
            arm: RawArm::default(),
            end_effector: RawEndEffector::default(),
            body: RawBody::default(),
            explore: RawExplore::default(),
            map: RawMap::default(),
            embed: RawEmbed::default(),
            plan: RawPlan::default(),
            changes: Vec::new(),
        }
    }
}
impl Default for RawArm {
    fn default() -> Self {
        RawArm { shoulder_height: 60.0, upper_arm: 100.0, forearm: 90.0, tool: 30.0 }
    }
}
impl Default for RawEndEffector {
    fn default() -> Self {
        RawEndEffector { fingertips: 1, spacing: 50.0 }
    }
}
impl Default for RawBody {
    fn default() -> Self {
        RawBody {
            shape: "sphere".into(),
            center: vec![30.0, 50.0, 100.0],
            size: 100.0,
            fields: RawFields::Named("icosahedron".into()),
            gain: 5.0,
            skin: 3.0,
            dead_fields: Vec::new(),
        }
    }
}
impl Default for RawExplore {
    fn default() -> Self {
        RawExplore { walks: 100, steps: 1_000_000, sigma: 0.1 }
    }
}
impl Default for RawMap {
    fn default() -> Self {
        RawMap {
            targets: 1000,
            delta: RawDelta::Word("auto".into()),
            calibration_contacts: 20_000,
            member_cap: 0,
            cap_policy: "reservoir".into(),
            net_members: DEFAULT_NET_MEMBERS,
            rho_members: 64,
            sensation_exponent: 1.0,
        }
    }
}
impl Default for RawEmbed {
    fn default() -> Self {
        RawEmbed { dim: None, cca_epochs: 40 }
    }
}
impl Default for RawPlan {
    fn default() -> Self {
        RawPlan {
            neighbors: 12,
            interpolation: 10,
            variant: "member-path".into(),
            remember_hops: true,
            practice_moves: 0,
        }
    }
}
