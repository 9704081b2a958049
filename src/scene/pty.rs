//! Runs a [`Firmware`] on a pseudo-terminal: the firmware owns the master end,
//! a reader opens the slave path like a real serial device.
//!
//! The simulator keeps its own handle on the slave open, so the pty survives a
//! reader closing it and a reader can reconnect. Like a real UART it never waits
//! for the host: once [`PENDING_CAP`] bytes wait unread, new frames are dropped
//! whole ([`super::firmware::StreamStats::undelivered`]); other output beyond
//! twice that is discarded ([`PtyStats::bytes_discarded`]).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use super::SceneError;
use super::actuation::ActuationPublisher;
use super::firmware::{Firmware, FirmwareStats};

/// While this many bytes wait unread, new frames are not sent.
pub const PENDING_CAP: usize = 16 * 1024;
/// Longest wait for input between two firmware deadlines.
pub const MAX_WAIT: Duration = Duration::from_millis(2);

/// What the pty runner saw, besides the firmware's own counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PtyStats {
    /// The firmware's counts.
    pub firmware: FirmwareStats,
    /// Bytes written to the master end.
    pub bytes_written: u64,
    /// Bytes discarded because no host read them.
    pub bytes_discarded: u64,
    /// True while the firmware streams.
    pub streaming: bool,
    /// Output produced but not yet written to the pty.
    pub pending_bytes: usize,
    /// Actuation setpoints sent, and those the system refused (`start_with`).
    pub setpoints: (u64, u64),
}

/// A firmware running on a pty, on its own thread. Stops when dropped.
#[derive(Debug)]
pub struct PtySimulator {
    slave_path: String,
    symlink: Option<PathBuf>,
    stats: Arc<Mutex<PtyStats>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), SceneError>>>,
}

fn pty_error(e: impl std::fmt::Display) -> SceneError {
    SceneError::Pty(e.to_string())
}

/// Marks a pty end close-on-exec. `TTYPort::pair` opens both without it (serialport
/// 4.10), so a process spawned meanwhile by any thread of this one (a test running
/// beside, a subprocess) kept the master open for its whole life: stopping the simulator
/// then did not hang the slave up, and a reader never saw its sensor unplugged.
fn close_on_exec(port: &TTYPort) -> Result<(), SceneError> {
    use std::os::fd::AsRawFd;
    let fd = port.as_raw_fd();
    // SAFETY: fcntl on a descriptor this process owns (the port lives for the call), with
    // F_GETFD / F_SETFD and an int argument: no memory is passed.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFD) };
    if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC) } < 0 {
        return Err(pty_error(std::io::Error::last_os_error()));
    }
    Ok(())
}

impl PtySimulator {
    /// Opens a pty pair and boots the firmware on it.
    pub fn start(firmware: Firmware) -> Result<Self, SceneError> {
        Self::start_with(firmware, None)
    }

    /// [`PtySimulator::start`], the scene's actuation setpoints sent by `setpoints` on the
    /// firmware's clock (each when due, before the frames of the same time).
    pub fn start_with(firmware: Firmware, setpoints: Option<ActuationPublisher>) -> Result<Self, SceneError> {
        let (master, slave) = TTYPort::pair().map_err(pty_error)?;
        close_on_exec(&master)?;
        close_on_exec(&slave)?;
        let slave_path = slave
            .name()
            .ok_or_else(|| SceneError::Pty("the pty slave has no path".into()))?;
        let stats = Arc::new(Mutex::new(PtyStats::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (stats, stop) = (Arc::clone(&stats), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("firmware-sim".into())
                .spawn(move || run(firmware, setpoints, master, slave, &stats, &stop))
                .map_err(pty_error)?
        };
        Ok(Self {
            slave_path,
            symlink: None,
            stats,
            stop,
            thread: Some(thread),
        })
    }

    /// Also makes `link` a symlink to the slave path (replacing an old symlink there);
    /// it is removed when the simulator stops.
    pub fn with_symlink(mut self, link: &Path) -> Result<Self, SceneError> {
        if link.symlink_metadata().is_ok_and(|m| m.file_type().is_symlink()) {
            std::fs::remove_file(link).map_err(pty_error)?;
        }
        #[cfg(unix)]
        std::os::unix::fs::symlink(&self.slave_path, link)
            .map_err(|e| SceneError::Pty(format!("cannot make symlink {}: {e}", link.display())))?;
        self.symlink = Some(link.to_path_buf());
        Ok(self)
    }

    /// The path a reader opens (`/dev/pts/N`).
    pub fn slave_path(&self) -> &str {
        &self.slave_path
    }

    /// The counts so far.
    pub fn stats(&self) -> PtyStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// True while the firmware thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops the firmware and closes the pty; returns the final counts.
    pub fn stop(mut self) -> Result<PtyStats, SceneError> {
        self.shutdown()?;
        Ok(self.stats())
    }

    fn shutdown(&mut self) -> Result<(), SceneError> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(link) = self.symlink.take() {
            let _ = std::fs::remove_file(link);
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| SceneError::Pty("the firmware thread panicked".into()))?,
            None => Ok(()),
        }
    }
}

