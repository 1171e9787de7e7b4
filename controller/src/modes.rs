//! Motion modes (Tables I and II) and the sigmoid transitions between them.
//!
//! A mode is a set of diagonal weights (S_v^t, S_v^n, S_r) and a diagonal nullspace gain
//! K_n. Any positive, finite diagonal weights are allowed; [`ModeParams::validate`]
//! says which entry is wrong otherwise.
//!
//! Transitions blend the two modes' whole-body torques,
//! tau = (1 - s) tau_A + s tau_B, with s = [`sigmoid`] of the elapsed time. Because
//! J_bar^T tau_task = F_c and J_bar^T tau_null = 0 are linear and hold for each mode,
//! they hold exactly for every s (the blend is affine with weights summing to 1).
use crate::wbc::{fm, Vector10, Vector7};
use nalgebra::Vector3;

/// The four motion modes of Table I. This is the one home of the motion mode: its name
/// (files, JSON, the command line), its wire code (LCM) and its Table II row
/// ([`ModeParams::table2`]) are matched here and nowhere else; adding a mode is a new
/// variant, its arms in the matches below and its entry in [`Mode::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// Classical Loco-Manipulation: equal priority for base and arm.
    #[default]
    Clm,
    /// Locomotion: CLM weights with a higher nullspace gain (Table II; the pure form does not exist).
    Locomotion,
    /// Manipulation: priority on the arm in both tasks; the base (almost) still.
    Manipulation,
    /// Modified Loco-Manipulation: arm priority in the first task, equal in the secondary one.
    Mlm,
}

/// The number of motion modes.
pub const N_MODES: usize = 4;

impl Mode {
    /// All modes, in table order.
    pub const ALL: [Mode; N_MODES] = [Mode::Clm, Mode::Locomotion, Mode::Manipulation, Mode::Mlm];

    /// Every mode's name, in table order.
    pub const NAMES: [&'static str; N_MODES] = ["clm", "locomotion", "manipulation", "mlm"];

    /// Index in table order (0..N_MODES).
    pub fn index(self) -> usize {
        match self {
            Mode::Clm => 0,
            Mode::Locomotion => 1,
            Mode::Manipulation => 2,
            Mode::Mlm => 3,
        }
    }

    /// Lower-case name (`clm`, `locomotion`, `manipulation`, `mlm`), as in files, JSON and
    /// on the command line.
    pub fn name(self) -> &'static str {
        Self::NAMES[self.index()]
    }

    /// Parse a lower-case name (case-insensitive); `None` for an unknown mode.
    pub fn from_name(s: &str) -> Option<Mode> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
    }

    /// The wire code: `mode` of `moca.mode_cmd` and the mode members of
    /// `moca.wholebody_status` (their `MODE_*` constants; moca-core's tests check that
    /// the two agree).
    pub fn code(self) -> i8 {
        match self {
            Mode::Clm => 0,
            Mode::Locomotion => 1,
            Mode::Manipulation => 2,
            Mode::Mlm => 3,
        }
    }

    /// The mode of a wire code; `None` for a code no mode has.
    pub fn from_code(code: i8) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.code() == code)
    }
}

impl core::fmt::Display for Mode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no mode's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownMode;

impl core::fmt::Display for UnknownMode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown mode (expected one of ")?;
        for (i, n) in Mode::NAMES.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            f.write_str(n)?;
        }
        f.write_str(")")
    }
}

impl core::str::FromStr for Mode {
    type Err = UnknownMode;
    /// Exactly a lower-case name.
    fn from_str(s: &str) -> Result<Mode, UnknownMode> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or(UnknownMode)
    }
}

/// A mode is written by its lower-case name (exactly: `clm`, not `CLM`).
#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for Mode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Mode, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Mode;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a motion mode")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Mode, E> {
                s.parse().map_err(|_| E::unknown_variant(s, &Mode::NAMES))
            }
        }
        d.deserialize_str(V)
    }
}

/// Serialized as its name.
#[cfg(feature = "serde")]
impl serde::Serialize for Mode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// Which entry of [`ModeParams`] is invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamField {
    /// S_v^t.
    SvTask,
    /// S_v^n.
    SvNull,
    /// S_r.
    Sr,
    /// K_n.
    Kn,
}

/// An invalid mode parameter: which mode's field, which index, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeParamError {
    /// The entry is NaN or infinite.
    NotFinite { field: ParamField, index: usize },
    /// The entry is zero or negative (weights and gains must be positive).
    NotPositive { field: ParamField, index: usize },
}

/// Weights and gain of one mode (Table II): S_v^t, S_v^n, S_r (diagonals) and K_n (diagonal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeParams {
    /// First-task base weight S_v^t (diagonal).
    pub s_v_task: Vector3<f64>,
    /// Secondary-task base weight S_v^n (diagonal).
    pub s_v_null: Vector3<f64>,
    /// Arm weight S_r (diagonal), shared by both tasks.
    pub s_r: Vector7,
    /// Nullspace gain K_n (diagonal of the 10x10 gain).
    pub k_n: Vector10,
}

