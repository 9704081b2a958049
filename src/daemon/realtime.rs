//! Real-time setup of a thread: SCHED_FIFO priority, pinning to a CPU, locked memory and
//! the timer slack, as `rodshape run --realtime [--cpu N]` gives the estimating thread and
//! `rodshape bench wakeup` gives its probes ([`super::wakeup`]).
//!
//! Every system call of this module is in its `sys` module, each with its SAFETY comment.

use std::fmt;

/// The SCHED_FIFO priority asked for.
pub const FIFO_PRIORITY: i32 = 50;

/// The timer slack asked for under real time, ns (the kernel's default is 50 us: a
/// normal thread's sleep ends up to that late, on purpose, to coalesce timers).
pub const TIMER_SLACK_NS: u64 = 1;

/// What asking for real time obtained for the calling thread.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Realtime {
    /// SCHED_FIFO at [`FIFO_PRIORITY`] granted, or the system's refusal.
    pub fifo: Result<(), String>,
    /// The CPU the thread is pinned to, or `None` when pinning failed.
    pub cpu: Option<usize>,
}

/// Asks for SCHED_FIFO priority and pins the calling thread to the last CPU it may run on.
pub fn request() -> Realtime {
    request_on(None)
}

/// Asks for SCHED_FIFO priority and pins the calling thread to `cpu` (`None`: the last
/// CPU of the process's affinity mask).
pub fn request_on(cpu: Option<usize>) -> Realtime {
    let cpu = cpu.or_else(|| allowed_cpus().last().copied());
    let pinned = cpu.filter(|&c| sys::pin(c).is_ok());
    Realtime {
        fifo: sys::fifo(FIFO_PRIORITY),
        cpu: pinned,
    }
}

/// The CPUs the calling thread may run on (its affinity mask), in order.
pub fn allowed_cpus() -> Vec<usize> {
    sys::affinity()
}

/// Checks that `cpu` is one the process may run on; the error says which are.
pub fn check_cpu(cpu: usize) -> Result<(), String> {
    let allowed = allowed_cpus();
    if allowed.contains(&cpu) {
        Ok(())
    } else {
        Err(format!(
            "CPU {cpu} is not one this process may run on (its affinity mask allows {}; `nproc` counts them)",
            cpu_list(&allowed)
        ))
    }
}

/// `0-3,6` for CPUs 0, 1, 2, 3 and 6.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            cpus[i].to_string()
        } else {
            format!("{}-{}", cpus[i], cpus[j])
        });
        i = j + 1;
    }
    if parts.is_empty() {
        "none".to_owned()
    } else {
        parts.join(",")
    }
}

/// Pins the calling thread to `cpu`.
pub fn pin(cpu: usize) -> Result<(), String> {
    sys::pin(cpu)
}

/// The CPU the calling thread runs on now (`sched_getcpu`).
pub fn current_cpu() -> Option<usize> {
    sys::current_cpu()
}

/// Locks the process's memory, present and future (`mlockall(MCL_CURRENT | MCL_FUTURE)`):
/// no page fault from a page swapped out or not yet touched on the hot path.
pub fn lock_memory() -> Result<(), String> {
    sys::lock_memory()
}

/// Sets the calling thread's timer slack to [`TIMER_SLACK_NS`] (`PR_SET_TIMERSLACK`).
pub fn tighten_timer_slack() -> Result<(), String> {
    sys::timer_slack(TIMER_SLACK_NS)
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

/// How the estimating thread is to run: `--realtime`, `--cpu`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Placement {
    /// SCHED_FIFO, locked memory and a 1 ns timer slack (`--realtime`).
    pub realtime: bool,
    /// The CPU to pin to (`--cpu`; with `realtime` and none, the last allowed one).
    pub cpu: Option<usize>,
}

