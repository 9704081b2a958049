//! systemd's service notifications (sd_notify(3)), for a `Type=notify` unit: `READY=1`
//! once the daemon estimates, `STATUS=` with its status line, `WATCHDOG=1` while its
//! estimating loop makes progress and `STOPPING=1` on the way out.
//!
//! The protocol is one datagram per notification, `KEY=VALUE` lines, sent to the Unix
//! datagram socket named by `NOTIFY_SOCKET` (a path, or `@name` in the abstract
//! namespace). Written here with std rather than through a crate: it is that small.
//!
//! The pings come from the calling thread of [`super::Daemon::run`], and only when the
//! estimating thread has returned from its source since the last ping: a loop stuck in a
//! read or an estimate stops them, and systemd, after `WatchdogSec`, restarts the service.
//! A timer thread pinging on its own would keep a hung daemon alive.

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// Where the notifications go, and how often the watchdog wants its ping.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    to: SocketAddr,
    watchdog: Option<Duration>,
}

impl Notifier {
    /// The notifier systemd asks for in the environment: `NOTIFY_SOCKET` (none without it),
    /// `WATCHDOG_USEC` (µs; the watchdog is off without it, or when `WATCHDOG_PID` names
    /// another process). A socket that cannot be used is said through the log, and the
    /// daemon runs without notifications; a bad `WATCHDOG_USEC` likewise without the watchdog.
    pub fn from_env() -> Option<Self> {
        let socket = std::env::var_os("NOTIFY_SOCKET")?;
        let watchdog = watchdog_from_env();
        match Self::new(&socket.to_string_lossy(), watchdog) {
            Ok(n) => Some(n),
            Err(e) => {
                log::warn!(
                    "NOTIFY_SOCKET={}: {e}: no systemd notifications",
                    socket.to_string_lossy()
                );
                None
            }
        }
    }

    /// Notifications to the socket `address` (a path, or `@name` for the abstract
    /// namespace), with a watchdog that wants a ping at least every `watchdog`.
    pub fn new(address: &str, watchdog: Option<Duration>) -> io::Result<Self> {
        let to = match address.strip_prefix('@') {
            Some(name) => abstract_address(name)?,
            None => SocketAddr::from_pathname(address)?,
        };
        let socket = UnixDatagram::unbound()?;
        // The daemon never waits on systemd: a full queue drops the notification.
        socket.set_nonblocking(true)?;
        Ok(Self { socket, to, watchdog })
    }

    /// How often the watchdog must be pinged at least (`WATCHDOG_USEC`), if there is one.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Sends one notification: `KEY=VALUE` lines (a value holds no newline).
    pub fn notify(&self, state: &str) -> io::Result<()> {
        self.socket.send_to_addr(state.as_bytes(), &self.to).map(|_| ())
    }

    /// `STATUS=` with `status` on one line, for `systemctl status`.
    pub fn status(&self, status: &str) -> io::Result<()> {
        self.notify(&format!("STATUS={}", one_line(status)))
    }
}

/// `status` with its newlines (which would end the assignment) made spaces.
pub(crate) fn one_line(status: &str) -> String {
    status.replace(['\n', '\r'], " ")
}

/// `WATCHDOG_USEC`, unless `WATCHDOG_PID` names another process.
fn watchdog_from_env() -> Option<Duration> {
    let usec = std::env::var("WATCHDOG_USEC").ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID")
        && pid.trim().parse::<u32>().ok() != Some(std::process::id())
    {
        return None;
    }
    match usec.trim().parse::<u64>() {
        Ok(us) if us > 0 => Some(Duration::from_micros(us)),
        _ => {
            log::warn!("WATCHDOG_USEC={usec}: not a positive number of microseconds: no watchdog pings");
            None
        }
    }
}

#[cfg(target_os = "linux")]
fn abstract_address(name: &str) -> io::Result<SocketAddr> {
    use std::os::linux::net::SocketAddrExt;
    SocketAddr::from_abstract_name(name.as_bytes())
}

#[cfg(not(target_os = "linux"))]
fn abstract_address(_name: &str) -> io::Result<SocketAddr> {
    Err(io::Error::new(
        io::ErrorKind::Unsupported,
        "an abstract socket address (@name) needs Linux",
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_notification_is_one_datagram_of_key_value_lines() {
        let dir = std::env::temp_dir().join(format!("rodshape-notify-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let listener = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::new(path.to_str().unwrap(), None).unwrap();
        n.status("two\nlines").unwrap();
        let mut buf = [0u8; 64];
        let len = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"STATUS=two lines");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
