//! Property tests of the loader on input it was not written for: arbitrary text and bytes (an
//! answer, never a panic, and an error that names the file), a valid scenario with one key
//! spoiled or an unknown key added (an error that names the file and the dotted key), and
//! arbitrary `--set` overrides (never a panic; a bad one names its key). Seeded, so a run is
//! the same every time.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::RngSeed;

use super::{Config, ConfigError};

const FILE: &str = "props.toml";

/// The scenarios shipped in `config/`, each valid.
pub(super) const SCENARIOS: [&str; 4] = [
    include_str!("../../config/sphere-one-finger.toml"),
    include_str!("../../config/sphere-two-fingers.toml"),
    include_str!("../../config/cube-one-finger.toml"),
    include_str!("../../config/cube-two-fingers.toml"),
];

fn load(text: &str, sets: &[String]) -> Result<Config, ConfigError> {
    Config::from_toml_str(text, Path::new(FILE), sets)
}

/// Every leaf key of a resolved configuration, dotted (`body.center`, `seed`).
pub(super) fn leaf_keys() -> Vec<String> {
    let table: toml::Table = Config::default().to_toml().parse().expect("the defaults are TOML");
    let mut keys = Vec::new();
    for (k, v) in &table {
        match v.as_table() {
            Some(t) => keys.extend(t.keys().map(|leaf| format!("{k}.{leaf}"))),
            None => keys.push(k.clone()),
        }
    }
    keys
}

/// Sets the dotted `key` of `table` to `value`, creating its table if the file has none.
pub(super) fn set(table: &mut toml::Table, key: &str, value: toml::Value) {
    match key.split_once('.') {
        Some((t, leaf)) => {
            let entry = table.entry(t).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            entry.as_table_mut().expect("a section").insert(leaf.to_string(), value);
        }
        None => {
            table.insert(key.to_string(), value);
        }
    }
}

/// Text that looks like a scenario: section headers, known and unknown keys, values of every
/// kind, and stray characters, one fragment a line.
fn scenario_like() -> impl Strategy<Value = String> {
    let keys: Vec<String> = leaf_keys().into_iter().map(|k| k.rsplit('.').next().unwrap_or("").to_string()).collect();
    let fragment = prop_oneof![
        prop::sample::select(vec![
            "[arm]",
            "[body]",
            "[map]",
            "[plan]",
            "[explore]",
            "[embed]",
            "[end_effector]",
            "[[x]]",
            "["
        ])
        .prop_map(String::from),
        (
            prop::sample::select(keys),
            "(-?[0-9_.eE+]{1,12}|\"[^\"\n]{0,8}\"?|true|nan|-inf|\\[[0-9., \\[\\]]{0,20}|\\{[a-z =0-9,]{0,12}\\}?)"
        )
            .prop_map(|(k, v)| format!("{k} = {v}")),
        "[\\PC\\n\\t]{0,40}".prop_map(|s| s),
    ];
    prop::collection::vec(fragment, 0..24).prop_map(|lines| lines.join("\n"))
}

fn config() -> ProptestConfig {
    ProptestConfig { cases: 384, rng_seed: RngSeed::Fixed(0x5ce_7a21), ..ProptestConfig::default() }
}

/// A value of the wrong type for `key` (whatever the key accepts, none of these is one of them).
fn wrong_type(key: &str) -> BoxedStrategy<toml::Value> {
    let table = |n: i64| {
        let mut t = toml::Table::new();
        t.insert("x".into(), toml::Value::Integer(n));
        toml::Value::Table(t)
    };
    if key == "plan.remember_hops" {
        return prop_oneof![
            any::<i64>().prop_map(toml::Value::Integer),
            "[a-z]{0,6}".prop_map(toml::Value::String),
            any::<i64>().prop_map(table),
        ]
        .boxed();
    }
    let mut wrong = vec![
        any::<bool>().prop_map(toml::Value::Boolean).boxed(),
        any::<i64>().prop_map(table).boxed(),
        Just(toml::Value::Array(vec![toml::Value::Boolean(true)])).boxed(),
        Just("1979-05-27T07:32:00Z".parse::<toml::value::Datetime>().map(toml::Value::Datetime).expect("a date"))
            .boxed(),
    ];
    let numeric =
        !matches!(key, "name" | "body.shape" | "body.fields" | "map.delta" | "map.cap_policy" | "plan.variant");
    if numeric {
        wrong.push("[a-z]{0,6}".prop_map(toml::Value::String).boxed());
    }
    prop::strategy::Union::new(wrong).boxed()
}

