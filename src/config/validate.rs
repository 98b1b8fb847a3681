//! Validation: the raw file checked key by key into a [`Config`]; every error names the file and
//! the dotted key.

use std::path::Path;

use super::raw::*;
use super::spec::*;
use super::{layouts, ConfigError};

pub(super) struct Checker<'a> {
    pub(super) file: &'a Path,
}

impl Checker<'_> {
    pub(super) fn positive(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number > 0 (got {value})")))
        }
    }
    pub(super) fn non_negative(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() && value >= 0.0 {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number >= 0 (got {value})")))
        }
    }
    pub(super) fn finite(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be a finite number (got {value})")))
        }
    }
    pub(super) fn count(&self, key: &str, value: i64, min: i64, max: i64) -> Result<u64, ConfigError> {
        if (min..=max).contains(&value) {
            Ok(value as u64)
        } else {
            Err(ConfigError::key(self.file, key, format!("must be an integer in {min}..={max} (got {value})")))
        }
    }
    pub(super) fn point(&self, key: &str, value: &[f64]) -> Result<[f64; 3], ConfigError> {
        if value.len() != 3 {
            return Err(ConfigError::key(self.file, key, format!("must be [x, y, z] (got {} numbers)", value.len())));
        }
        for v in value {
            self.finite(key, *v)?;
        }
        Ok([value[0], value[1], value[2]])
    }
}

pub(super) fn validate(raw: RawConfig, file: &Path) -> Result<Config, ConfigError> {
    let c = Checker { file };
    if raw.name.trim().is_empty() {
        return Err(ConfigError::key(file, "name", "must not be empty"));
    }
    let world = world(&c, &raw)?;
    let fingertips = world.fingertips;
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
    if raw.map.member_cap != 0 && raw.map.net_members != 0 {
        return Err(ConfigError::key(
            file,
            "map.member_cap",
            format!(
                "a member cap replaces the net: set map.net_members = 0 with it (got member_cap {} and net_members {})",
                raw.map.member_cap, raw.map.net_members
            ),
        ));
    }
    let map = MapSpec {
        targets: c.count("map.targets", raw.map.targets, 2, 1_000_000)? as usize,
        delta,
        calibration_contacts: c.count("map.calibration_contacts", raw.map.calibration_contacts, 2, 1 << 40)? as usize,
        member_cap: match c.count("map.member_cap", raw.map.member_cap, 0, 1 << 40)? {
            0 => None,
            n => Some(n as usize),
        },
        cap_policy,
        net_members: match c.count("map.net_members", raw.map.net_members, 0, 1 << 20)? {
            0 => None,
            n => Some(n as usize),
        },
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
    let changes = super::changes::schedule(&raw, &world, explore.samples(), file)?;
    let mut raw = raw;
    raw.embed.dim = Some(dim as i64);
    Ok(Config {
        name: raw.name.clone(),
        seed: raw.seed,
        arm: world.arm,
        fingertips,
        body: world.body,
        explore,
        map,
        embed,
        plan,
        changes,
        raw,
    })
}

/// The world keys of `raw` (`arm.*`, `end_effector.*`, `body.*`), checked.
pub(super) fn world(c: &Checker, raw: &RawConfig) -> Result<WorldSpec, ConfigError> {
    let file = c.file;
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
    let mut dead_fields = Vec::with_capacity(raw.body.dead_fields.len());
    for &i in &raw.body.dead_fields {
        let index = c.count("body.dead_fields", i, 0, field_centers_mm.len() as i64 - 1)? as usize;
        if dead_fields.contains(&index) {
            return Err(ConfigError::key(file, "body.dead_fields", format!("lists field {index} twice")));
        }
        dead_fields.push(index);
    }
    dead_fields.sort_unstable();
    Ok(WorldSpec {
        arm,
        fingertips,
        body: BodySpec { shape, center_mm, size_mm, field_centers_mm, gain, skin_mm, dead_fields },
    })
}
