//! Scenario configuration: the TOML schema of docs/design.md#configuration, `--set` overrides, and validation into a
//! [`Config`] whose values are already checked, so code further down never re-checks or panics.
//!
//! Two layers, as in ripgrep's low-level/high-level arguments: [`RawConfig`] mirrors the file
//! (`deny_unknown_fields`, every key defaulted), [`Config`] is the resolved, validated form.

pub mod layouts;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A configuration that could not be read or is wrong; always names the file and, where there is
/// one, the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{file}: TOML syntax error at line {line}, column {column}: {message}")]
    Syntax { file: PathBuf, line: usize, column: usize, message: String },
    #[error("{file}: {key}: {message}")]
    Key { file: PathBuf, key: String, message: String },
    #[error("--set {arg}: {message}")]
    Override { arg: String, message: String },
}

impl ConfigError {
    fn key(file: &Path, key: &str, message: impl Into<String>) -> Self {
        ConfigError::Key { file: file.to_path_buf(), key: key.to_string(), message: message.into() }
    }
}

// ---------------------------------------------------------------------------------------------
// Raw layer: what the file says.
// ---------------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------------
// Resolved layer: what the code uses.
// ---------------------------------------------------------------------------------------------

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
    /// The raw form with every default filled in, as written to a run's `config.toml`.
    pub raw: RawConfig,
}

/// The most receptive fields a body may have (sensations are padded to a fixed width on the hot
/// paths; see `map`).
pub const MAX_FIELDS: usize = 64;

impl Config {
    /// Reads `path`, applies `--set KEY=VALUE` overrides and validates.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Config, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read { file: path.to_path_buf(), source })?;
        Config::from_toml_str(&text, path, overrides)
    }

    /// Parses TOML text (`file` names it in errors).
    pub fn from_toml_str(text: &str, file: &Path, overrides: &[String]) -> Result<Config, ConfigError> {
        let mut value: toml::Table = text.parse::<toml::Table>().map_err(|e| syntax_error(file, text, &e))?;
        for arg in overrides {
            apply_override(&mut value, arg)?;
        }
        let de = toml::Value::Table(value);
        let raw: RawConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let message = e.into_inner().message().to_string();
            ConfigError::Key {
                file: file.to_path_buf(),
                key: if key == "." { "(top level)".into() } else { key },
                message,
            }
        })?;
        validate(raw, file)
    }

    /// The configuration in force as TOML, every default filled in.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.raw).unwrap_or_default()
    }

    /// A 64-bit fingerprint of the resolved configuration (FNV-1a of its TOML form).
    pub fn fingerprint(&self) -> u64 {
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        for byte in self.to_toml().bytes() {
            hash ^= byte as u64;
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
        hash
    }

    /// Number of receptive fields S.
    pub fn fields(&self) -> usize {
        self.body.field_centers_mm.len()
    }
}

fn syntax_error(file: &Path, text: &str, e: &toml::de::Error) -> ConfigError {
    let (line, column) = match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            (line, column)
        }
        None => (0, 0),
    };
    ConfigError::Syntax { file: file.to_path_buf(), line, column, message: e.message().trim().to_string() }
}

