//! Real-time options for the sim's loop thread: SCHED_FIFO (as `chrt -f PRIO`), mlockall and a
//! 1 ns timer slack. Each is applied where permitted and reported where not; the sim runs
//! either way (a loaded host then shows up as late ticks and missed deadlines in the report).
//!
//! Call [`apply`] from the thread that runs the loop, before liblcm and the CAN socket are
//! opened, so that any helper thread they start inherits the policy (policy and timer slack are
//! per thread; mlockall is per process).
//!
//! libc directly: std has no API for these, and the calls are three.

use std::fmt;

/// What to ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1-99); `None`: keep the default policy.
    pub fifo_priority: Option<u8>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults on the tick path.
    pub mlockall: bool,
}

/// The outcome of one option.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RtOutcome {
    /// Not asked for.
    NotRequested,
    /// Applied.
    Applied,
    /// Refused by the system, with the reason.
    Failed(String),
}

/// What [`apply`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO with the requested priority.
    pub sched_fifo: RtOutcome,
    /// mlockall.
    pub mlockall: RtOutcome,
    /// Timer slack of 1 ns (the default 50 us adds to every non-real-time wake-up).
    pub timer_slack: RtOutcome,
    /// The priority asked for.
    pub priority: Option<u8>,
}

impl RtReport {
    /// Some requested option could not be applied.
    pub fn any_failed(&self) -> bool {
        [&self.sched_fifo, &self.mlockall, &self.timer_slack]
            .iter()
            .any(|o| matches!(o, RtOutcome::Failed(_)))
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let fifo = match self.priority {
            Some(p) => format!("SCHED_FIFO {p}"),
            None => "SCHED_FIFO".to_string(),
        };
        let mut first = true;
        for (name, o) in [
            (fifo.as_str(), &self.sched_fifo),
            ("mlockall", &self.mlockall),
            ("timer slack 1 ns", &self.timer_slack),
        ] {
            if !first {
                write!(f, "; ")?;
            }
            first = false;
            match o {
                RtOutcome::NotRequested => write!(f, "{name}: not requested")?,
                RtOutcome::Applied => write!(f, "{name}: applied")?,
                RtOutcome::Failed(why) => write!(f, "{name}: NOT applied ({why})")?,
            }
        }
        Ok(())
    }
}

fn os_error(what: &str, e: std::io::Error) -> String {
    let hint = match e.raw_os_error() {
        Some(libc::EPERM) => {
            ": not permitted (needs root, CAP_SYS_NICE / CAP_IPC_LOCK, or rtprio / memlock limits; \
             in a container also a real-time CPU budget)"
        }
        Some(libc::ENOMEM) => ": the memlock limit is too small (ulimit -l)",
        Some(libc::EINVAL) => ": invalid value for this machine",
        _ => "",
    };
    format!("{what}: {e}{hint}")
}

fn sched_fifo(priority: u8) -> RtOutcome {
    // SAFETY: no pointers but the parameter block, valid for the call.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    let p = priority as libc::c_int;
    if p < lo || p > hi {
        return RtOutcome::Failed(format!("priority {p} is outside {lo}..={hi}"));
    }
    let param = libc::sched_param { sched_priority: p };
    // SAFETY: pid 0 is the calling thread; param is a valid pointer for the call.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        RtOutcome::Applied
    } else {
        RtOutcome::Failed(os_error(
            &format!("sched_setscheduler(SCHED_FIFO, {p})"),
            std::io::Error::last_os_error(),
        ))
    }
}

fn lock_memory() -> RtOutcome {
    // SAFETY: no pointers involved.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        RtOutcome::Applied
    } else {
        RtOutcome::Failed(os_error(
            "mlockall(MCL_CURRENT | MCL_FUTURE)",
            std::io::Error::last_os_error(),
        ))
    }
}

fn timer_slack() -> RtOutcome {
    // SAFETY: PR_SET_TIMERSLACK takes an unsigned long by value.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    if rc == 0 {
        RtOutcome::Applied
    } else {
        RtOutcome::Failed(os_error(
            "prctl(PR_SET_TIMERSLACK, 1)",
            std::io::Error::last_os_error(),
        ))
    }
}

/// Applies `req` to the calling thread (mlockall to the process); the timer slack always.
pub fn apply(req: &RtRequest) -> RtReport {
    RtReport {
        sched_fifo: req
            .fifo_priority
            .map_or(RtOutcome::NotRequested, sched_fifo),
        mlockall: if req.mlockall {
            lock_memory()
        } else {
            RtOutcome::NotRequested
        },
        timer_slack: timer_slack(),
        priority: req.fifo_priority,
    }
}

/// The calling thread's scheduling policy and priority (`sched_getscheduler`, `sched_getparam`).
pub fn current_policy() -> (libc::c_int, libc::c_int) {
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; param is valid for the call.
    let policy = unsafe { libc::sched_getscheduler(0) };
    // SAFETY: as above.
    unsafe { libc::sched_getparam(0, &mut param) };
    (policy, param.sched_priority)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_changes_nothing_but_the_slack() {
        let before = current_policy();
        let r = apply(&RtRequest {
            fifo_priority: None,
            mlockall: false,
        });
        assert_eq!(r.sched_fifo, RtOutcome::NotRequested);
        assert_eq!(r.mlockall, RtOutcome::NotRequested);
        assert_eq!(r.timer_slack, RtOutcome::Applied);
        assert_eq!(current_policy(), before);
        assert!(r.to_string().contains("SCHED_FIFO: not requested"), "{r}");
    }

    #[test]
    fn an_impossible_priority_is_reported_not_applied() {
        // In a thread of its own: a policy change must not leak into other tests.
        let r = std::thread::spawn(|| {
            let r = apply(&RtRequest {
                fifo_priority: Some(0),
                mlockall: false,
            });
            (r, current_policy())
        })
        .join()
        .unwrap();
        match &r.0.sched_fifo {
            RtOutcome::Failed(why) => assert!(why.contains("outside"), "{why}"),
            o => panic!("{o:?}"),
        }
        assert_ne!(r.1 .0, libc::SCHED_FIFO);
        assert!(r.0.any_failed());
    }

    #[test]
    fn sched_fifo_is_applied_where_permitted_and_explained_where_not() {
        let (r, policy) = std::thread::spawn(|| {
            let r = apply(&RtRequest {
                fifo_priority: Some(10),
                mlockall: false,
            });
            (r, current_policy())
        })
        .join()
        .unwrap();
        match &r.sched_fifo {
            RtOutcome::Applied => assert_eq!(policy, (libc::SCHED_FIFO, 10)),
            RtOutcome::Failed(why) => {
                assert!(why.contains("sched_setscheduler"), "{why}");
                assert_ne!(policy.0, libc::SCHED_FIFO);
            }
            o => panic!("{o:?}"),
        }
    }
}
