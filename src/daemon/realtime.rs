//! Real-time setup of a thread: SCHED_FIFO priority and pinning to the last CPU, as
//! `rodshape run --realtime` gives the estimating thread and `rodshape bench wakeup`
//! gives its probes ([`super::wakeup`]).

use std::fmt;

/// The SCHED_FIFO priority asked for.
pub const FIFO_PRIORITY: i32 = 50;

/// What asking for real time obtained for the calling thread.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Realtime {
    /// SCHED_FIFO at [`FIFO_PRIORITY`] granted, or the system's refusal.
    pub fifo: Result<(), String>,
    /// The CPU the thread is pinned to, or `None` when pinning failed.
    pub cpu: Option<usize>,
}

/// Asks for SCHED_FIFO priority and pins the calling thread to the last CPU.
pub fn request() -> Realtime {
    // SAFETY: plain system calls on the calling thread with valid arguments.
    unsafe {
        let cpus = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpus - 1, &mut set);
        let pinned = libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0;
        let param = libc::sched_param {
            sched_priority: FIFO_PRIORITY,
        };
        let fifo = if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        };
        Realtime {
            fifo,
            cpu: pinned.then_some(cpus - 1),
        }
    }
}

impl fmt::Display for Realtime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.fifo {
            Ok(()) => write!(f, "real-time priority SCHED_FIFO {FIFO_PRIORITY}")?,
            Err(why) => write!(
                f,
                "real-time priority not permitted ({why}; needs CAP_SYS_NICE or an rtprio limit), normal priority"
            )?,
        }
        match self.cpu {
            Some(cpu) => write!(f, "; pinned to CPU {cpu}"),
            None => write!(f, "; not pinned"),
        }
    }
}

/// Makes the calling thread real-time ([`request`]); returns what happened, for the log.
pub(crate) fn make_realtime() -> String {
    format!("estimating thread: {}", request())
}
