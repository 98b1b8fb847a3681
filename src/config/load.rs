//! Reading a scenario: the file, its `--set KEY=VALUE` overrides (applied to the parsed table
//! before validation), TOML syntax errors with their line, and the fingerprint of the result.

use std::path::Path;

use super::raw::RawConfig;
use super::validate::validate;
use super::{Config, ConfigError};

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
        // serde reads a TOML date as its text: refused here, as no key takes one.
        if let Some(key) = first_datetime(&de, "") {
            return Err(ConfigError::Key {
                file: file.to_path_buf(),
                key,
                message: "must not be a date or time".into(),
            });
        }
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

/// The dotted key of the first date or time value in `v` (under `at`), if any.
fn first_datetime(v: &toml::Value, at: &str) -> Option<String> {
    match v {
        toml::Value::Datetime(_) => Some(at.to_string()),
        toml::Value::Table(t) => {
            t.iter().find_map(|(k, v)| first_datetime(v, &if at.is_empty() { k.clone() } else { format!("{at}.{k}") }))
        }
        toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, v)| first_datetime(v, &format!("{at}[{i}]"))),
        _ => None,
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
