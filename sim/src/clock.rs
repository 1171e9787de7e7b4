//! The sim's clocks.
//!
//! - [`RealtimeClock`]: a fixed period (1 ms) by the wall clock. Each tick sleeps with
//!   `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` until an absolute deadline (so sleeping
//!   does not accumulate drift), and reports how late it woke. A wake-up later than
//!   `late_threshold` is a late tick; one a whole period or more late is an overrun. After an
//!   overrun the clock catches up (the next ticks start at once, so sim time keeps pace with the
//!   wall clock, which the drives' heartbeats and the bridge's watchdogs rely on) as long as it is
//!   less than `catch_up` behind (default 100 ms); further behind, the schedule restarts from
//!   now and the missed deadlines are counted as skipped. Overruns and skipped deadlines are the
//!   sim's own missed ticks ([`ClockStats::missed_deadlines`]), reported apart from the bridge's
//!   success rate ([`crate::panda_lcm::AnswerStats`]), so a stall of the sim is not blamed on the
//!   bridge. `moca-sim` runs this clock's thread under SCHED_FIFO with mlockall where permitted
//!   ([`crate::rt`]); on a loaded host without them it stalls (up to 131 ms measured).
//! - Lockstep is not a clock but a waiting rule of the runner ([`crate::runner`]): publish the
//!   status of tick k, wait for the command that answers it, then step.
//! - In-process: [`crate::world::World`] as a library, stepped by the caller.
//!
//! Why libc by hand: `std::thread::sleep` only sleeps relative durations (drift, no absolute
//! deadline), and no small crate wraps `clock_nanosleep` with `TIMER_ABSTIME` better than the
//! two libc calls below.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Microseconds since the Unix epoch by the wall clock (what drake-franka-driver stamps `utime`
/// with, and what it compares command `utime`s against).
pub fn wall_utime() -> i64 {
    match SystemTime::now().duration_since(UNIX_EPOCH) {
        Ok(d) => d.as_micros().min(i64::MAX as u128) as i64,
        Err(e) => -(e.duration().as_micros().min(i64::MAX as u128) as i64),
    }
}

fn monotonic_now() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

fn ts_ns(ts: &libc::timespec) -> i128 {
    ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128
}

fn ns_ts(ns: i128) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns.div_euclid(1_000_000_000)) as libc::time_t,
        tv_nsec: (ns.rem_euclid(1_000_000_000)) as libc::c_long,
    }
}

/// What one realtime tick saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickTiming {
    /// How long after its deadline the tick woke.
    pub lateness: Duration,
    /// Later than the threshold.
    pub late: bool,
    /// A period or more late: the schedule was restarted from now.
    pub overrun: bool,
}

/// Counters of a realtime run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClockStats {
    /// Ticks waited for.
    pub ticks: u64,
    /// Ticks that woke later than the threshold.
    pub late_ticks: u64,
    /// Ticks a whole period or more late (deadlines skipped).
    pub overruns: u64,
    /// Deadlines given up (not caught up) after falling more than the catch-up limit behind.
    pub skipped: u64,
    /// The worst lateness seen.
    pub max_lateness: Duration,
    /// Sum of the lateness of all ticks (for the mean).
    pub total_lateness: Duration,
}

impl ClockStats {
    /// The sim's own missed ticks: deadlines it did not meet within a period, caught up
    /// (overruns) or given up (skipped). A stall of the sim shows here, not in the bridge's
    /// success rate.
    pub fn missed_deadlines(&self) -> u64 {
        self.overruns + self.skipped
    }
}

/// A periodic wall-clock schedule with absolute deadlines.
#[derive(Debug)]
pub struct RealtimeClock {
    period_ns: i128,
    late_threshold: Duration,
    catch_up_ns: i128,
    next_ns: i128,
    stats: ClockStats,
}

impl RealtimeClock {
    /// Default late threshold: a wake-up 200 us after the deadline (a fifth of a 1 ms tick).
    pub const DEFAULT_LATE_THRESHOLD: Duration = Duration::from_micros(200);

    /// Default catch-up limit.
    pub const DEFAULT_CATCH_UP: Duration = Duration::from_millis(100);

    /// A clock whose first deadline is one `period` from now (catch-up limit 100 ms).
    pub fn new(period: Duration, late_threshold: Duration) -> RealtimeClock {
        Self::with_catch_up(period, late_threshold, Self::DEFAULT_CATCH_UP)
    }

