//! Why the reader could not open, configure or read: errors a user can act on.

#[allow(unused_imports)]
use super::*;

/// Why the reader could not open, configure or read.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReaderError {
    /// A protocol that is not spoken on a serial line.
    #[error("{protocol} is not a serial protocol: an ATI sensor is read over Ethernet (--sensor ati:IP)")]
    NotSerial {
        /// The protocol given.
        protocol: Protocol,
    },
    /// The port could not be opened.
    #[error(
        "cannot open {port} at {baud} baud: {message} (does it exist? is it in use by another program? \
         on Linux the user must be in the group that owns it, usually dialout)"
    )]
    Open {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The system's message.
        message: String,
    },
    /// Reading or writing failed.
    #[error("{port} at {baud} baud: {message}; last received: {last_received}")]
    Io {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The system's message.
        message: String,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// A value in the configuration cannot be sent to the sensor.
    #[error(transparent)]
    Config(#[from] BotaError),
    /// The sensor did not acknowledge a command in time.
    #[error(
        "{port} at {baud} baud: no acknowledgement of {command:?} within {waited_ms} ms \
         (wrong baud rate or protocol? sensor powered?); last received: {last_received}"
    )]
    NoAck {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The command sent.
        command: String,
        /// How long the reader waited.
        waited_ms: u64,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// The sensor answered a command with a non-zero return code.
    #[error("{port}: the sensor rejected {command:?} with return code {code}")]
    Rejected {
        /// The port.
        port: String,
        /// The command sent.
        command: String,
        /// The return code.
        code: i32,
    },
    /// The stream did not stop (Robotiq: no silence after the stop bytes).
    #[error("{port} at {baud} baud: the stream did not stop within {waited_ms} ms; last received: {last_received}")]
    NoStop {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// How long the reader waited.
        waited_ms: u64,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// No valid frame arrived in time.
    #[error(
        "{port} at {baud} baud: no valid {protocol} frame within {waited_ms} ms ({counters}); last received: {last_received}"
    )]
    NoData {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The protocol name.
        protocol: &'static str,
        /// How long the consumer waited.
        waited_ms: u64,
        /// The decoder's counters so far (boxed: keeps the error small).
        counters: Box<FaultCounters>,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// The reading thread made no progress: a read ignored its timeout.
    #[error("{port} at {baud} baud: a read has not returned for {stalled_ms} ms (the driver ignores read timeouts?)")]
    Stalled {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// Time since the thread last made progress.
        stalled_ms: u64,
    },
}