/// A value of the right type that the key refuses, where there is one.
fn out_of_range(key: &str) -> Option<BoxedStrategy<toml::Value>> {
    use toml::Value::{Float, Integer, String as Str};
    let positive = || {
        prop_oneof![-1e300..=0.0f64, Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
            .prop_map(Float)
            .boxed()
    };
    let count = |min: i64, max: i64| prop_oneof![i64::MIN..min, (max + 1)..=i64::MAX].prop_map(Integer).boxed();
    let word = |good: &'static [&'static str]| {
        "[a-z-]{0,10}".prop_filter("a valid word", move |w| !good.contains(&w.as_str())).prop_map(Str).boxed()
    };
    Some(match key {
        "name" => Just(Str("  ".into())).boxed(),
        "seed" => (i64::MIN..0).prop_map(Integer).boxed(),
        "arm.shoulder_height" => prop_oneof![-1e300..-1e-300f64, Just(f64::NAN)].prop_map(Float).boxed(),
        "arm.upper_arm" | "arm.forearm" | "arm.tool" | "body.size" | "body.gain" | "body.skin" | "explore.sigma" => {
            positive()
        }
        "end_effector.fingertips" => prop_oneof![i64::MIN..1, 3..=i64::MAX].prop_map(Integer).boxed(),
        "body.shape" => word(&["sphere", "cube"]),
        "body.fields" => word(&["icosahedron", "two-per-face"]),
        "body.center" => prop::collection::vec(-1e3..1e3f64, 0..8)
            .prop_filter("not three numbers", |v| v.len() != 3)
            .prop_map(|v| toml::Value::Array(v.into_iter().map(Float).collect()))
            .boxed(),
        "explore.walks" | "explore.steps" => count(1, 1 << 40),
        "map.targets" => count(2, 1_000_000),
        "map.delta" => prop_oneof![positive(), word(&["auto"])].boxed(),
        "map.calibration_contacts" => count(2, 1 << 40),
        "map.member_cap" | "map.rho_members" => count(0, 1 << 40),
        "map.cap_policy" => word(&["reservoir", "keep-first"]),
        "map.net_members" => count(0, 1 << 20),
        "map.sensation_exponent" => prop_oneof![positive(), (1.0 + 1e-9..1e300f64).prop_map(Float)].boxed(),
        "embed.dim" => count(1, 12),
        "embed.cca_epochs" => count(0, 100_000),
        "plan.neighbors" => count(1, 1000),
        "plan.interpolation" => count(0, 10_000),
        "plan.practice_moves" => count(0, 1_000_000),
        "plan.variant" => word(&["member-path", "published"]),
        _ => return None,
    })
}

/// A shipped scenario, one of its keys and a value the key refuses.
fn spoiled() -> impl Strategy<Value = (usize, String, toml::Value)> {
    (0..SCENARIOS.len(), prop::sample::select(leaf_keys())).prop_flat_map(|(s, key)| {
        let bad = match out_of_range(&key) {
            Some(range) => prop_oneof![wrong_type(&key), range].boxed(),
            None => wrong_type(&key),
        };
        (Just(s), Just(key), bad)
    })
}

