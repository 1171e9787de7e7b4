//! Loading: read and parse a TOML file, and locate every error in it
//! (`FILE:LINE:COL: field.path: reason`).

use std::path::{Path, PathBuf};

use crate::{Config, FieldError};

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why it could not be read.
        #[source]
        source: std::io::Error,
    },
    /// The file is not TOML, or a value has the wrong type or an unknown key.
    #[error("{}", render(file, std::slice::from_ref(error)))]
    Parse {
        /// The file.
        file: PathBuf,
        /// The error, located.
        error: FieldError,
    },
    /// The file parsed, but values are invalid (all of them are listed).
    #[error("{}", render(file, errors))]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Every invalid value, located.
        errors: Vec<FieldError>,
    },
}

impl ConfigError {
    /// Every field error (one for a parse error, none for an I/O error).
    pub fn field_errors(&self) -> &[FieldError] {
        match self {
            ConfigError::Io { .. } => &[],
            ConfigError::Parse { error, .. } => std::slice::from_ref(error),
            ConfigError::Invalid { errors, .. } => errors,
        }
    }
}

/// `FILE:LINE:COL: path: reason`, one line per error.
pub fn render(file: &Path, errors: &[FieldError]) -> String {
    let mut out = String::new();
    for (i, e) in errors.iter().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        match e.line_col {
            Some((l, c)) => out.push_str(&format!("{}:{l}:{c}: {e}", file.display())),
            None => out.push_str(&format!("{}: {e}", file.display())),
        }
    }
    out
}

/// 1-based line and column of a byte offset.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = src.get(..offset).unwrap_or(src);
    let offset = before.len();
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, col)
}

/// The byte span of a dotted path (`a.b[2].c`) in a TOML document, or of
/// its nearest ancestor that is in the document.
pub fn locate(src: &str, path: &str) -> Option<std::ops::Range<usize>> {
    let doc = toml_edit::ImDocument::parse(src).ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut best = None;
    for seg in split_path(path) {
        let next = match seg {
            Seg::Key(k) => item.get(k),
            Seg::Index(i) => item.get(i),
        };
        match next {
            Some(n) => {
                item = n;
                if let Some(s) = item_span(item) {
                    best = Some(s);
                }
            }
            None => break,
        }
    }
    best
}

/// The span of an item, whatever its kind.
fn item_span(item: &toml_edit::Item) -> Option<std::ops::Range<usize>> {
    match item {
        toml_edit::Item::Value(v) => v.span(),
        toml_edit::Item::Table(t) => t.span(),
        toml_edit::Item::ArrayOfTables(a) => a.span(),
        toml_edit::Item::None => None,
    }
}

/// One segment of a dotted path.
enum Seg<'a> {
    /// `.key`
    Key(&'a str),
    /// `[index]`
    Index(usize),
}

/// `a.b[2].c` as its segments (`a`, `b`, `[2]`, `c`).
fn split_path(path: &str) -> Vec<Seg<'_>> {
    let mut out = Vec::new();
    for part in path.split('.').filter(|p| !p.is_empty()) {
        let (key, mut rest) = match part.find('[') {
            Some(p) => (&part[..p], &part[p..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            out.push(Seg::Key(key));
        }
        while let Some(close) = rest.find(']') {
            if let Ok(i) = rest[1..close].parse() {
                out.push(Seg::Index(i));
            }
            rest = &rest[close + 1..];
        }
    }
    out
}

/// Deserialize `src` as `T`, turning a failure into a located [`FieldError`].
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    src: &str,
    file: &Path,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::new(src);
    serde_path_to_error::deserialize(de).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        let line_col = inner.span().map(|s| line_col(src, s.start));
        let path = if path == "." { String::new() } else { path };
        ConfigError::Parse {
            file: file.to_path_buf(),
            error: FieldError {
                path,
                reason: inner.message().trim().to_string(),
                line_col,
            },
        }
    })
}

/// Give each error the line and column of its field (or nearest ancestor).
pub fn locate_all(src: &str, mut errors: Vec<FieldError>) -> Vec<FieldError> {
    for e in &mut errors {
        if e.line_col.is_none() {
            e.line_col = locate(src, &e.path).map(|s| line_col(src, s.start));
        }
    }
    errors
}