impl ModeParams {
    /// Uniform weights: S_v^t = a I, S_v^n = b I, S_r = c I, K_n = k I.
    pub fn uniform(s_v_task: f64, s_v_null: f64, s_r: f64, k_n: f64) -> Self {
        Self {
            s_v_task: Vector3::repeat(s_v_task),
            s_v_null: Vector3::repeat(s_v_null),
            s_r: Vector7::repeat(s_r),
            k_n: Vector10::repeat(k_n),
        }
    }

    /// Table II parameters of `mode`.
    pub fn table2(mode: Mode) -> Self {
        match mode {
            Mode::Clm => Self::uniform(1.0, 1.0, 1.0, 100.0),
            Mode::Locomotion => Self::uniform(1.0, 1.0, 1.0, 200.0),
            Mode::Manipulation => Self::uniform(1000.0, 1000.0, 1.0, 100.0),
            Mode::Mlm => Self::uniform(1000.0, 1.0, 1.0, 100.0),
        }
    }

    /// Every weight and gain positive and finite.
    pub fn validate(&self) -> Result<(), ModeParamError> {
        fn chk<'a>(
            field: ParamField,
            it: impl Iterator<Item = &'a f64>,
        ) -> Result<(), ModeParamError> {
            for (index, &x) in it.enumerate() {
                if !x.is_finite() {
                    return Err(ModeParamError::NotFinite { field, index });
                }
                if x <= 0.0 {
                    return Err(ModeParamError::NotPositive { field, index });
                }
            }
            Ok(())
        }
        chk(ParamField::SvTask, self.s_v_task.iter())?;
        chk(ParamField::SvNull, self.s_v_null.iter())?;
        chk(ParamField::Sr, self.s_r.iter())?;
        chk(ParamField::Kn, self.k_n.iter())
    }
}

/// Parameters of every mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeTable {
    /// Indexed by [`Mode::index`].
    pub params: [ModeParams; N_MODES],
}

impl Default for ModeTable {
    /// Table II.
    fn default() -> Self {
        Self {
            params: Mode::ALL.map(ModeParams::table2),
        }
    }
}

impl ModeTable {
    /// Parameters of `mode`.
    pub fn get(&self, mode: Mode) -> &ModeParams {
        &self.params[mode.index()]
    }

    /// Mutable parameters of `mode`.
    pub fn get_mut(&mut self, mode: Mode) -> &mut ModeParams {
        &mut self.params[mode.index()]
    }

    /// Validate every mode; the error names the first bad mode and entry.
    pub fn validate(&self) -> Result<(), (Mode, ModeParamError)> {
        for m in Mode::ALL {
            self.get(m).validate().map_err(|e| (m, e))?;
        }
        Ok(())
    }
}

/// Default steepness of the transition sigmoid.
pub const DEFAULT_STEEPNESS: f64 = 10.0;

/// Blend factor s(u), u = t / T in [0, 1]: the logistic 1 / (1 + e^{-a (u - 1/2)})
/// normalised to be exactly 0 at u <= 0 and exactly 1 at u >= 1, with steepness `a` > 0
/// (a = 10 by default; the slope ds/du at the ends is then 0.067, against a mean slope of 1,
/// so the torque blend starts and ends with a small, bounded kink). Monotone and
/// symmetric: s(1 - u) = 1 - s(u).
pub fn sigmoid(u: f64, steepness: f64) -> f64 {
    if u.is_nan() || u <= 0.0 {
        return 0.0;
    }
    if u >= 1.0 {
        return 1.0;
    }
    let a = if steepness.is_finite() && steepness > 1e-6 {
        steepness
    } else {
        1e-6
    };
    // With l(x) = 1 / (1 + e^{-a (x - 1/2)}), p = e^{-a/2} and E = e^{-a (u - 1/2)}:
    // (l(u) - l(0)) / (l(1) - l(0)) = (1 - E p) / ((1 + E) (1 - p)), two exponentials where
    // the three l's took three. Evaluated for u >= 1/2 (E in [p, 1], no overflow for any
    // steepness) and mirrored below, so s(1 - u) = 1 - s(u) holds by construction.
    let half = |u: f64| {
        let p = fm::exp(-0.5 * a);
        let e = fm::exp(-a * (u - 0.5));
        (1.0 - e * p) / ((1.0 + e) * (1.0 - p))
    };
    let s = if u >= 0.5 {
        half(u)
    } else {
        1.0 - half(1.0 - u)
    };
    s.clamp(0.0, 1.0)
}

