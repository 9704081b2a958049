//! Real-time setup of the estimating thread.

/// Asks for SCHED_FIFO priority and pins the calling thread to the last CPU;
/// returns what happened, for the log.
pub(crate) fn make_realtime() -> String {
    // SAFETY: plain system calls on the calling thread with valid arguments.
    unsafe {
        let cpus = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpus - 1, &mut set);
        let pinned = libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0;
        let param = libc::sched_param { sched_priority: 50 };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
        format!(
            "estimating thread: {}; {}",
            if fifo {
                "real-time priority SCHED_FIFO 50".to_owned()
            } else {
                format!(
                    "real-time priority not permitted ({}; needs CAP_SYS_NICE or an rtprio limit), normal priority",
                    std::io::Error::last_os_error()
                )
            },
            if pinned {
                format!("pinned to CPU {}", cpus - 1)
            } else {
                "not pinned".to_owned()
            }
        )
    }
}