/// `KEY=VALUE`, KEY a dotted path, VALUE in TOML value syntax (a bare word is taken as a string).
fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), ConfigError> {
    let bad = |message: &str| ConfigError::Override { arg: arg.to_string(), message: message.to_string() };
    let (key, value_text) = arg.split_once('=').ok_or_else(|| bad("expected KEY=VALUE"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|part| part.is_empty()) {
        return Err(bad("the key must be a dotted path such as explore.steps"));
    }
    let value = match format!("v = {}", value_text.trim()).parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").ok_or_else(|| bad("no value"))?,
        Err(_) if value_text.trim().chars().all(|c| c.is_alphanumeric() || c == '-' || c == '_') => {
            toml::Value::String(value_text.trim().to_string())
        }
        Err(_) => return Err(bad("the value is not valid TOML (quote strings, e.g. body.shape=\"cube\")")),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut current = table;
    for part in parts {
        let entry = current.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry.as_table_mut().ok_or_else(|| bad(&format!("{part} is not a table")))?;
    }
    current.insert(last.to_string(), value);
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Validation.
// ---------------------------------------------------------------------------------------------

struct Checker<'a> {
    file: &'a Path,
}

impl Checker<'_> {
    fn positive(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number > 0 (got {value})")))
        }
    }
    fn non_negative(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() && value >= 0.0 {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number >= 0 (got {value})")))
        }
    }
    fn finite(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number (got {value})")))
        }
    }
    fn count(&self, key: &str, value: i64, min: i64, max: i64) -> Result<u64, ConfigError> {
        if (min..=max).contains(&value) {
            Ok(value as u64)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be an integer in {min}..={max} (got {value})")))
        }
    }
    fn point(&self, key: &str, value: &[f64]) -> Result<[f64; 3], ConfigError> {
        if value.len() != 3 {
            return Err(ConfigError::key(self.file, key, format!("must be [x, y, z] (got {} numbers)", value.len())));
        }
        for v in value {
            self.finite(key, *v)?;
        }
        Ok([value[0], value[1], value[2]])
    }
}

