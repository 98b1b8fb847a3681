//! Changes of the world: the scheduled ones of a scenario (`[[changes]]`, each a sample position
//! and the world keys it sets) and one asked for while a body runs (`sm-body change KEY=VALUE`),
//! both checked here the way the scenario's own keys are: a change is applied to the world's keys
//! in force and the result validated, every error naming the file and the key
//! (`changes[1].set."arm.tool"`).
//!
//! What may change is what describes the world: the arm's links, the fingertips' spacing and the
//! body (shape, place, size, fields, gain, skin, dead fields). The number of fingertips and of
//! receptive fields may not: they fix the width of a sensation and of the truth, which the agent
//! and the evaluation keep for the whole run.

use std::path::Path;

use super::raw::RawConfig;
use super::spec::{WorldChange, WorldSpec};
use super::validate::{world, Checker};
use super::ConfigError;

/// The keys a change may set.
pub const WORLD_KEYS: [&str; 12] = [
    "arm.shoulder_height",
    "arm.upper_arm",
    "arm.forearm",
    "arm.tool",
    "end_effector.spacing",
    "body.shape",
    "body.center",
    "body.size",
    "body.fields",
    "body.gain",
    "body.skin",
    "body.dead_fields",
];

/// The scheduled changes of `raw`, each applied on the world the one before left.
pub(super) fn schedule(
    raw: &RawConfig,
    initial: &WorldSpec,
    samples: u64,
    file: &Path,
) -> Result<Vec<WorldChange>, ConfigError> {
    let c = Checker { file };
    let mut current = raw.clone();
    let mut out: Vec<WorldChange> = Vec::with_capacity(raw.changes.len());
    for (i, change) in raw.changes.iter().enumerate() {
        let label = format!("changes[{i}]");
        let at_key = format!("{label}.at_samples");
        let at_samples = c.count(&at_key, change.at_samples, 1, samples as i64 - 1).map_err(|_| {
            ConfigError::key(
                file,
                &at_key,
                format!(
                    "must be a sample position inside the run, 1..={} (got {})",
                    samples.saturating_sub(1),
                    change.at_samples
                ),
            )
        })?;
        if let Some(before) = out.last() {
            if at_samples <= before.at_samples {
                return Err(ConfigError::key(
                    file,
                    &at_key,
                    format!(
                        "must be greater than changes[{}].at_samples ({}) (got {at_samples})",
                        i - 1,
                        before.at_samples
                    ),
                ));
            }
        }
        if change.set.is_empty() {
            return Err(ConfigError::key(file, &format!("{label}.set"), "must set at least one key of the world"));
        }
        let (next, world) = apply(&current, &change.set, initial, file, &format!("{label}.set"))?;
        current = next;
        out.push(WorldChange { at_samples, keys: change.set.keys().cloned().collect(), world });
    }
    Ok(out)
}