impl Drop for PtySimulator {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The firmware loop: read the host's bytes, advance the firmware, write its output.
fn run(
    mut fw: Firmware,
    mut setpoints: Option<ActuationPublisher>,
    mut master: TTYPort,
    slave: TTYPort,
    stats: &Mutex<PtyStats>,
    stop: &AtomicBool,
) -> Result<(), SceneError> {
    // Held, never read: keeps the pty alive while no reader has it open.
    let _slave = slave;
    let start = Instant::now();
    let secs = || start.elapsed().as_secs_f64();
    let mut out: Vec<u8> = Vec::with_capacity(PENDING_CAP);
    let mut buf = [0u8; 1024];
    let (mut written, mut discarded) = (0u64, 0u64);
    fw.set_output_cap(Some(PENDING_CAP));
    fw.boot(0.0, &mut out);
    while !stop.load(Ordering::Relaxed) {
        // While the firmware streams it wakes for the next setpoint too; stopped, setpoints go
        // out at its MAX_WAIT wake-ups (a setpoint waiting for samples that are not coming
        // would be due at once, every turn: a spin).
        let due = match &setpoints {
            Some(a) if fw.is_streaming() => a.next_send(fw.next_sample_time()),
            _ => f64::INFINITY,
        };
        let wait = (fw.next_deadline().min(due) - secs()).clamp(0.0, MAX_WAIT.as_secs_f64());
        master
            .set_timeout(Duration::from_secs_f64(wait).max(Duration::from_micros(50)))
            .map_err(pty_error)?;
        match master.read(&mut buf) {
            Ok(n) => fw.receive(&buf[..n], secs(), &mut out),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
            Err(e) => return Err(pty_error(format!("reading the pty master: {e}"))),
        }
        // A setpoint goes out after the frames of earlier instants (the previous setpoint's):
        // those are written first, the setpoint at the next turn.
        let now = secs();
        let frames_until = match &mut setpoints {
            Some(a) => a.publish_due(now, fw.next_sample_time()),
            None => now,
        };
        fw.poll(frames_until, &mut out);
        // Published before the bytes go out, so a host that saw a reply sees the counts that led to it.
        *stats.lock().unwrap_or_else(|e| e.into_inner()) = PtyStats {
            firmware: fw.stats(),
            bytes_written: written + out.len() as u64,
            bytes_discarded: discarded,
            streaming: fw.is_streaming(),
            pending_bytes: out.len(),
            setpoints: setpoints.as_ref().map_or((0, 0), ActuationPublisher::counts),
        };
        if !out.is_empty() {
            master.set_timeout(Duration::ZERO).map_err(pty_error)?;
            match master.write(&out) {
                Ok(n) => {
                    out.drain(..n);
                    written += n as u64;
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) => return Err(pty_error(format!("writing the pty master: {e}"))),
            }
            if out.len() > 2 * PENDING_CAP {
                discarded += out.len() as u64;
                out.clear();
            }
            let mut st = stats.lock().unwrap_or_else(|e| e.into_inner());
            st.pending_bytes = out.len();
            st.bytes_discarded = discarded;
        }
    }
    Ok(())
}
