//! What a sensor reports: a decoded frame in the sensor frame, and the sample
//! the reader hands on (host time, sensor time, mounted wrench, status, sequence).

use std::time::Instant;

use glam::DVec3;

use crate::wrench::BaseWrench;

/// A force (N) and moment (N·m) as the sensor reports them: on the sensor's own
/// origin and axes, in its sign convention. [`crate::sensor::Mounting`] turns it
/// into the [`BaseWrench`] the estimator takes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorWrench {
    /// Force, N, sensor axes.
    pub force: DVec3,
    /// Moment about the sensor origin, N·m, sensor axes.
    pub moment: DVec3,
}

impl SensorWrench {
    /// The zero reading.
    pub const ZERO: Self = Self {
        force: DVec3::ZERO,
        moment: DVec3::ZERO,
    };

    /// From `[fx, fy, fz, mx, my, mz]`.
    pub const fn from_array(a: [f64; 6]) -> Self {
        Self {
            force: DVec3::new(a[0], a[1], a[2]),
            moment: DVec3::new(a[3], a[4], a[5]),
        }
    }

    /// As `[fx, fy, fz, mx, my, mz]`.
    pub const fn to_array(&self) -> [f64; 6] {
        [
            self.force.x,
            self.force.y,
            self.force.z,
            self.moment.x,
            self.moment.y,
            self.moment.z,
        ]
    }

    /// True when all six components are finite.
    pub fn is_finite(&self) -> bool {
        self.force.is_finite() && self.moment.is_finite()
    }
}

/// The sensor's status word (Bota layout; always 0 for Robotiq, which has none).
/// Non-zero means the wrench is not to be trusted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct SensorStatus(pub u16);

impl SensorStatus {
    /// Bit 0: the sensor's application took too long (it is skipping samples).
    pub const APP_TOOK_TOO_LONG: u16 = 1 << 0;
    /// Bit 1: a channel is over its range.
    pub const OVERRANGE: u16 = 1 << 1;
    /// Bit 2: invalid measurements (saturation, short or open circuit).
    pub const INVALID_MEASUREMENTS: u16 = 1 << 2;
    /// Bit 3: the values are raw gauge readings, not forces.
    pub const RAW_MEASUREMENTS: u16 = 1 << 3;

    /// True when no bit is set.
    pub const fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// True when every bit of `mask` is set.
    pub const fn has(self, mask: u16) -> bool {
        self.0 & mask == mask
    }
}

/// One decoded frame: a CRC-valid, finite reading in the sensor frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorReading {
    /// The reading, sensor frame.
    pub wrench: SensorWrench,
    /// The sensor's status word.
    pub status: SensorStatus,
    /// The sensor's own timestamp, µs, wrapping at 2³²; `None` when the protocol has none.
    pub sensor_time_us: Option<u32>,
    /// The sensor's temperature, °C, when it reports a finite one.
    pub temperature: Option<f32>,
}

/// One sample as the reader hands it on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchSample {
    /// The host's best estimate of when the sensor took this sample (monotonic clock):
    /// the read time mapped through the sensor's own timestamps
    /// ([`crate::sensor::timing::HostTimeMapper`]), so frames of one burst each get their own.
    /// Never later than `read_time`.
    pub host_time: Instant,
    /// When the read that delivered this frame's last byte returned (monotonic clock):
    /// the frame's arrival. Frames decoded from one read share it.
    pub read_time: Instant,
    /// The sensor's own timestamp, µs, wrapping; `None` when the protocol has none.
    pub sensor_time_us: Option<u32>,
    /// The wrench after mounting and tare: N and N·m, base frame, moment about p0.
    pub wrench: BaseWrench,
    /// The sensor's status word; non-zero: do not trust `wrench`.
    pub status: SensorStatus,
    /// Number of this frame among all valid frames decoded, from 0, in arrival order.
    /// Readers count from 0 when they open; the daemon's sources keep counting across
    /// reconnects, so a sample's number is its identity for the whole run.
    pub sequence: u64,
}

impl WrenchSample {
    /// A sample read now (host and read time both `at`).
    pub fn at(at: Instant, wrench: BaseWrench) -> Self {
        Self {
            host_time: at,
            read_time: at,
            sensor_time_us: None,
            wrench,
            status: SensorStatus(0),
            sequence: 0,
        }
    }
}
