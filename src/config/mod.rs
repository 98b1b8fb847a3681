//! Scenario configuration: the TOML schema of docs/design.md#configuration, `--set` overrides, and validation into a
//! [`Config`] whose values are already checked, so code further down never re-checks or panics.
//!
//! Two layers, as in ripgrep's low-level/high-level arguments: [`RawConfig`] mirrors the file
//! (`deny_unknown_fields`, every key defaulted), [`Config`] is the resolved, validated form.
//!
//! * `raw`: the file as written; `spec`: the resolved types; `load`: reading a file and its
//!   overrides; `validate`: the checks between the two; `layouts`: the named field layouts;
//!   `changes`: the world's scheduled changes (`[[changes]]`) and those asked for at run time.

mod changes;
pub mod layouts;
mod load;
mod raw;
mod spec;
mod validate;

#[cfg(test)]
mod props;
#[cfg(test)]
mod props_fingerprint;

pub use changes::{apply as apply_world_change, parse_assignments, WORLD_KEYS};
pub use raw::*;
pub use spec::*;

use std::path::{Path, PathBuf};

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
    #[error("change {arg}: {message}")]
    Change { arg: String, message: String },
}

impl ConfigError {
    fn key(file: &Path, key: &str, message: impl Into<String>) -> Self {
        ConfigError::Key { file: file.to_path_buf(), key: key.to_string(), message: message.into() }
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