/// State of the mode blend: the active pair (from, to), the elapsed time and duration,
/// and a pending mode latched while a transition runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeBlend {
    /// Mode blended from (s = 0).
    pub from: Mode,
    /// Mode blended to (s = 1); equal to `from` when settled.
    pub to: Mode,
    /// Time since the transition started (s).
    pub elapsed: f64,
    /// Duration of the running transition (s).
    pub duration: f64,
    /// A command received during a transition, started when it ends (mode, duration).
    pub pending: Option<(Mode, f64)>,
    /// Sigmoid steepness.
    pub steepness: f64,
}

impl ModeBlend {
    /// Settled in `mode`.
    pub fn new(mode: Mode) -> Self {
        Self {
            from: mode,
            to: mode,
            elapsed: 0.0,
            duration: 0.0,
            pending: None,
            steepness: DEFAULT_STEEPNESS,
        }
    }

    /// Settled (not transitioning).
    pub fn settled(&self) -> bool {
        self.from == self.to
    }

    /// Current blend factor s.
    pub fn s(&self) -> f64 {
        if self.settled() || self.duration <= 0.0 {
            1.0
        } else {
            sigmoid(self.elapsed / self.duration, self.steepness)
        }
    }

    /// The mode the blend is heading to (the pending one if any).
    pub fn target(&self) -> Mode {
        self.pending.map(|p| p.0).unwrap_or(self.to)
    }

    /// Command `mode` with a transition of `duration` seconds (<= 0 or non-finite: immediate
    /// when settled). While a transition runs, a command back to its `from` mode reverses it
    /// continuously (possible because s(1-u) = 1-s(u)); any other new mode is latched and
    /// starts when the running transition ends (a newer command replaces a latched one).
    pub fn command(&mut self, mode: Mode, duration: f64) {
        let duration = if duration.is_finite() && duration > 0.0 {
            duration
        } else {
            0.0
        };
        if self.settled() {
            self.pending = None;
            if mode != self.to {
                self.from = self.to;
                self.to = mode;
                self.elapsed = 0.0;
                self.duration = duration;
                if duration == 0.0 {
                    self.from = mode;
                }
            }
            return;
        }
        if mode == self.to {
            self.pending = None;
        } else if mode == self.from && self.pending.is_none() && self.duration > 0.0 {
            // Reverse: same s now, running the other way over the remaining time.
            let u = (self.elapsed / self.duration).clamp(0.0, 1.0);
            core::mem::swap(&mut self.from, &mut self.to);
            self.elapsed = (1.0 - u) * self.duration;
        } else if self.pending.map(|p| p.0) != Some(mode) {
            self.pending = Some((mode, duration));
        }
    }

    /// Advance by `dt` seconds; finishes a transition and starts a latched one.
    pub fn advance(&mut self, dt: f64) {
        if self.settled() {
            return;
        }
        if dt.is_finite() && dt > 0.0 {
            self.elapsed += dt;
        }
        if self.elapsed >= self.duration {
            self.from = self.to;
            self.elapsed = 0.0;
            if let Some((m, d)) = self.pending.take() {
                self.command(m, d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two-exponential sigmoid is the normalised logistic it replaced (three l's), to
    /// round-off, from the shallowest steepness the function accepts to one where e^{a/2}
    /// overflows (the old form's l(0) is then 0, exactly).
    #[test]
    fn sigmoid_is_the_normalised_logistic() {
        let reference = |u: f64, a: f64| {
            let l = |x: f64| 1.0 / (1.0 + fm::exp(-a * (x - 0.5)));
            ((l(u) - l(0.0)) / (l(1.0) - l(0.0))).clamp(0.0, 1.0)
        };
        let mut worst = 0.0f64;
        for a in [1e-6, 1e-3, 0.1, 1.0, 5.0, 10.0, 30.0, 100.0, 1e3, 1e4] {
            // Cancellation in l(1) - l(0) (and in 1 - p) costs the shallow ones digits.
            let tol = if a < 0.1 { 1e-6 / a * 1e-9 } else { 1e-14 };
            for k in 0..=1000 {
                let u = k as f64 / 1000.0;
                let (got, want) = (sigmoid(u, a), reference(u, a));
                let err = (got - want).abs();
                assert!(err <= tol.max(1e-14), "a {a}, u {u}: {got} vs {want}");
                if a >= 0.1 {
                    worst = worst.max(err);
                }
            }
        }
        assert!(
            worst > 0.0,
            "identical everywhere: the test compares nothing"
        );
    }

    /// `Mode::ALL` is in index order: tables built by mapping over it (the controller's
    /// per-mode weights, `NAMES`) are indexed by `Mode::index`.
    #[test]
    fn all_is_in_index_order() {
        for (i, m) in Mode::ALL.into_iter().enumerate() {
            assert_eq!(m.index(), i, "{m:?}");
            assert_eq!(Mode::NAMES[i], m.name());
        }
    }
}