/// `set` applied to the world keys of `base`: the raw form after the change and the world it
/// describes. `label` names the change in errors (`changes[0].set`, `change`); `initial` is the
/// world the run started with (the counts of fingertips and fields that may not change).
pub fn apply(
    base: &RawConfig,
    set: &toml::Table,
    initial: &WorldSpec,
    file: &Path,
    label: &str,
) -> Result<(RawConfig, WorldSpec), ConfigError> {
    let named = |key: &str| format!("{label}.\"{key}\"");
    let mut table = toml::Table::try_from(base)
        .map_err(|e| ConfigError::key(file, label, format!("the world in force cannot be written: {e}")))?;
    for (key, value) in set {
        if !WORLD_KEYS.contains(&key.as_str()) {
            let message = if key == "end_effector.fingertips" {
                "the number of fingertips cannot change during a run".to_string()
            } else {
                format!("not a key of the world that may change (one of {})", WORLD_KEYS.join(", "))
            };
            return Err(ConfigError::key(file, &named(key), message));
        }
        let (section, leaf) = key.split_once('.').unwrap_or((key.as_str(), ""));
        let entry = table.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let Some(t) = entry.as_table_mut() {
            t.insert(leaf.to_string(), value.clone());
        }
    }
    // An error inside the changed world names the key of `set` it came from, or the change.
    let locate = |key: String, message: String| match set
        .keys()
        .find(|k| key == **k || key.starts_with(&format!("{k}[")) || key.starts_with(&format!("{k}.")))
    {
        Some(k) => ConfigError::key(file, &named(k), message),
        None => ConfigError::key(file, label, format!("{key}: {message} (the world after this change)")),
    };
    let changed: RawConfig = serde_path_to_error::deserialize(toml::Value::Table(table))
        .map_err(|e| locate(e.path().to_string(), e.into_inner().message().to_string()))?;
    let world = world(&Checker { file }, &changed).map_err(|e| match e {
        ConfigError::Key { key, message, .. } => locate(key, message),
        other => other,
    })?;
    if world.body.field_centers_mm.len() != initial.body.field_centers_mm.len() {
        return Err(locate(
            "body.fields".into(),
            format!(
                "the number of receptive fields cannot change during a run ({} at the start, {} after)",
                initial.body.field_centers_mm.len(),
                world.body.field_centers_mm.len()
            ),
        ));
    }
    Ok((changed, world))
}