fn validate(raw: RawConfig, file: &Path) -> Result<Config, ConfigError> {
    let c = Checker { file };
    if raw.name.trim().is_empty() {
        return Err(ConfigError::key(file, "name", "must not be empty"));
    }
    let arm = ArmGeometry {
        shoulder_height_mm: c.non_negative("arm.shoulder_height", raw.arm.shoulder_height)?,
        upper_arm_mm: c.positive("arm.upper_arm", raw.arm.upper_arm)?,
        forearm_mm: c.positive("arm.forearm", raw.arm.forearm)?,
        tool_mm: c.positive("arm.tool", raw.arm.tool)?,
    };
    let fingertips = match raw.end_effector.fingertips {
        1 => Fingertips::One,
        2 => Fingertips::Two { spacing_mm: c.positive("end_effector.spacing", raw.end_effector.spacing)? },
        n => return Err(ConfigError::key(file, "end_effector.fingertips", format!("must be 1 or 2 (got {n})"))),
    };
    let shape = match raw.body.shape.as_str() {
        "sphere" => Shape::Sphere,
        "cube" => Shape::Cube,
        other => {
            return Err(ConfigError::key(
                file,
                "body.shape",
                format!("must be \"sphere\" or \"cube\" (got \"{other}\")"),
            ))
        }
    };
    let center_mm = c.point("body.center", &raw.body.center)?;
    let size_mm = c.positive("body.size", raw.body.size)?;
    let field_centers_mm = match &raw.body.fields {
        RawFields::Named(name) => match name.as_str() {
            "icosahedron" => layouts::icosahedron_fields(size_mm / 2.0),
            "two-per-face" => layouts::two_per_face_fields(size_mm),
            other => {
                return Err(ConfigError::key(
                    file,
                    "body.fields",
                    format!("must be \"icosahedron\", \"two-per-face\" or a list of [x, y, z] (got \"{other}\")"),
                ))
            }
        },
        RawFields::List(list) => {
            if list.is_empty() || list.len() > MAX_FIELDS {
                return Err(ConfigError::key(
                    file,
                    "body.fields",
                    format!("must list 1..={MAX_FIELDS} field centres (got {})", list.len()),
                ));
            }
            let mut out = Vec::with_capacity(list.len());
            for (i, p) in list.iter().enumerate() {
                out.push(c.point(&format!("body.fields[{i}]"), p)?);
            }
            out
        }
    };
    let gain = c.positive("body.gain", raw.body.gain)?;
    let skin_mm = c.positive("body.skin", raw.body.skin)?;
    if skin_mm >= size_mm / 2.0 {
        return Err(ConfigError::key(
            file,
            "body.skin",
            format!("must be smaller than half of body.size (got {skin_mm})"),
        ));
    }
    let explore = ExploreSpec {
        walks: c.count("explore.walks", raw.explore.walks, 1, 1 << 40)?,
        steps: c.count("explore.steps", raw.explore.steps, 1, 1 << 40)?,
        sigma_rad: c.positive("explore.sigma", raw.explore.sigma)?,
    };
    if explore.sigma_rad > std::f64::consts::PI {
        return Err(ConfigError::key(file, "explore.sigma", format!("must be <= pi (got {})", explore.sigma_rad)));
    }
    let delta = match &raw.map.delta {
        RawDelta::Word(w) if w == "auto" => Delta::Auto,
        RawDelta::Word(w) => {
            return Err(ConfigError::key(file, "map.delta", format!("must be a number > 0 or \"auto\" (got \"{w}\")")))
        }
        RawDelta::Number(v) => Delta::Fixed(c.positive("map.delta", *v)?),
    };
    let cap_policy = match raw.map.cap_policy.as_str() {
        "reservoir" => CapPolicy::Reservoir,
        "keep-first" => CapPolicy::KeepFirst,
        other => {
            return Err(ConfigError::key(
                file,
                "map.cap_policy",
                format!("must be \"reservoir\" or \"keep-first\" (got \"{other}\")"),
            ))
        }
    };
    let map = MapSpec {
        targets: c.count("map.targets", raw.map.targets, 2, 1_000_000)? as usize,
        delta,
        calibration_contacts: c.count("map.calibration_contacts", raw.map.calibration_contacts, 2, 1 << 40)? as usize,
        member_cap: match c.count("map.member_cap", raw.map.member_cap, 0, 1 << 40)? {
            0 => None,
            n => Some(n as usize),
        },
        cap_policy,
        rho_members: match c.count("map.rho_members", raw.map.rho_members, 0, 1 << 40)? {
            0 => None,
            n => Some(n as usize),
        },
        sensation_exponent: {
            let g = c.positive("map.sensation_exponent", raw.map.sensation_exponent)?;
            if g > 1.0 {
                return Err(ConfigError::key(file, "map.sensation_exponent", format!("must be in (0, 1] (got {g})")));
            }
            g
        },
    };
    let default_dim = if fingertips.count() == 1 { 3 } else { 6 };
    let dim = match raw.embed.dim {
        None => default_dim,
        Some(d) => c.count("embed.dim", d, 1, 12)? as usize,
    };
    let embed = EmbedSpec { dim, cca_epochs: c.count("embed.cca_epochs", raw.embed.cca_epochs, 0, 100_000)? as usize };
    let variant = match raw.plan.variant.as_str() {
        "member-path" => PlanVariant::MemberPath,
        "published" => PlanVariant::Published,
        other => {
            return Err(ConfigError::key(
                file,
                "plan.variant",
                format!("must be \"member-path\" or \"published\" (got \"{other}\")"),
            ))
        }
    };
    let plan = PlanSpec {
        neighbors: c.count("plan.neighbors", raw.plan.neighbors, 1, 1000)? as usize,
        interpolation: c.count("plan.interpolation", raw.plan.interpolation, 0, 10_000)? as usize,
        variant,
        remember_hops: raw.plan.remember_hops,
        practice_moves: c.count("plan.practice_moves", raw.plan.practice_moves, 0, 1_000_000)? as usize,
    };
    let mut raw = raw;
    raw.embed.dim = Some(dim as i64);
    Ok(Config {
        name: raw.name.clone(),
        seed: raw.seed,
        arm,
        fingertips,
        body: BodySpec { shape, center_mm, size_mm, field_centers_mm, gain, skin_mm },
        explore,
        map,
        embed,
        plan,
        raw,
    })
}

