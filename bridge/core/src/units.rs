//! Wheel speeds (rad/s of the wheel) to and from the drives' units
//! (0x60FF target velocity, 0x606C velocity actual, 0x6064 position actual),
//! with the gear ratio, the encoder resolution and each drive's mounting
//! direction from `[base]`. Pure, allocation-free.

use crate::drives::{PerWheel, N_DRIVES};

/// The unit of the drives' velocity objects (0x60FF, 0x606C).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(rename_all = "snake_case")
)]
pub enum VelocityUnit {
    /// Motor revolutions per minute.
    Rpm,
    /// Encoder counts per second.
    CountsPerSecond,
    /// Motor milliradians per second.
    MilliradPerSecond,
}

/// What a drive's numbers mean: the gear, the encoder, the velocity unit and each wheel's
/// mounting direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitParams {
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// Encoder counts per motor revolution.
    pub encoder_counts_per_rev: u32,
    /// Unit of the drives' velocity objects.
    pub velocity_unit: VelocityUnit,
    /// +1 or -1 per wheel: -1 where a drive is mounted mirrored.
    pub wheel_direction: PerWheel<i8>,
}

/// The conversion for the wheels (in [`crate::drives::Wheel::ALL`] order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveUnits {
    /// Drive velocity units per wheel rad/s (before the direction sign).
    per_rad_s: f64,
    /// Encoder counts per wheel radian.
    counts_per_rad: f64,
    direction: PerWheel<f64>,
}

impl DriveUnits {
    /// From validated parameters (positive ratio and resolution, directions ±1).
    pub fn new(b: &UnitParams) -> DriveUnits {
        let motor_rad_per_wheel_rad = b.gear_ratio;
        let counts_per_motor_rev = b.encoder_counts_per_rev as f64;
        let tau = 2.0 * std::f64::consts::PI;
        let per_rad_s = match b.velocity_unit {
            VelocityUnit::Rpm => motor_rad_per_wheel_rad * 60.0 / tau,
            VelocityUnit::CountsPerSecond => motor_rad_per_wheel_rad * counts_per_motor_rev / tau,
            VelocityUnit::MilliradPerSecond => motor_rad_per_wheel_rad * 1000.0,
        };
        DriveUnits {
            per_rad_s,
            counts_per_rad: motor_rad_per_wheel_rad * counts_per_motor_rev / tau,
            direction: b.wheel_direction.map(|d| d as f64),
        }
    }

    /// Target velocities for 0x60FF from wheel speeds (rad/s), rounded and
    /// saturated to i32; a non-finite speed gives 0 (stop).
    pub fn to_drive(&self, wheel_rad_s: &PerWheel<f64>) -> PerWheel<i32> {
        let mut out = [0i32; N_DRIVES];
        for i in 0..N_DRIVES {
            let v = wheel_rad_s[i] * self.per_rad_s * self.direction[i];
            out[i] = if v.is_finite() {
                v.round().clamp(i32::MIN as f64, i32::MAX as f64) as i32
            } else {
                0
            };
        }
        out
    }

    /// Wheel speeds (rad/s) from 0x606C velocity actual values.
    pub fn from_drive(&self, drive: &PerWheel<i32>) -> PerWheel<f64> {
        let mut out = [0.0; N_DRIVES];
        for i in 0..N_DRIVES {
            out[i] = drive[i] as f64 * self.direction[i] / self.per_rad_s;
        }
        out
    }

    /// Wheel angles (rad) from 0x6064 position actual values (counts).
    pub fn wheel_angles(&self, counts: &PerWheel<i32>) -> PerWheel<f64> {
        let mut out = [0.0; N_DRIVES];
        for i in 0..N_DRIVES {
            out[i] = counts[i] as f64 * self.direction[i] / self.counts_per_rad;
        }
        out
    }

    /// One drive unit of velocity, in wheel rad/s (the resolution of a command).
    pub fn resolution_rad_s(&self) -> f64 {
        1.0 / self.per_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn base(unit: VelocityUnit) -> UnitParams {
        UnitParams {
            gear_ratio: 24.0,
            encoder_counts_per_rev: 4096,
            velocity_unit: unit,
            wheel_direction: [1, -1, 1, -1],
        }
    }

    #[test]
    fn one_wheel_rev_per_second_in_each_unit() {
        let w = [2.0 * PI, 2.0 * PI, 2.0 * PI, 2.0 * PI];
        // 1 wheel rev/s = 24 motor rev/s = 1440 rpm.
        assert_eq!(
            DriveUnits::new(&base(VelocityUnit::Rpm)).to_drive(&w),
            [1440, -1440, 1440, -1440]
        );
        // = 24 * 4096 counts/s.
        assert_eq!(
            DriveUnits::new(&base(VelocityUnit::CountsPerSecond)).to_drive(&w),
            [98304, -98304, 98304, -98304]
        );
        // = 24 * 2 pi rad/s of the motor, in mrad/s.
        let m = DriveUnits::new(&base(VelocityUnit::MilliradPerSecond)).to_drive(&w)[0];
        assert_eq!(m, (24.0 * 2.0 * PI * 1000.0f64).round() as i32);
    }

    #[test]
    fn round_trip_within_one_unit_and_bad_values_stop() {
        for unit in [
            VelocityUnit::Rpm,
            VelocityUnit::CountsPerSecond,
            VelocityUnit::MilliradPerSecond,
        ] {
            let u = DriveUnits::new(&base(unit));
            let w = [1.234, -0.5, 3.0, 0.0];
            let back = u.from_drive(&u.to_drive(&w));
            for i in 0..N_DRIVES {
                assert!(
                    (back[i] - w[i]).abs() <= 0.5 * u.resolution_rad_s() + 1e-12,
                    "{unit:?} {i}"
                );
            }
            assert_eq!(
                u.to_drive(&[f64::NAN, f64::INFINITY, 1e300, -1e300]),
                [0, 0, i32::MAX, i32::MAX] // rear right is mounted mirrored
            );
        }
    }

    #[test]
    fn encoder_counts_to_wheel_angle() {
        let u = DriveUnits::new(&base(VelocityUnit::Rpm));
        // One wheel revolution is 24 * 4096 counts.
        let a = u.wheel_angles(&[98304, 98304, -49152, 0]);
        assert!((a[0] - 2.0 * PI).abs() < 1e-12);
        assert!((a[1] + 2.0 * PI).abs() < 1e-12);
        assert!((a[2] + PI).abs() < 1e-12);
        assert_eq!(a[3], 0.0);
    }
}