/// `KEY=VALUE` arguments (VALUE in TOML value syntax, as `--set` takes them) as the table of one
/// change.
pub fn parse_assignments(args: &[String]) -> Result<toml::Table, ConfigError> {
    let mut set = toml::Table::new();
    for arg in args {
        let bad = |message: &str| ConfigError::Change { arg: arg.clone(), message: message.to_string() };
        let (key, value) = arg.split_once('=').ok_or_else(|| bad("expected KEY=VALUE"))?;
        let value = match format!("v = {}", value.trim()).parse::<toml::Table>() {
            Ok(mut t) => t.remove("v").ok_or_else(|| bad("no value"))?,
            Err(_) if value.trim().chars().all(|c| c.is_alphanumeric() || c == '-' || c == '_') => {
                toml::Value::String(value.trim().to_string())
            }
            Err(_) => return Err(bad("the value is not valid TOML")),
        };
        set.insert(key.trim().to_string(), value);
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ConfigError};
    use std::path::Path;

    const RUN: &str = "[explore]\nwalks = 10\nsteps = 1000\n";

    fn load(changes: &str) -> Result<Config, ConfigError> {
        Config::from_toml_str(&format!("{RUN}{changes}"), Path::new("w.toml"), &[])
    }

    fn change(at: &str, set: &str) -> String {
        format!("[[changes]]\nat_samples = {at}\nset = {{ {set} }}\n")
    }

    fn refused(changes: &str, expected: &[&str]) {
        let err = load(changes).expect_err("should be refused").to_string();
        for e in expected {
            assert!(err.contains(e), "error {err:?} should contain {e:?}");
        }
    }

    #[test]
    fn changes_accumulate_in_order() {
        let c = load(&format!(
            "{}{}",
            change("5000", "\"arm.tool\" = 50.0, \"body.center\" = [45.0, 50.0, 100.0]"),
            change("7000", "\"body.dead_fields\" = [7, 3]")
        ))
        .unwrap();
        assert_eq!(c.changes.len(), 2);
        assert_eq!(c.changes[0].at_samples, 5000);
        assert_eq!(c.changes[0].world.arm.tool_mm, 50.0);
        assert_eq!(c.changes[0].world.body.center_mm, [45.0, 50.0, 100.0]);
        assert_eq!(c.changes[1].world.arm.tool_mm, 50.0);
        assert_eq!(c.changes[1].world.body.dead_fields, vec![3, 7]);
        assert_eq!(c.final_world(), c.changes[1].world);
        assert_eq!(c.arm.tool_mm, 30.0);
        assert!(c.body.dead_fields.is_empty());
        // What is written back parses to the same configuration.
        assert_eq!(Config::from_toml_str(&c.to_toml(), Path::new("again.toml"), &[]).unwrap(), c);
    }

    #[test]
    fn the_fingerprint_follows_the_schedule() {
        let none = load("").unwrap().fingerprint();
        let a = load(&change("5000", "\"arm.tool\" = 50.0")).unwrap().fingerprint();
        let b = load(&change("6000", "\"arm.tool\" = 50.0")).unwrap().fingerprint();
        let c = load(&change("5000", "\"arm.tool\" = 51.0")).unwrap().fingerprint();
        assert!(none != a && a != b && a != c && b != c);
        assert_eq!(a, load(&change("5_000", "\"arm.tool\" = 5e1")).unwrap().fingerprint());
    }

    #[test]
    fn bad_changes_name_the_file_and_the_key() {
        refused(
            &change("5000", "\"arm.tol\" = 50.0"),
            &["w.toml", "changes[0].set.\"arm.tol\"", "not a key of the world"],
        );
        refused(&change("5000", "\"explore.steps\" = 5"), &["w.toml", "changes[0].set.\"explore.steps\""]);
        refused(
            &format!("{}{}", change("5000", "\"arm.tool\" = 50.0"), change("6000", "\"arm.tool\" = -1.0")),
            &["w.toml", "changes[1].set.\"arm.tool\"", "-1"],
        );
        refused(&change("5000", "\"arm.tool\" = \"long\""), &["w.toml", "changes[0].set.\"arm.tool\""]);
        refused(&change("10000", "\"arm.tool\" = 50.0"), &["w.toml", "changes[0].at_samples", "1..=9999"]);
        refused(&change("0", "\"arm.tool\" = 50.0"), &["changes[0].at_samples"]);
        refused(
            &format!("{}{}", change("5000", "\"arm.tool\" = 50.0"), change("5000", "\"arm.tool\" = 40.0")),
            &["w.toml", "changes[1].at_samples", "greater than changes[0].at_samples"],
        );
        refused(&change("5000", "\"end_effector.fingertips\" = 2"), &["changes[0].set.\"end_effector.fingertips\""]);
        refused(&change("5000", "\"body.dead_fields\" = [20]"), &["changes[0].set.\"body.dead_fields\"", "0..=19"]);
        refused(&change("5000", "\"body.dead_fields\" = [2, 2]"), &["changes[0].set.\"body.dead_fields\"", "twice"]);
        refused(
            &change("5000", "\"body.fields\" = \"two-per-face\""),
            &["changes[0].set.\"body.fields\"", "20 at the start, 12"],
        );
        refused(&change("5000", "\"body.size\" = 5.0"), &["w.toml", "changes[0].set", "body.skin"]);
        refused(&change("5000", ""), &["changes[0].set", "at least one"]);
        refused(
            "[[changes]]\nat_samples = 5000\nset = { \"arm.tool\" = 5.0 }\nwhen = 3\n",
            &["w.toml", "changes[0]", "when"],
        );
        refused("[[changes]]\nset = { \"arm.tool\" = 5.0 }\n", &["w.toml", "changes[0]", "at_samples"]);
        refused("[body]\ndead_fields = [-1]\n", &["w.toml", "body.dead_fields"]);
    }

    #[test]
    fn a_change_at_run_time_is_checked_the_same_way() {
        let c = load("").unwrap();
        let set = super::parse_assignments(&["arm.tool=50".into(), "body.dead_fields=[1,2]".into()]).unwrap();
        let (_, world) = super::apply(&c.raw, &set, &c.world(), Path::new("w.toml"), "change").unwrap();
        assert_eq!((world.arm.tool_mm, world.body.dead_fields.clone()), (50.0, vec![1, 2]));
        let set = super::parse_assignments(&["arm.tool=-3".into()]).unwrap();
        let err = super::apply(&c.raw, &set, &c.world(), Path::new("w.toml"), "change").unwrap_err().to_string();
        assert!(err.contains("change.\"arm.tool\"") && err.contains("-3"), "{err}");
        assert!(super::parse_assignments(&["arm.tool".into()]).is_err());
    }
}
