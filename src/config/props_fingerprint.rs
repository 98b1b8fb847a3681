//! Property tests of [`Config::fingerprint`]: it is of the resolved configuration, so a scenario
//! written another way (keys in another order, other spacing and comments, sections as headers,
//! dotted keys or inline tables, numbers and strings in another TOML spelling, defaults written
//! out, a key moved to `--set`) has the same fingerprint, and a changed value another one.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};

use super::props::{leaf_keys, set, SCENARIOS};
use super::Config;

fn load(text: &str, sets: &[String]) -> Config {
    Config::from_toml_str(text, Path::new("props.toml"), sets).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// `value` in one of its TOML spellings.
fn spell(value: &toml::Value, rng: &mut impl Rng) -> String {
    match value {
        toml::Value::Integer(n) if *n >= 0 && rng.random_bool(0.3) => format!("0x{n:x}"),
        toml::Value::Integer(n) if rng.random_bool(0.3) => {
            // Digits grouped by underscores, as in `1_000_000`.
            let digits = n.unsigned_abs().to_string();
            let mut grouped = String::new();
            for (i, c) in digits.chars().enumerate() {
                if i > 0 && (digits.len() - i) % 3 == 0 {
                    grouped.push('_');
                }
                grouped.push(c);
            }
            format!("{}{grouped}", if *n < 0 { "-" } else { "" })
        }
        toml::Value::Float(x) if x.is_finite() && rng.random_bool(0.4) => format!("{x:e}"),
        toml::Value::String(s) if !s.contains(['\'', '\n']) && rng.random_bool(0.5) => format!("'{s}'"),
        toml::Value::Array(items) => {
            let sep = [",", ", ", " ,\n  "][rng.random_range(0..3)];
            let items: Vec<String> = items.iter().map(|v| spell(v, rng)).collect();
            let trailing = if !items.is_empty() && rng.random_bool(0.3) { "," } else { "" };
            format!("[{}{trailing}]", items.join(sep))
        }
        other => other.to_string(),
    }
}

/// `key = value` with random spacing and, sometimes, a comment after it.
fn assignment(key: &str, value: &toml::Value, rng: &mut impl Rng) -> String {
    let pad = ["", " ", "  ", "\t"];
    let comment = if rng.random_bool(0.3) { " # a comment = [not] \"a value\"" } else { "" };
    format!(
        "{}{key}{}={}{}{comment}",
        pad[rng.random_range(0..2)],
        pad[rng.random_range(0..4)],
        pad[rng.random_range(0..4)],
        spell(value, rng)
    )
}

/// `table` written anew from `seed`: entries shuffled; each section as a `[header]`, as dotted
/// keys at the top or as an inline table; blank lines and comments between.
fn rewrite(table: &toml::Table, seed: u64) -> String {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut entries: Vec<(&String, &toml::Value)> = table.iter().collect();
    entries.shuffle(&mut rng);
    let (mut top, mut sections) = (Vec::new(), Vec::new());
    for (name, value) in entries {
        let Some(section) = value.as_table() else {
            top.push(assignment(name, value, &mut rng));
            continue;
        };
        let mut keys: Vec<(&String, &toml::Value)> = section.iter().collect();
        keys.shuffle(&mut rng);
        match rng.random_range(0..3) {
            0 => {
                let mut lines = vec![format!("[{name}]{}", if rng.random_bool(0.3) { "  # section" } else { "" })];
                lines.extend(keys.iter().map(|(k, v)| assignment(k, v, &mut rng)));
                sections.push(lines.join("\n"));
            }
            1 => top.extend(keys.iter().map(|(k, v)| assignment(&format!("{name}.{k}"), v, &mut rng))),
            _ => {
                let inner: Vec<String> = keys.iter().map(|(k, v)| format!("{k} = {}", spell(v, &mut rng))).collect();
                top.push(format!("{name} = {{ {} }}", inner.join(", ")));
            }
        }
    }
    let gap = |rng: &mut rand::rngs::StdRng| ["\n", "\n\n", "\n# a comment line\n", "\n   \n"][rng.random_range(0..4)];
    let mut out = if rng.random_bool(0.5) { "# a scenario, rewritten\n".to_string() } else { String::new() };
    for part in top.into_iter().chain(sections) {
        out.push_str(&part);
        out.push_str(gap(&mut rng));
    }
    out
}

fn config() -> ProptestConfig {
    ProptestConfig { cases: 320, rng_seed: RngSeed::Fixed(0xf1a9), ..ProptestConfig::default() }
}

proptest! {
    #![proptest_config(config())]

    /// The same scenario written another way, with some of its defaults written out: the same
    /// configuration and the same fingerprint.
    #[test]
    fn the_fingerprint_is_the_same_however_the_scenario_is_written(
        s in 0..SCENARIOS.len(),
        seed in any::<u64>(),
        defaults in prop::sample::subsequence(leaf_keys(), 0..=leaf_keys().len()),
    ) {
        let original = load(SCENARIOS[s], &[]);
        let resolved: toml::Table = original.to_toml().parse().expect("the resolved form is TOML");
        let mut table: toml::Table = SCENARIOS[s].parse().expect("a shipped scenario is TOML");
        for key in &defaults {
            let value = match key.split_once('.') {
                Some((t, leaf)) => resolved[t][leaf].clone(),
                None => resolved[key.as_str()].clone(),
            };
            set(&mut table, key, value);
        }
        let text = rewrite(&table, seed);
        let again = load(&text, &[]);
        prop_assert_eq!(&again, &original, "{}", text);
        prop_assert_eq!(again.fingerprint(), original.fingerprint(), "{}", text);
    }

    /// A key moved from the file to `--set`: the same fingerprint; a value changed: another.
    #[test]
    fn an_override_counts_as_the_file_and_a_change_changes_the_fingerprint(
        s in 0..SCENARIOS.len(),
        key in prop::sample::select(vec!["seed", "explore.walks", "explore.steps", "map.targets", "plan.neighbors", "body.gain", "name"]),
        seed in any::<u64>(),
    ) {
        let original = load(SCENARIOS[s], &[]);
        let mut table: toml::Table = SCENARIOS[s].parse().expect("a shipped scenario is TOML");
        let resolved: toml::Table = original.to_toml().parse().expect("the resolved form is TOML");
        let value = match key.split_once('.') {
            Some((t, leaf)) => {
                table.get_mut(t).and_then(|v| v.as_table_mut()).map(|t| t.remove(leaf));
                resolved[t][leaf].clone()
            }
            None => {
                table.remove(key);
                resolved[key].clone()
            }
        };
        let text = rewrite(&table, seed);
        let moved = load(&text, &[format!("{key}={value}")]);
        prop_assert_eq!(moved.fingerprint(), original.fingerprint());
        let changed = match &value {
            toml::Value::Integer(n) => toml::Value::Integer(n + 1),
            toml::Value::Float(x) => toml::Value::Float(x * 1.5),
            toml::Value::String(w) => toml::Value::String(format!("{w}-b")),
            other => panic!("{key} = {other}: not a key of this test"),
        };
        let other = load(&text, &[format!("{key}={changed}")]);
        prop_assert_ne!(other.fingerprint(), original.fingerprint(), "{} = {}", key, changed);
    }
}