impl Config {
    /// Read, parse and validate `path`; relative paths inside are resolved
    /// against the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let src = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Config::from_toml_str(&src, path, dir)
    }

    /// Parse and validate `src` (named `file` in errors); relative paths are
    /// resolved against `dir`.
    pub fn from_toml_str(src: &str, file: &Path, dir: &Path) -> Result<Config, ConfigError> {
        let mut cfg = parse_toml::<Config>(src, file)?;
        cfg.resolve_paths(dir);
        let errors = cfg.validate();
        if errors.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                errors: locate_all(src, errors),
            })
        }
    }

    /// Make the file's relative paths (URDF, mission, log file) relative to `dir`.
    fn resolve_paths(&mut self, dir: &Path) {
        let abs = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                dir.join(p)
            }
        };
        self.model.urdf = abs(&self.model.urdf);
        if let Some(f) = &self.mission.file {
            self.mission.file = Some(abs(f));
        }
        if let Some(f) = &self.logging.file {
            self.logging.file = Some(abs(f));
        }
    }
}

/// The unit tests' parser: `src` as the file `test.toml` in `/cfg`.
#[cfg(test)]
pub(crate) fn tests_parse(src: &str) -> Result<Config, ConfigError> {
    Config::from_toml_str(src, Path::new("test.toml"), Path::new("/cfg"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tests_parse as parse;

    #[test]
    fn relative_paths_follow_the_file() {
        let c = parse("[model]\nurdf = \"a/b.urdf\"\n[mission]\nfile = \"m.toml\"\n").unwrap();
        assert_eq!(c.model.urdf, Path::new("/cfg/a/b.urdf"));
        assert_eq!(c.mission.file.as_deref(), Some(Path::new("/cfg/m.toml")));
    }

    #[test]
    fn value_error_names_field_and_line() {
        let src = "[limits]\n[limits.base]\nmax_velocity = -1.0\n";
        let err = parse(src).unwrap_err();
        let fe = err.field_errors();
        assert_eq!(fe.len(), 1, "{err}");
        assert_eq!(fe[0].path, "limits.base.max_velocity");
        assert!(fe[0].reason.contains("got -1"), "{}", fe[0].reason);
        assert_eq!(fe[0].line_col.map(|l| l.0), Some(3));
        assert!(err.to_string().starts_with("test.toml:3:"), "{err}");
    }

    #[test]
    fn element_error_points_at_the_element() {
        let src = "[modes.clm]\ns_r = [1, 1, 0, 1, 1, 1, 1]\n";
        let err = parse(src).unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "modes.clm.s_r[2]");
        assert_eq!(fe.line_col, Some((2, 14)));
    }

    #[test]
    fn unknown_key_is_refused_with_its_path() {
        let err = parse("[watchdog]\nstatus_timeout = 5\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert!(matches!(err, ConfigError::Parse { .. }));
        assert_eq!(fe.path, "watchdog.status_timeout");
        assert!(
            fe.reason.contains("unknown field `status_timeout`"),
            "{}",
            fe.reason
        );
        assert_eq!(fe.line_col.map(|l| l.0), Some(2));
    }

    #[test]
    fn wrong_type_names_the_field() {
        let err = parse("[can]\nbase_divider = \"ten\"\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "can.base_divider");
        assert_eq!(fe.line_col.map(|l| l.0), Some(2));
        let err = parse("[impedance]\nk_tra = [1, 2]\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "impedance.k_tra");
    }

    #[test]
    fn identity_errors_name_file_field_and_reason() {
        let err = parse("[base]\nidentity_check = \"strict\"\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "base.identity_check");
        assert!(
            fe.reason.contains("needs an expected identity"),
            "{}",
            fe.reason
        );
        assert!(err.to_string().starts_with("test.toml:2:"), "{err}");
        let err = parse("[base]\nidentity_check = \"loose\"\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "base.identity_check");
        let err = parse("[base.identity.front_left]\nserial = 3\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "base.identity.front_left.serial");
        assert!(
            fe.reason.contains("unknown field `serial`"),
            "{}",
            fe.reason
        );
        let err = parse("[base.identity]\nvendor_id = -1\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "base.identity.vendor_id");
        assert!(
            parse("[base]\nidentity_check = \"strict\"\n[base.identity]\nvendor_id = 1\n").is_ok()
        );
    }

    #[test]
    fn syntax_error_has_a_line() {
        let err = parse("[can\n").unwrap_err();
        assert_eq!(err.field_errors()[0].line_col.map(|l| l.0), Some(1));
    }

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }
}
