//! Mission files (TOML) onto [`moca_core::mission::Mission`]: parse, validate
//! ([`MissionSpec::validate`]), and locate every error in the file.

use std::path::{Path, PathBuf};

use moca_core::mission::{Mission, MissionSpec};

use crate::{locate_all, parse_toml, ConfigError};

/// Errors loading a mission file: the same shape as configuration errors.
pub type MissionError = ConfigError;

/// The text of `config/missions/door.toml`, built in.
pub const DOOR_MISSION: &str = include_str!("../../../config/missions/door.toml");

/// Parse and validate a mission file's text (`file` names it in errors).
pub fn from_toml_str(src: &str, file: &Path) -> Result<Mission, MissionError> {
    let spec: MissionSpec = parse_toml(src, file)?;
    Mission::new(spec).map_err(|errors| ConfigError::Invalid {
        file: file.to_path_buf(),
        errors: locate_all(src, errors),
    })
}

/// Read, parse and validate a mission file.
pub fn from_file(path: &Path) -> Result<Mission, MissionError> {
    let src = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        file: PathBuf::from(path),
        source,
    })?;
    from_toml_str(&src, path)
}

/// The door mission shipped with moca (`config/missions/door.toml`).
pub fn door() -> Mission {
    from_toml_str(DOOR_MISSION, Path::new("config/missions/door.toml"))
        .expect("the shipped door mission is valid (tested)")
}
