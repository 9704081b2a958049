//! The simulator's side streams (base poses, actuation setpoints): JSON datagrams from a
//! socket of its own to one loopback address, what `rodshape run` reads with
//! `--base-pose udp://` and `--actuation udp://`. Nobody listening (yet) is not the
//! simulator's fault: a datagram the system refuses is counted, never retried.

use std::net::{SocketAddr, UdpSocket};

use super::SceneError;

/// A datagram line's room: a pose or 32 actuation values without reallocating.
const LINE_ROOM: usize = 2048;

/// A UDP socket sending lines to one loopback address.
#[derive(Debug)]
pub struct LoopbackSender {
    socket: UdpSocket,
    target: SocketAddr,
    /// The datagram to send next (written in place, no allocation once it has the room).
    pub line: String,
    sent: u64,
    failed: u64,
}

impl LoopbackSender {
    /// Binds a socket of its own on loopback to send to `target`, a loopback address
    /// (`key`, the scene's table, and `what`, the socket's name, say whose in an error).
    pub fn bind(target: SocketAddr, key: &str, what: &'static str) -> Result<Self, SceneError> {
        if !target.ip().is_loopback() {
            return Err(SceneError::Invalid {
                key: key.into(),
                value: target.to_string(),
                expected: "the simulator's streams go to a loopback address only".into(),
            });
        }
        let io = |e: std::io::Error| SceneError::Io {
            what,
            path: target.to_string(),
            message: e.to_string(),
        };
        let bind: SocketAddr = if target.is_ipv4() {
            SocketAddr::from(([127, 0, 0, 1], 0))
        } else {
            SocketAddr::from((std::net::Ipv6Addr::LOCALHOST, 0))
        };
        let socket = UdpSocket::bind(bind).map_err(io)?;
        Ok(Self {
            socket,
            target,
            line: String::with_capacity(LINE_ROOM),
            sent: 0,
            failed: 0,
        })
    }

    /// Sends [`LoopbackSender::line`]; a refusal is counted.
    pub fn send_line(&mut self) {
        match self.socket.send_to(self.line.as_bytes(), self.target) {
            Ok(_) => self.sent += 1,
            Err(_) => self.failed += 1,
        }
    }

    /// The address it sends from.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The address it sends to.
    pub fn target(&self) -> SocketAddr {
        self.target
    }

    /// Datagrams sent and those the system refused.
    pub fn counts(&self) -> (u64, u64) {
        (self.sent, self.failed)
    }
}
