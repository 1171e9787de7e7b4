//! Parameter errors: which parameter (a dotted path as a file would write it, e.g.
//! `limits.base.max_velocity` or `modes.clm.s_r[2]`) and why. The pure layer's parameter
//! types validate themselves with these; the file layer (moca-config) adds where in the
//! file the parameter was written.

use std::fmt;

/// One thing wrong with one field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `limits.base.max_velocity` or `modes.clm.s_r[2]`.
    pub path: String,
    /// What is wrong, for a person.
    pub reason: String,
    /// 1-based line and column in the file, when a file layer located the field.
    pub line_col: Option<(usize, usize)>,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}", self.reason)
        } else {
            write!(f, "{}: {}", self.path, self.reason)
        }
    }
}

/// Collects field errors during validation.
#[derive(Debug, Default)]
pub struct Errors(pub Vec<FieldError>);

impl Errors {
    /// Record that `path` is wrong because of `reason`.
    pub fn push(&mut self, path: impl Into<String>, reason: impl Into<String>) {
        self.0.push(FieldError {
            path: path.into(),
            reason: reason.into(),
            line_col: None,
        });
    }

    /// `value` must be finite and > 0.
    pub fn positive(&mut self, path: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.push(
                path,
                format!("must be a positive finite number, got {value}"),
            );
        }
    }

    /// Every element must be finite and > 0.
    pub fn positive_all(&mut self, path: &str, values: &[f64]) {
        for (i, &v) in values.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                self.push(
                    format!("{path}[{i}]"),
                    format!("must be a positive finite number, got {v}"),
                );
            }
        }
    }

    /// `value` must be finite and >= 0.
    pub fn non_negative(&mut self, path: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.push(path, format!("must be a finite number >= 0, got {value}"));
        }
    }

    /// Every element must be finite.
    pub fn finite_all(&mut self, path: &str, values: &[f64]) {
        for (i, &v) in values.iter().enumerate() {
            if !v.is_finite() {
                self.push(format!("{path}[{i}]"), format!("must be finite, got {v}"));
            }
        }
    }

    /// `lo <= value <= hi` (and finite).
    pub fn in_range(&mut self, path: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.push(path, format!("must be in [{lo}, {hi}], got {value}"));
        }
    }
}