/// Sets the calling (estimating) thread up as `placement` says; returns what happened, for
/// the log. Refusals are said, never fatal.
pub(crate) fn place(placement: Placement) -> String {
    let mut text = String::from("estimating thread: ");
    if placement.realtime {
        text.push_str(&request_on(placement.cpu).to_string());
        match lock_memory() {
            Ok(()) => text.push_str("; memory locked"),
            Err(why) => text.push_str(&format!(
                "; memory not locked ({why}; needs CAP_IPC_LOCK or a memlock limit: ulimit -l)"
            )),
        }
        match tighten_timer_slack() {
            Ok(()) => text.push_str(&format!("; timer slack {TIMER_SLACK_NS} ns")),
            Err(why) => text.push_str(&format!("; timer slack unchanged ({why})")),
        }
    } else if let Some(cpu) = placement.cpu {
        match pin(cpu) {
            Ok(()) => text.push_str(&format!("normal priority; pinned to CPU {cpu}")),
            Err(why) => text.push_str(&format!("normal priority; not pinned to CPU {cpu} ({why})")),
        }
    } else {
        text.push_str("normal priority, not pinned");
    }
    if let Some(cpu) = current_cpu() {
        text.push_str(&format!("; runs on CPU {cpu}"));
    }
    text
}

/// Where a device's interrupts went so far, from `/proc/interrupts`: every line whose name
/// contains one of `names` (a NIC's interface or device name, `ttyS0`, `xhci_hcd`), its
/// counts summed per CPU: `eth0 (virtio2): CPU 0 7655, CPU 1 9148`. `None` when no line
/// matches or the file cannot be read.
pub fn interrupts_of(label: &str, names: &[&str]) -> Option<String> {
    let text = std::fs::read_to_string("/proc/interrupts").ok()?;
    let mut lines = text.lines();
    let cpus = lines.next()?.split_whitespace().count();
    let mut counts = vec![0u64; cpus];
    let mut matched = false;
    for line in lines {
        let mut fields = line.split_whitespace();
        let Some(irq) = fields.next() else { continue };
        if !irq.trim_end_matches(':').chars().all(|c| c.is_ascii_digit()) {
            continue;
        }
        let fields: Vec<&str> = fields.collect();
        let Some(name) = fields.last() else { continue };
        if !names.iter().any(|n| !n.is_empty() && name.contains(n)) {
            continue;
        }
        matched = true;
        for (c, f) in counts.iter_mut().zip(&fields) {
            *c += f.parse::<u64>().unwrap_or(0);
        }
    }
    matched.then(|| {
        let per_cpu: Vec<String> = counts.iter().enumerate().map(|(i, n)| format!("CPU {i} {n}")).collect();
        format!("{label} interrupts so far: {}", per_cpu.join(", "))
    })
}

