//! The machine's own wake-up floor, what `rodshape bench wakeup` prints: how late a thread
//! wakes when nothing of rodshape's runs, so that the daemon's latency can be read against
//! what the machine allows.
//!
//! Two probes, cyclictest-like, each without and with real time ([`super::realtime`]: the
//! daemon's `--realtime`, SCHED_FIFO and pinning to the last CPU):
//!
//! - [`Probe::Sleep`]: a thread sleeps to absolute deadlines one period apart
//!   (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`) and records how late it wakes;
//! - [`Probe::Udp`]: a sender sleeps to the same deadlines and sends a datagram on loopback
//!   (127.0.0.1) stamped with its send time; a receiver blocked in `recv`, as the
//!   estimating thread waits for a sensor's datagram, records its receive time minus the
//!   stamp (one way, the same clock) and echoes the datagram, which the sender awaits
//!   before its next deadline (ping-pong: no datagram queues behind a late one). The
//!   receiver is the thread made real-time; the sender stays at normal priority and
//!   unpinned, as a sensor's simulator in its own process.
//!
//! The measured thread may also spin ([`Measured::busy`]: the UDP receiver polls a
//! non-blocking socket, as `rodshape run --busy-poll` does) or be pinned to a CPU of one's
//! choice ([`Measured::cpu`]); [`floor`] is the short probe `rodshape run` measures at
//! start-up, so its misses are said with the floor beside them.
//!
//! Memory is bounded (one fixed histogram a probe) whatever the duration.

use std::io;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::Duration;

use hdrhistogram::Histogram;

use super::Percentiles;
use super::realtime::{self, Realtime};

/// A wake-up probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Probe {
    /// A thread sleeping to an absolute deadline: how late it wakes.
    Sleep,
    /// A datagram on loopback between two threads: its receive time minus its send time.
    Udp,
}

impl Probe {
    /// Every probe, in the order they are run.
    pub const ALL: [Probe; 2] = [Probe::Sleep, Probe::Udp];

    /// The probe's name (`sleep`, `udp`).
    pub fn name(self) -> &'static str {
        match self {
            Probe::Sleep => "sleep",
            Probe::Udp => "udp",
        }
    }
}

/// One probe's run.
#[derive(Clone, Debug)]
pub struct Wakeup {
    /// The probe.
    pub probe: Probe,
    /// What asking for real time obtained for the measured thread, `None` when it was not
    /// asked for.
    pub realtime: Option<Realtime>,
    /// The wake-ups' latency, ns: past the deadline ([`Probe::Sleep`]) or past the send
    /// ([`Probe::Udp`]).
    pub latency: Percentiles,
    /// Datagrams whose echo did not come back within [`ECHO_TIMEOUT`] ([`Probe::Udp`]).
    pub lost: u64,
}

/// How long the UDP probe's sender waits for an echo before counting the datagram lost.
pub const ECHO_TIMEOUT: Duration = Duration::from_secs(1);

/// Why a probe could not run.
#[derive(Debug, thiserror::Error)]
pub enum WakeupError {
    /// A zero period or duration.
    #[error("the period and the duration must be longer than zero")]
    Zero,
    /// A socket of the UDP probe failed.
    #[error("the UDP probe's loopback socket: {0}")]
    Io(#[from] io::Error),
    /// A probe's thread could not be started or panicked.
    #[error("a probe thread: {0}")]
    Thread(String),
}

/// How the measured thread runs: real time (SCHED_FIFO and pinning, as the daemon's
/// `--realtime`), the CPU it is pinned to (`--cpu`), and, for the UDP probe's receiver,
/// spinning on a non-blocking socket instead of blocking in `recv` (`--busy-poll`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Measured {
    /// SCHED_FIFO and pinning (to `cpu`, else the last CPU).
    pub realtime: bool,
    /// The CPU to pin to.
    pub cpu: Option<usize>,
    /// The UDP receiver spins (ignored by the sleep probe).
    pub busy: bool,
}

impl Measured {
    /// Sets the calling thread up; what real time obtained, `None` when not asked for.
    fn apply(self) -> Option<Realtime> {
        if self.realtime {
            return Some(realtime::request_on(self.cpu));
        }
        if let Some(cpu) = self.cpu {
            // A refused pin leaves the probe unpinned; the daemon says its own refusal.
            let _ = realtime::pin(cpu);
        }
        None
    }
}

/// Runs `probe` for `duration`, deadlines `period` apart, the measured thread real-time
/// when `realtime` (SCHED_FIFO and pinning, as the daemon's `--realtime`; what was
/// granted is in [`Wakeup::realtime`]).
pub fn measure(probe: Probe, period: Duration, duration: Duration, realtime: bool) -> Result<Wakeup, WakeupError> {
    measure_as(
        probe,
        period,
        duration,
        Measured {
            realtime,
            ..Measured::default()
        },
    )
}

/// [`measure`], the measured thread set up as `measured` says.
pub fn measure_as(
    probe: Probe,
    period: Duration,
    duration: Duration,
    measured: Measured,
) -> Result<Wakeup, WakeupError> {
    if period.is_zero() || duration.is_zero() {
        return Err(WakeupError::Zero);
    }
    let (period, duration) = (nanos(period), nanos(duration));
    let (histogram, lost, granted) = match probe {
        Probe::Sleep => {
            let (h, rt) = spawn("wakeup-sleep", move || {
                let rt = measured.apply();
                Ok((sleep_probe(period, duration), rt))
            })?;
            (h, 0, rt)
        }
        Probe::Udp => udp_probe(period, duration, measured)?,
    };
    Ok(Wakeup {
        probe,
        realtime: granted,
        latency: Percentiles::of(&histogram),
        lost,
    })
}

