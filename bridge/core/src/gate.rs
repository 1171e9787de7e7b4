//! Who may command the robot over LCM (issue 12): the checks every incoming operator command
//! passes before it can act, per channel, in the order they cost (a flood is dropped before it
//! is decoded):
//!
//! 1. rate: a token bucket per channel ([`GateConfig::rate_hz`], [`GateConfig::burst`]);
//!    excess is dropped and counted, so a flood on one channel neither starves PANDA_STATUS
//!    nor the other channels;
//! 2. (the link decodes the message);
//! 3. freshness: its `utime` (the sender's wall clock) within [`GateConfig::window_us`] of the
//!    bridge's wall clock: a replayed log (`lcm-logplayer`) or a delayed message is refused;
//! 4. order: its `utime` later than the last accepted on that channel: a replay within the
//!    window, or a second sender behind the first, is refused.
//!
//! LCM itself has no authentication: anyone who reaches the multicast group can publish. These
//! checks bound what a careless or replaying sender can do; who can reach the group is the
//! network's (README, "Who may move the robot"). MOCA_STOP passes no gate: a stop from
//! anywhere always stops.
use core::fmt;

/// The gate's parameters (`[lcm.commands]` in the configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    /// Largest |bridge wall clock - command utime| accepted (µs).
    pub window_us: i64,
    /// Sustained commands per second per channel.
    pub rate_hz: f64,
    /// Commands a channel may send at once above the rate.
    pub burst: f64,
}

impl Default for GateConfig {
    /// 0.5 s window, 50 commands/s, bursts of 10.
    fn default() -> Self {
        GateConfig {
            window_us: 500_000,
            rate_hz: 50.0,
            burst: 10.0,
        }
    }
}

/// Why a command did not pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateRefusal {
    /// Above the channel's rate (dropped before decoding).
    RateLimited,
    /// Its utime is this far behind the bridge's clock (µs): replayed or delayed.
    Stale { age_us: i64 },
    /// Its utime is this far ahead of the bridge's clock (µs).
    Future { ahead_us: i64 },
    /// Not later than the last accepted command on the channel (utimes, µs).
    OutOfOrder { utime: i64, last: i64 },
}

impl fmt::Display for GateRefusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            GateRefusal::RateLimited => write!(f, "above the channel's rate limit (dropped)"),
            GateRefusal::Stale { age_us } => write!(
                f,
                "utime {:.3} s behind this PC's clock: a replayed or delayed command (is the sender's clock synchronised?)",
                age_us as f64 / 1e6
            ),
            GateRefusal::Future { ahead_us } => write!(
                f,
                "utime {:.3} s ahead of this PC's clock (is the sender's clock synchronised?)",
                ahead_us as f64 / 1e6
            ),
            GateRefusal::OutOfOrder { utime, last } => write!(
                f,
                "utime {utime} not after the last accepted on this channel ({last}): replayed, or a second sender"
            ),
        }
    }
}

/// One channel's gate state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChannelGate {
    last_utime: Option<i64>,
    tokens: f64,
    refilled_at_us: Option<i64>,
}

impl ChannelGate {
    /// Step 1, before decoding: takes a token at `now_us` (the bridge's wall clock) or refuses.
    pub fn admit_rate(&mut self, cfg: &GateConfig, now_us: i64) -> Result<(), GateRefusal> {
        let tokens = match self.refilled_at_us {
            None => cfg.burst,
            Some(t) => {
                let dt = (now_us.saturating_sub(t)).max(0) as f64 * 1e-6;
                (self.tokens + dt * cfg.rate_hz).min(cfg.burst)
            }
        };
        self.refilled_at_us = Some(now_us);
        if tokens >= 1.0 {
            self.tokens = tokens - 1.0;
            Ok(())
        } else {
            self.tokens = tokens;
            Err(GateRefusal::RateLimited)
        }
    }

    /// Steps 3 and 4, after decoding: the command's `utime` against the bridge's wall clock
    /// `now_us` and the last accepted one; accepted, it becomes the last.
    pub fn admit_utime(
        &mut self,
        cfg: &GateConfig,
        utime: i64,
        now_us: i64,
    ) -> Result<(), GateRefusal> {
        let d = now_us.saturating_sub(utime);
        if d > cfg.window_us {
            return Err(GateRefusal::Stale { age_us: d });
        }
        if -d > cfg.window_us {
            return Err(GateRefusal::Future { ahead_us: -d });
        }
        if let Some(last) = self.last_utime {
            if utime <= last {
                return Err(GateRefusal::OutOfOrder { utime, last });
            }
        }
        self.last_utime = Some(utime);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOW: i64 = 1_800_000_000_000_000;

    #[test]
    fn a_fresh_command_passes_and_a_replay_does_not() {
        let cfg = GateConfig::default();
        let mut g = ChannelGate::default();
        assert_eq!(g.admit_utime(&cfg, NOW - 1_000, NOW), Ok(()));
        // the same message again (a replay within the window)
        assert_eq!(
            g.admit_utime(&cfg, NOW - 1_000, NOW + 10),
            Err(GateRefusal::OutOfOrder {
                utime: NOW - 1_000,
                last: NOW - 1_000
            })
        );
        // a log recorded a minute ago
        let mut g = ChannelGate::default();
        assert_eq!(
            g.admit_utime(&cfg, NOW - 60_000_000, NOW),
            Err(GateRefusal::Stale { age_us: 60_000_000 })
        );
        assert!(matches!(
            g.admit_utime(&cfg, NOW + 10_000_000, NOW),
            Err(GateRefusal::Future { .. })
        ));
        // refusals do not move the channel's order
        assert_eq!(g.admit_utime(&cfg, NOW, NOW), Ok(()));
        assert_eq!(g.admit_utime(&cfg, NOW + 1, NOW + 5), Ok(()));
    }

    #[test]
    fn the_rate_is_bounded_with_a_burst() {
        let cfg = GateConfig {
            rate_hz: 100.0,
            burst: 5.0,
            ..GateConfig::default()
        };
        let mut g = ChannelGate::default();
        // 20 000 msg/s for one second: the burst, then 100 per second
        let mut passed = 0;
        for k in 0..20_000i64 {
            if g.admit_rate(&cfg, NOW + k * 50).is_ok() {
                passed += 1;
            }
        }
        assert!((100..=106).contains(&passed), "{passed} passed");
        // after a quiet second the burst is back, not more
        let later = NOW + 2_000_000;
        let burst = (0..10)
            .filter(|_| g.admit_rate(&cfg, later).is_ok())
            .count();
        assert_eq!(burst, 5);
    }
}
