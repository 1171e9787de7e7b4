//! The one configuration file of `moca` (TOML).
//!
//! Every section and every field is optional: what is missing takes the
//! paper's value (Tables II and III) or the stated default, so an empty file
//! is a valid configuration for the simulator. Unknown keys are refused
//! (`deny_unknown_fields`), so a typo never silently falls back to a default.
//!
//! Loading reports errors the way a compiler does:
//! `FILE:LINE:COLUMN: dotted.field.path: reason`. Syntax and type errors come
//! from `toml` (with their span) through `serde_path_to_error` (the field
//! path); value errors come from [`Config::validate`] and are located in the
//! file with `toml_edit`'s spans.
//!
//! The modules, one concept each:
//! - [`diag`]: [`Diag`], a diagonal written as one number or one per coordinate;
//! - [`control`], [`limits`], [`base`], [`lcm`], [`system`]: the sections (serde types)
//!   and the checks of their values;
//! - [`config`]: [`Config`], the whole file, and [`Config::validate`];
//! - [`load`]: reading, parsing and locating errors in the file ([`ConfigError`]);
//! - `params`: the configuration mapped onto the pure layers' parameters
//!   ([`Config::controller_config`], [`Config::core_params`], ...);
//! - [`mission`]: mission files.

pub mod base;
pub mod config;
pub mod control;
pub mod diag;
pub mod lcm;
pub mod limits;
pub mod load;
pub mod mission;
mod params;
pub mod stop;
pub mod system;

pub use controller::modes::Mode;
pub use moca_core::params::{Errors, FieldError};
pub use moca_core::units::VelocityUnit;

pub use base::{
    BaseSection, CanSection, DriveMode, IdentityCheckMode, IdentityFields, IdentitySection,
    WheelNodeIds,
};
pub use config::Config;
pub use control::{
    default_urdf_path, AdmittanceSection, ImpedanceSection, ModeOverride, ModelSection,
    ModesSection, NullspaceSection, WbcSection,
};
pub use diag::Diag;
pub use lcm::{check_lcm_url, ChannelsSection, LcmSection};
pub use limits::{
    ArmLimits, BaseLimits, LimitsSection, BASE_TOP_SPEED, FRANKA_TAU_MAX, FRANKA_TAU_RATE_MAX,
};
pub use load::{line_col, locate, locate_all, parse_toml, render, ConfigError};
pub use stop::StopSection;
pub use system::{
    GpioLine, Level, LogLevel, LoggingSection, MissionSection, RealtimeSection, SafetySection,
    WatchdogSection,
};