/// The interrupts of every network interface but loopback (`/sys/class/net`, matched in
/// `/proc/interrupts` by the interface's and its device's names), one clause each.
pub fn nic_interrupts() -> Vec<String> {
    let Ok(dir) = std::fs::read_dir("/sys/class/net") else {
        return Vec::new();
    };
    let mut names: Vec<String> = dir.filter_map(|e| e.ok()?.file_name().into_string().ok()).collect();
    names.sort();
    names
        .iter()
        .filter(|n| n.as_str() != "lo")
        .filter_map(|iface| {
            let device = std::fs::read_link(format!("/sys/class/net/{iface}/device"))
                .ok()
                .and_then(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
                .unwrap_or_default();
            let label = if device.is_empty() {
                iface.clone()
            } else {
                format!("{iface} ({device})")
            };
            interrupts_of(&label, &[iface, &device])
        })
        .collect()
}

/// The process with a UDP socket bound to local port `port` (`/proc/net/udp`, then the
/// sockets of the processes this user may read): a simulator in its own process, say.
/// Says its pid, name, the CPU it last ran on and the CPUs it may run on.
pub fn udp_port_owner(port: u16) -> Option<String> {
    let table = std::fs::read_to_string("/proc/net/udp").ok()?;
    let inode = table.lines().skip(1).find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        let local_port = u16::from_str_radix(f.get(1)?.rsplit(':').next()?, 16).ok()?;
        (local_port == port).then(|| f.get(9).map(|s| (*s).to_owned()))?
    })?;
    let wanted = format!("socket:[{inode}]");
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let pid = entry.file_name().to_string_lossy().into_owned();
        if !pid.chars().all(|c| c.is_ascii_digit()) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(entry.path().join("fd")) else {
            continue;
        };
        let owns = fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l.as_os_str() == wanted.as_str()));
        if !owns {
            continue;
        }
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        let name = stat
            .find('(')
            .zip(stat.rfind(')'))
            .map_or("?", |(a, b)| &stat[a + 1..b]);
        // Field 39 is the CPU it last ran on: the 37th after the name's closing parenthesis.
        let last_cpu = stat
            .rfind(')')
            .and_then(|b| stat[b + 1..].split_whitespace().nth(36).map(str::to_owned))
            .unwrap_or_else(|| "?".into());
        let allowed = std::fs::read_to_string(entry.path().join("status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("Cpus_allowed_list:").map(|v| v.trim().to_owned()))
            })
            .unwrap_or_else(|| "?".into());
        let own = pid == std::process::id().to_string();
        return Some(format!(
            "{} (pid {pid}, {name}{}) last ran on CPU {last_cpu}, may run on {allowed}",
            if own {
                "the sender is in this process"
            } else {
                "the sender"
            },
            if own { ", its own threads" } else { "" }
        ));
    }
    None
}

/// The system calls, each audited here.
mod sys {
    fn last_error() -> String {
        std::io::Error::last_os_error().to_string()
    }

    pub(super) fn pin(cpu: usize) -> Result<(), String> {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(format!("CPU {cpu} is beyond the largest CPU set"));
        }
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET is given an index checked
        // against its size; sched_setaffinity reads `size_of::<cpu_set_t>()` bytes of it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 { Ok(()) } else { Err(last_error()) }
    }

    pub(super) fn affinity() -> Vec<usize> {
        // SAFETY: sched_getaffinity writes at most `size_of::<cpu_set_t>()` bytes into the
        // set; CPU_ISSET reads indices below CPU_SETSIZE.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Vec::new();
            }
            (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect()
        }
    }

    pub(super) fn fifo(priority: i32) -> Result<(), String> {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: the calling thread (0) and a valid sched_param.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            Ok(())
        } else {
            Err(last_error())
        }
    }

    pub(super) fn current_cpu() -> Option<usize> {
        // SAFETY: no arguments; returns -1 on failure.
        usize::try_from(unsafe { libc::sched_getcpu() }).ok()
    }

    pub(super) fn lock_memory() -> Result<(), String> {
        // SAFETY: flags only; no memory is passed.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            Ok(())
        } else {
            Err(last_error())
        }
    }

    pub(super) fn timer_slack(ns: u64) -> Result<(), String> {
        // SAFETY: PR_SET_TIMERSLACK takes the slack as an unsigned long; the rest are unused.
        if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) } == 0 {
            Ok(())
        } else {
            Err(last_error())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_are_written_as_ranges() {
        assert_eq!(cpu_list(&[0, 1, 2, 3, 6]), "0-3,6");
        assert_eq!(cpu_list(&[1]), "1");
        assert_eq!(cpu_list(&[]), "none");
    }

    #[test]
    fn a_cpu_outside_the_mask_is_refused_naming_the_allowed_ones() {
        let allowed = allowed_cpus();
        assert!(!allowed.is_empty());
        assert!(check_cpu(allowed[0]).is_ok());
        let e = check_cpu(100_000).unwrap_err();
        assert!(e.contains("CPU 100000") && e.contains(&cpu_list(&allowed)), "{e}");
    }
}