proptest! {
    #![proptest_config(config())]

    /// Any text gets an answer, and a refusal names the file.
    #[test]
    fn any_text_gets_an_answer_naming_the_file(text in prop_oneof![scenario_like(), any::<String>()]) {
        if let Err(e) = load(&text, &[]) {
            prop_assert!(e.to_string().starts_with(FILE), "{e}");
        }
    }

    /// Any bytes in a file get an answer from `Config::load`, and a refusal names the file.
    #[test]
    fn any_bytes_in_a_file_get_an_answer_naming_it(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join(FILE);
        std::fs::write(&path, &bytes).expect("written");
        if let Err(e) = Config::load(&path, &[]) {
            prop_assert!(e.to_string().starts_with(&path.display().to_string()), "{e}");
        }
    }

    /// One key of a valid scenario given a wrong-typed or refused value: an error naming the
    /// file and that key, dotted.
    #[test]
    fn a_spoiled_key_is_named_with_the_file((s, key, bad) in spoiled()) {
        let mut table: toml::Table = SCENARIOS[s].parse().expect("a shipped scenario is TOML");
        prop_assert!(load(SCENARIOS[s], &[]).is_ok());
        if key == "end_effector.spacing" {
            // The spacing is only read for two fingertips.
            set(&mut table, "end_effector.fingertips", toml::Value::Integer(2));
        }
        set(&mut table, &key, bad.clone());
        let text = toml::to_string(&table).expect("a table prints");
        let err = load(&text, &[]).expect_err("a spoiled key is refused").to_string();
        prop_assert!(err.starts_with(&format!("{FILE}: {key}")), "{key} = {bad}: {err}");
    }

    /// A key no section knows, added to any section of a valid scenario: an error naming the
    /// file and the new key, dotted.
    #[test]
    fn an_unknown_key_is_named_with_the_file(
        s in 0..SCENARIOS.len(),
        section in prop::sample::select(vec!["", "arm", "end_effector", "body", "explore", "map", "embed", "plan"]),
        name in "[a-z][a-z0-9_]{0,11}",
        value in prop_oneof![any::<i64>().prop_map(toml::Value::Integer), "[a-z]{0,4}".prop_map(toml::Value::String)],
    ) {
        let key = if section.is_empty() { name.clone() } else { format!("{section}.{name}") };
        prop_assume!(!leaf_keys().contains(&key) && !["arm", "end_effector", "body", "explore", "map", "embed", "plan"].contains(&key.as_str()));
        let mut table: toml::Table = SCENARIOS[s].parse().expect("a shipped scenario is TOML");
        set(&mut table, &key, value);
        let err = load(&toml::to_string(&table).expect("a table prints"), &[]).expect_err("an unknown key is refused").to_string();
        prop_assert!(err.starts_with(&format!("{FILE}: {key}: unknown field")), "{key}: {err}");
        // The same key given as an override is named the same way.
        let err = load(SCENARIOS[s], &[format!("{key}=1")]).expect_err("an unknown key is refused").to_string();
        prop_assert!(err.starts_with(&format!("{FILE}: {key}: unknown field")), "--set {key}=1: {err}");
    }

    /// Any `--set` text gets an answer; a refusal of an override of a known key names it.
    #[test]
    fn any_override_gets_an_answer_naming_its_key(
        key in prop_oneof![prop::sample::select(leaf_keys()), "[\\PC]{0,12}"],
        value in prop_oneof![scenario_like(), "[\\PC\\n]{0,16}", Just(String::new())],
        eq in prop::sample::select(vec!["=", " = ", "", "=="]),
    ) {
        let arg = format!("{key}{eq}{value}");
        if let Err(e) = load(SCENARIOS[0], std::slice::from_ref(&arg)) {
            let e = e.to_string();
            if leaf_keys().contains(&key) && !eq.is_empty() {
                prop_assert!(e.contains(&key), "--set {arg:?}: {e}");
            }
            prop_assert!(e.starts_with(FILE) || e.starts_with(&format!("--set {arg}")), "--set {arg:?}: {e}");
        }
    }

    /// A refused value given as an override names its key as the file would.
    #[test]
    fn a_spoiled_override_is_named((_, key, bad) in spoiled()) {
        prop_assume!(key != "end_effector.spacing");
        let err = load(SCENARIOS[0], &[format!("{key}={bad}")]).expect_err("a spoiled override is refused").to_string();
        prop_assert!(err.starts_with(&format!("{FILE}: {key}")), "--set {key}={bad}: {err}");
    }
}
