//! Real-time options for the control thread: SCHED_FIFO priority, CPU
//! affinity, mlockall. Each is applied where permitted and reported where
//! not; [`RealtimeReport::refused`] says whether `realtime.required` makes
//! that fatal. Call [`apply`] from the control thread itself (policy and
//! affinity are per thread; mlockall is per process).
//!
//! libc directly: std has no API for these, and the calls are three.

use std::fmt;

use moca_config::RealtimeSection;

/// The outcome of one option.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Not asked for.
    NotRequested,
    /// Applied.
    Applied,
    /// Refused by the system, with the reason.
    Failed(String),
}

/// What [`apply`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeReport {
    pub sched_fifo: Outcome,
    pub affinity: Outcome,
    pub mlockall: Outcome,
}

impl RealtimeReport {
    /// Some requested option could not be applied.
    pub fn any_failed(&self) -> bool {
        [&self.sched_fifo, &self.affinity, &self.mlockall]
            .iter()
            .any(|o| matches!(o, Outcome::Failed(_)))
    }

    /// The options that failed, when the configuration requires them all
    /// (`realtime.required`), as one message; `None` when running may go on.
    pub fn refused(&self, cfg: &RealtimeSection) -> Option<String> {
        (cfg.required && self.any_failed()).then(|| self.to_string())
    }
}

impl fmt::Display for RealtimeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (name, o) in [
            ("SCHED_FIFO", &self.sched_fifo),
            ("CPU affinity", &self.affinity),
            ("mlockall", &self.mlockall),
        ] {
            if !first {
                write!(f, "; ")?;
            }
            first = false;
            match o {
                Outcome::NotRequested => write!(f, "{name}: not requested")?,
                Outcome::Applied => write!(f, "{name}: applied")?,
                Outcome::Failed(why) => write!(f, "{name}: NOT applied ({why})")?,
            }
        }
        Ok(())
    }
}

fn errno_text(what: &str) -> String {
    let e = std::io::Error::last_os_error();
    let hint = match e.raw_os_error() {
        Some(libc::EPERM) => ": needs root, CAP_SYS_NICE/CAP_IPC_LOCK or an rtprio/memlock limit in /etc/security/limits.conf",
        Some(libc::EINVAL) => ": invalid value for this machine",
        _ => "",
    };
    format!("{what}: {e}{hint}")
}

fn sched_fifo(priority: u8) -> Outcome {
    let param = libc::sched_param {
        sched_priority: priority as libc::c_int,
    };
    // SAFETY: pthread_self() is always valid; param is a valid pointer for the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Outcome::Applied
    } else {
        // pthread_* return the error instead of setting errno.
        let e = std::io::Error::from_raw_os_error(rc);
        let hint = if rc == libc::EPERM {
            ": needs root, CAP_SYS_NICE or an rtprio limit"
        } else {
            ""
        };
        Outcome::Failed(format!(
            "pthread_setschedparam(SCHED_FIFO, {priority}): {e}{hint}"
        ))
    }
}

fn affinity(cpus: &[usize]) -> Outcome {
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Outcome::Failed(format!("CPU {c} is beyond CPU_SETSIZE"));
        }
        // SAFETY: c < CPU_SETSIZE, checked above.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: valid set pointer and size; 0 = the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Outcome::Applied
    } else {
        Outcome::Failed(errno_text(&format!("sched_setaffinity({cpus:?})")))
    }
}

fn lock_memory() -> Outcome {
    // SAFETY: no pointers involved.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Outcome::Applied
    } else {
        Outcome::Failed(errno_text("mlockall(MCL_CURRENT | MCL_FUTURE)"))
    }
}

/// Apply the options to the calling thread (and mlockall to the process).
pub fn apply(cfg: &RealtimeSection) -> RealtimeReport {
    RealtimeReport {
        sched_fifo: cfg
            .sched_fifo_priority
            .map_or(Outcome::NotRequested, sched_fifo),
        affinity: if cfg.cpu_affinity.is_empty() {
            Outcome::NotRequested
        } else {
            affinity(&cfg.cpu_affinity)
        },
        mlockall: if cfg.mlockall {
            lock_memory()
        } else {
            Outcome::NotRequested
        },
    }
}

/// The calling thread's scheduling policy and priority.
pub fn current_policy() -> (libc::c_int, libc::c_int) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid out-pointers.
    unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (policy, param.sched_priority)
}

/// The CPUs the calling thread may run on.
pub fn current_affinity() -> Vec<usize> {
    // SAFETY: plain data, valid pointer and size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: c < CPU_SETSIZE.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_changes_nothing() {
        let r = apply(&RealtimeSection::default());
        assert_eq!(r.sched_fifo, Outcome::NotRequested);
        assert_eq!(r.affinity, Outcome::NotRequested);
        assert_eq!(r.mlockall, Outcome::NotRequested);
        assert!(r.refused(&RealtimeSection::default()).is_none());
    }

    #[test]
    fn affinity_is_applied_to_the_calling_thread_only() {
        let before = current_affinity();
        let cpu = *before.first().expect("some CPU");
        let got = std::thread::spawn(move || {
            let cfg = RealtimeSection {
                cpu_affinity: vec![cpu],
                ..Default::default()
            };
            let r = apply(&cfg);
            (r.affinity, current_affinity())
        })
        .join()
        .unwrap();
        assert_eq!(got.0, Outcome::Applied);
        assert_eq!(got.1, vec![cpu]);
        assert_eq!(current_affinity(), before);
    }

    #[test]
    fn sched_fifo_is_applied_or_reported() {
        let (outcome, policy) = std::thread::spawn(|| {
            let cfg = RealtimeSection {
                sched_fifo_priority: Some(10),
                required: true,
                ..Default::default()
            };
            let r = apply(&cfg);
            let refused = r.refused(&cfg);
            assert_eq!(refused.is_some(), r.any_failed());
            (r.sched_fifo, current_policy())
        })
        .join()
        .unwrap();
        match outcome {
            Outcome::Applied => assert_eq!(policy, (libc::SCHED_FIFO, 10)),
            Outcome::Failed(why) => {
                assert!(why.contains("SCHED_FIFO"), "{why}");
                assert_ne!(policy.0, libc::SCHED_FIFO);
            }
            Outcome::NotRequested => panic!("requested"),
        }
    }

    #[test]
    fn a_cpu_that_does_not_exist_is_reported() {
        let r = std::thread::spawn(|| {
            apply(&RealtimeSection {
                cpu_affinity: vec![1000],
                ..Default::default()
            })
        })
        .join()
        .unwrap();
        assert!(matches!(r.affinity, Outcome::Failed(_)), "{r}");
        assert!(r.to_string().contains("CPU affinity: NOT applied"), "{r}");
    }
}
