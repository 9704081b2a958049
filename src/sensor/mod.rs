//! Force/torque sensor streams: wire protocols (sans-I/O codecs), the serial
//! reader, and the mounting of sensor readings onto the rod base.
//!
//! Layers, from the wire up:
//!
//! - [`bota`] and [`robotiq`]: codecs. Bytes in, [`SensorReading`]s out (and frames
//!   or commands in, bytes out). They do no I/O, allocate nothing per byte, never
//!   panic on any input and never hand on a non-finite wrench; every fault they
//!   see is counted in [`FaultCounters`]. Facts: `docs/PROTOCOLS.md`.
//! - [`mounting`]: the sensor-to-base transform and the tare, from a calibration
//!   file (`calib/README.md`), applied once per sample: [`SensorWrench`] in,
//!   [`crate::BaseWrench`] out.
//! - [`serial`]: the reader over a real serial port, which turns every frame into
//!   a [`WrenchSample`], in arrival order, on the caller's thread.
//! - [`timing`]: a host-time estimate per frame from the sensor's timestamps, for
//!   frames that arrive together.
//! - [`ati`] and [`netft`]: ATI Net F/T and Axia over UDP (RDT): the sans-I/O codec
//!   of datagrams and the device's XML configuration, and the reader, a plain struct
//!   polled by the caller's thread that hands on every record.
//! - [`csv`]: a recorded wrench stream, the rows of a CSV file (`t,fx,fy,fz,mx,my,mz`),
//!   read strictly and streamed, as fast as polled or in real time.

pub mod ati;
pub mod bota;
pub mod counters;
pub mod csv;
mod framer;
pub mod mounting;
#[cfg(feature = "ati")]
pub mod netft;
pub mod protocol;
pub mod robotiq;
pub mod sample;
#[cfg(feature = "serial")]
pub mod serial;
pub mod timing;

/// A single read that completes at least this many frames counts as a burst.
pub const BURST_FRAMES: usize = 4;

pub use counters::FaultCounters;
pub use mounting::{Mounting, MountingError};
pub use protocol::{Protocol, UnknownProtocol};
pub use sample::{SensorReading, SensorStatus, SensorWrench, WrenchSample};
#[cfg(feature = "serial")]
pub use serial::{ReaderConfig, ReaderError, SerialReader};

/// A sans-I/O frame decoder: push bytes as they arrive, take frames out.
///
/// Implementations resynchronise byte by byte, declare sync only after a
/// frame's CRC passes, and count every byte they discard.
pub trait FrameDecoder {
    /// Length of one frame on the wire, bytes.
    const FRAME_LEN: usize;

    /// Pushes one received byte; returns a frame when this byte completed a
    /// valid one. Never panics, never returns a non-finite wrench.
    fn push(&mut self, byte: u8) -> Option<SensorReading>;

    /// Everything this decoder has counted so far.
    fn counters(&self) -> &FaultCounters;

    /// True while the last frame boundary was confirmed by a CRC and no byte
    /// has been discarded since.
    fn is_synced(&self) -> bool;

    /// Bytes held that are neither part of a frame yet nor skipped.
    fn buffered(&self) -> usize;

    /// Pushes a slice; calls `on_frame` for each frame completed, in order.
    fn push_slice(&mut self, bytes: &[u8], mut on_frame: impl FnMut(SensorReading))
    where
        Self: Sized,
    {
        for &b in bytes {
            if let Some(frame) = self.push(b) {
                on_frame(frame);
            }
        }
    }
}

/// Either protocol's decoder, chosen at run time.
#[derive(Clone, Debug)]
pub enum AnyDecoder {
    /// Bota binary frames.
    Bota(bota::BotaDecoder),
    /// Robotiq stream frames.
    Robotiq(robotiq::RobotiqDecoder),
}

impl AnyDecoder {
    /// The decoder of a serial protocol; with a sample period (µs) a Bota decoder counts
    /// lost samples. `None` for ATI, whose records come in datagrams ([`ati::AtiDecoder`]).
    pub fn new(protocol: Protocol, sample_period_us: Option<f64>) -> Option<Self> {
        match protocol {
            Protocol::Bota => {
                let mut d = bota::BotaDecoder::new();
                d.set_sample_period_us(sample_period_us);
                Some(AnyDecoder::Bota(d))
            }
            Protocol::Robotiq => Some(AnyDecoder::Robotiq(robotiq::RobotiqDecoder::new())),
            Protocol::Ati => None,
        }
    }

    /// The same protocol's decoder, fresh (a new stream: nothing carried over).
    pub fn reset(&mut self, sample_period_us: Option<f64>) {
        *self = match self {
            AnyDecoder::Bota(_) => {
                let mut d = bota::BotaDecoder::new();
                d.set_sample_period_us(sample_period_us);
                AnyDecoder::Bota(d)
            }
            AnyDecoder::Robotiq(_) => AnyDecoder::Robotiq(robotiq::RobotiqDecoder::new()),
        };
    }

    /// Pushes one byte (see [`FrameDecoder::push`]).
    pub fn push(&mut self, byte: u8) -> Option<SensorReading> {
        match self {
            AnyDecoder::Bota(d) => d.push(byte),
            AnyDecoder::Robotiq(d) => d.push(byte),
        }
    }

    /// The decoder's counters.
    pub fn counters(&self) -> &FaultCounters {
        match self {
            AnyDecoder::Bota(d) => d.counters(),
            AnyDecoder::Robotiq(d) => d.counters(),
        }
    }
}