impl Default for Config {
    /// The reference agent: sphere, one fingertip (docs/design.md#the-reference-agent).
    fn default() -> Self {
        validate(RawConfig::default(), Path::new("(defaults)")).expect("the defaults are valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str, sets: &[&str]) -> Result<Config, ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::from_toml_str(text, Path::new("test.toml"), &sets)
    }

    fn check_err(text: &str, sets: &[&str], expected: &[&str]) {
        let err = load(text, sets).expect_err("should be refused").to_string();
        for e in expected {
            assert!(err.contains(e), "error {err:?} should contain {e:?}");
        }
    }

    #[test]
    fn defaults_are_the_reference_agent() {
        let c = load("", &[]).unwrap();
        assert_eq!(c.fields(), 20);
        assert_eq!(c.fingertips, Fingertips::One);
        assert_eq!(c.embed.dim, 3);
        assert_eq!(c.map.delta, Delta::Auto);
        assert_eq!(c.explore.samples(), 100_000_000);
        assert!(c.plan.remember_hops);
        assert_eq!(c.plan.practice_moves, 0);
        let c = load("[plan]\nremember_hops = false\npractice_moves = 300\n", &[]).unwrap();
        assert_eq!((c.plan.remember_hops, c.plan.practice_moves), (false, 300));
    }

    #[test]
    fn overrides_and_two_tips() {
        let c = load(
            "[end_effector]\nfingertips = 2\n",
            &["explore.steps=1000", "body.shape=cube", "body.fields=\"two-per-face\"", "map.delta=0.01"],
        )
        .unwrap();
        assert_eq!(c.explore.steps, 1000);
        assert_eq!(c.body.shape, Shape::Cube);
        assert_eq!(c.fields(), 12);
        assert_eq!(c.embed.dim, 6);
        assert_eq!(c.map.delta, Delta::Fixed(0.01));
        assert!(matches!(c.fingertips, Fingertips::Two { spacing_mm } if spacing_mm == 50.0));
    }

    #[test]
    fn bad_input_names_file_and_key() {
        check_err("[body]\nbogus = 1\n", &[], &["test.toml", "body", "bogus"]);
        check_err("[body]\ngain = \"x\"\n", &[], &["test.toml", "body.gain"]);
        check_err("[body]\nskin = -1.0\n", &[], &["test.toml", "body.skin", "-1"]);
        check_err("[body]\nshape = \"torus\"\n", &[], &["body.shape", "torus"]);
        check_err("[end_effector]\nfingertips = 3\n", &[], &["end_effector.fingertips"]);
        check_err("[map]\ndelta = \"big\"\n", &[], &["map.delta"]);
        check_err("[map]\ndelta = 0.0\n", &[], &["map.delta"]);
        check_err("[body]\ncenter = [1.0, 2.0]\n", &[], &["body.center"]);
        check_err("[body]\nfields = [[1.0, 2.0, 3.0], [1.0]]\n", &[], &["body.fields[1]"]);
        check_err("[explore]\nsteps = 0\n", &[], &["explore.steps"]);
        check_err("[explore\nsteps = 1\n", &[], &["test.toml", "line 1"]);
        check_err("seed = 1\n[arm]\nforearm = nan\n", &[], &["arm.forearm"]);
        check_err("", &["explore.stepz=3"], &["explore", "stepz"]);
        check_err("", &["novalue"], &["--set novalue"]);
        check_err("[plan]\npractice_moves = -1\n", &[], &["test.toml", "plan.practice_moves"]);
        check_err("[plan]\nremember_hops = \"yes\"\n", &[], &["test.toml", "plan.remember_hops"]);
        check_err("[embed]\ndim = 0\n", &[], &["test.toml", "embed.dim", "got 0"]);
        check_err("", &["embed.dim=13"], &["embed.dim", "got 13"]);
    }

    #[test]
    fn an_absent_embedding_dimension_follows_the_fingertips() {
        assert_eq!(load("", &[]).unwrap().embed.dim, 3);
        assert_eq!(load("[end_effector]\nfingertips = 2\n", &[]).unwrap().embed.dim, 6);
        assert_eq!(load("[embed]\ndim = 2\n", &[]).unwrap().embed.dim, 2);
    }

    #[test]
    fn fingerprint_follows_content() {
        let a = load("", &[]).unwrap();
        let b = load("", &["seed=2"]).unwrap();
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert_eq!(a.fingerprint(), load("seed = 1", &[]).unwrap().fingerprint());
        // What is written back parses to the same configuration.
        let again = load(&a.to_toml(), &[]).unwrap();
        assert_eq!(again, a);
    }
}