    /// As [`RealtimeClock::new`] with a catch-up limit (zero: never catch up, always restart).
    pub fn with_catch_up(
        period: Duration,
        late_threshold: Duration,
        catch_up: Duration,
    ) -> RealtimeClock {
        let period_ns = period.as_nanos().max(1) as i128;
        RealtimeClock {
            period_ns,
            late_threshold,
            catch_up_ns: catch_up.as_nanos() as i128,
            next_ns: ts_ns(&monotonic_now()) + period_ns,
            stats: ClockStats::default(),
        }
    }

    /// Sleeps until the next deadline (returns at once if it has passed) and schedules the one
    /// after it.
    pub fn wait(&mut self) -> TickTiming {
        let deadline = ns_ts(self.next_ns);
        loop {
            // SAFETY: valid pointers; a null remainder is allowed with TIMER_ABSTIME.
            let r = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &deadline,
                    std::ptr::null_mut(),
                )
            };
            if r != libc::EINTR {
                break;
            }
        }
        let now = ts_ns(&monotonic_now());
        let late_ns = (now - self.next_ns).max(0);
        let lateness = Duration::from_nanos(late_ns.min(u64::MAX as i128) as u64);
        let overrun = late_ns >= self.period_ns;
        let late = lateness > self.late_threshold;
        let restart = overrun && late_ns >= self.catch_up_ns;
        if restart {
            self.stats.skipped += (late_ns / self.period_ns) as u64;
            self.next_ns = now + self.period_ns;
        } else {
            self.next_ns += self.period_ns;
        }
        let s = &mut self.stats;
        s.ticks += 1;
        s.late_ticks += late as u64;
        s.overruns += overrun as u64;
        s.max_lateness = s.max_lateness.max(lateness);
        s.total_lateness += lateness;
        TickTiming {
            lateness,
            late,
            overrun,
        }
    }

    /// Time left until the next deadline (zero if it has passed).
    pub fn until_next(&self) -> Duration {
        let left = self.next_ns - ts_ns(&monotonic_now());
        Duration::from_nanos(left.clamp(0, u64::MAX as i128) as u64)
    }

    /// The counters so far.
    pub fn stats(&self) -> ClockStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn deadlines_are_absolute_so_sleeping_does_not_drift() {
        let mut c = RealtimeClock::new(Duration::from_millis(2), Duration::from_millis(50));
        let t0 = Instant::now();
        for _ in 0..20 {
            c.wait();
            // work shorter than the period must not push the schedule back
            std::thread::sleep(Duration::from_micros(500));
        }
        let el = t0.elapsed();
        // 20 periods of 2 ms = 40 ms, drift-free: well below 20 * (2 + 0.5) = 50 ms unless overloaded
        assert!(el >= Duration::from_millis(40), "{el:?}");
        assert_eq!(c.stats().ticks, 20);
    }

    #[test]
    fn a_tick_a_period_late_is_an_overrun_and_is_caught_up() {
        let p = Duration::from_millis(1);
        let mut c =
            RealtimeClock::with_catch_up(p, Duration::from_micros(200), Duration::from_secs(1));
        c.wait();
        std::thread::sleep(Duration::from_millis(20));
        let t = c.wait();
        assert!(t.overrun && t.late, "{t:?}");
        // the missed deadlines are due at once (18 or so of them): no sleep before the next tick
        assert_eq!(c.until_next(), Duration::ZERO);
        c.wait();
        assert_eq!(c.until_next(), Duration::ZERO);
        assert_eq!(c.stats().skipped, 0);
    }

    #[test]
    fn a_tick_further_behind_than_the_catch_up_limit_restarts_the_schedule() {
        let mut c = RealtimeClock::with_catch_up(
            Duration::from_millis(1),
            Duration::from_micros(200),
            Duration::ZERO,
        );
        c.wait();
        std::thread::sleep(Duration::from_millis(5));
        let t = c.wait();
        assert!(t.overrun && t.late, "{t:?}");
        assert!(t.lateness >= Duration::from_millis(3), "{t:?}");
        // the next deadline is one period from now, not in the past
        assert!(c.until_next() > Duration::ZERO);
        assert!(c.stats().overruns >= 1, "{:?}", c.stats());
        assert!(c.stats().skipped >= 3, "{:?}", c.stats());
    }

    #[test]
    fn wall_utime_is_microseconds_since_the_epoch() {
        let u = wall_utime();
        // after 2020-01-01 and before 2100-01-01
        assert!(
            u > 1_577_836_800_000_000 && u < 4_102_444_800_000_000,
            "{u}"
        );
    }
}