/// How long the daemon's start-up probe of the floor runs ([`floor`]).
pub const FLOOR_PROBE: Duration = Duration::from_millis(300);

/// The floor a run's misses are read against: the UDP probe for [`FLOOR_PROBE`], a
/// datagram every sensor period (at most 1 ms apart), its receiver set up as the
/// estimating thread will be (`measured`). `rodshape run` measures it once at start-up,
/// before the sensor is opened: what a wake-up on a datagram costs on this machine now,
/// with nothing of rodshape's running.
pub fn floor(period: Duration, measured: Measured) -> Result<Wakeup, WakeupError> {
    measure_as(Probe::Udp, period.min(Duration::from_millis(1)), FLOOR_PROBE, measured)
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// A histogram of 1 ns to 60 s at 3 significant digits (fixed size).
fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds")
}

/// CLOCK_MONOTONIC, ns.
fn now() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a valid clock id and a valid pointer to a timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps to the absolute CLOCK_MONOTONIC time `deadline`, ns (again after a signal).
fn sleep_until(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid clock id, flags and timespec; no remainder is asked for.
    while unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) }
        == libc::EINTR
    {}
}

/// The next deadline after `deadline` that is still ahead of `woke` (deadlines a late
/// wake-up overran are skipped, not caught up in a burst).
fn next_deadline(deadline: u64, woke: u64, period: u64) -> u64 {
    let next = deadline + period;
    if next > woke {
        next
    } else {
        next + ((woke - next) / period + 1) * period
    }
}

/// Sleeps to deadlines `period` ns apart for `duration` ns; how late each wake-up was.
fn sleep_probe(period: u64, duration: u64) -> Histogram<u64> {
    let mut h = histogram();
    let start = now();
    let end = start + duration;
    let mut deadline = start + period;
    while deadline <= end {
        sleep_until(deadline);
        let woke = now();
        h.saturating_record(woke.saturating_sub(deadline));
        deadline = next_deadline(deadline, woke, period);
    }
    h
}

/// Runs `f` on a thread of its own and waits for it.
fn spawn<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> Result<T, WakeupError> + Send + 'static,
) -> Result<T, WakeupError> {
    thread::Builder::new()
        .name(name.to_owned())
        .spawn(f)
        .map_err(|e| WakeupError::Thread(e.to_string()))?
        .join()
        .map_err(|_| WakeupError::Thread(format!("{name} panicked")))?
}

/// The UDP ping-pong (module docs): the one-way latencies, the datagrams lost, and what
/// the receiver obtained of real time.
fn udp_probe(
    period: u64,
    duration: u64,
    measured: Measured,
) -> Result<(Histogram<u64>, u64, Option<Realtime>), WakeupError> {
    let sender = UdpSocket::bind("127.0.0.1:0")?;
    let receiver = UdpSocket::bind("127.0.0.1:0")?;
    sender.connect(receiver.local_addr()?)?;
    receiver.connect(sender.local_addr()?)?;
    sender.set_read_timeout(Some(ECHO_TIMEOUT))?;
    // The receiver looks at `stop` at least this often.
    receiver.set_read_timeout(Some(Duration::from_millis(50)))?;
    receiver.set_nonblocking(measured.busy)?;
    let stop = Arc::new(AtomicBool::new(false));
    let stopped = Arc::clone(&stop);
    let echoing = thread::Builder::new()
        .name("wakeup-udp".to_owned())
        .spawn(move || -> io::Result<(Histogram<u64>, Option<Realtime>)> {
            let rt = measured.apply();
            let mut h = histogram();
            let mut buf = [0u8; 16];
            while !stopped.load(Ordering::Acquire) {
                match receiver.recv(&mut buf) {
                    Ok(8) => {
                        let woke = now();
                        let sent = u64::from_le_bytes(buf[..8].try_into().expect("8 bytes"));
                        h.saturating_record(woke.saturating_sub(sent));
                        receiver.send(&buf[..8])?;
                    }
                    Ok(_) => {}
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock && measured.busy => std::hint::spin_loop(),
                    Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {}
                    Err(e) => return Err(e),
                }
            }
            Ok((h, rt))
        })
        .map_err(|e| WakeupError::Thread(e.to_string()))?;
    let sent = send_paced(&sender, period, duration);
    stop.store(true, Ordering::Release);
    let received = echoing
        .join()
        .map_err(|_| WakeupError::Thread("wakeup-udp panicked".to_owned()))?;
    let lost = sent?;
    let (h, rt) = received?;
    Ok((h, lost, rt))
}

/// The UDP probe's sender: a stamped datagram at each deadline, then its echo awaited;
/// returns the number of echoes that did not come back.
fn send_paced(sender: &UdpSocket, period: u64, duration: u64) -> io::Result<u64> {
    let mut lost = 0;
    let mut buf = [0u8; 16];
    let start = now();
    let end = start + duration;
    let mut deadline = start + period;
    while deadline <= end {
        sleep_until(deadline);
        sender.send(&now().to_le_bytes())?;
        match sender.recv(&mut buf) {
            Ok(_) => {}
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => lost += 1,
            Err(e) => return Err(e),
        }
        deadline = next_deadline(deadline, now(), period);
    }
    Ok(lost)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrun_deadlines_are_skipped_not_caught_up() {
        assert_eq!(next_deadline(1000, 1050, 100), 1100);
        assert_eq!(next_deadline(1000, 1100, 100), 1200);
        assert_eq!(next_deadline(1000, 1350, 100), 1400);
    }

    #[test]
    fn a_zero_period_or_duration_is_refused() {
        for (p, d) in [(0, 10), (10, 0)] {
            let e = measure(Probe::Sleep, Duration::from_micros(p), Duration::from_micros(d), false);
            assert!(matches!(e, Err(WakeupError::Zero)), "{e:?}");
        }
    }
}
