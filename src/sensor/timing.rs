//! Host times for frames that arrive together.
//!
//! A USB serial adapter (or a buffered network sensor) delivers several frames in
//! one read: they share the read's time although the sensor took them a period
//! apart. [`HostTimeMapper`] gives each its own estimate from the sensor's
//! timestamps: a monotone map from sensor time to host time fitted online.
//!
//! The map is `host = sensor + offset`, with `offset` the lower envelope of
//! `read_time - sensor_time` over the samples seen: every frame arrives after it was
//! taken, so the smallest difference is the one with the least transport delay.
//! The envelope may rise by at most [`DRIFT_ALLOWANCE`] per second of sensor time, so
//! it follows a sensor crystal slower than the host's; a faster one lowers the
//! envelope at once. A sensor clock that jumps (a reboot, a reconnect, a wrap that
//! is not a wrap) restarts the fit. Without timestamps, the frames of one read are
//! spread back from the read time at the nominal period. Either way the estimate is
//! never later than the read time and never earlier than the previous one.
//!
//! Sans-I/O and allocation-free: the caller passes the read time.

use std::time::{Duration, Instant};

/// How fast the offset may rise, s per s of sensor time (200 ppm: a crystal's worst).
pub const DRIFT_ALLOWANCE: f64 = 200e-6;
/// A sensor clock step larger than this (forwards or backwards) restarts the fit, s.
pub const MAX_STEP_S: f64 = 1.0;

/// Maps sensor timestamps to host times; see the module documentation.
#[derive(Clone, Debug)]
pub struct HostTimeMapper {
    base: Instant,
    period_s: f64,
    /// The last sensor timestamp, µs, and its unwrapped value, s.
    last_sensor: Option<(u32, f64)>,
    /// host - sensor, s (host times counted from `base`).
    offset: f64,
    /// The last estimate, s since `base`.
    last_estimate: f64,
    restarts: u64,
}

impl HostTimeMapper {
    /// A mapper for a sensor sampling every `period_s` seconds (used without timestamps).
    pub fn new(period_s: f64) -> Self {
        Self {
            base: Instant::now(),
            period_s: if period_s.is_finite() && period_s > 0.0 {
                period_s
            } else {
                0.0
            },
            last_sensor: None,
            offset: 0.0,
            last_estimate: f64::NEG_INFINITY,
            restarts: 0,
        }
    }

    /// Times the fit restarted after a sensor clock step (the first sample not counted).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    fn secs(&self, t: Instant) -> f64 {
        match t.checked_duration_since(self.base) {
            Some(d) => d.as_secs_f64(),
            None => -(self.base - t).as_secs_f64(),
        }
    }

    fn instant(&self, s: f64) -> Instant {
        if s >= 0.0 {
            self.base + Duration::from_secs_f64(s)
        } else {
            self.base.checked_sub(Duration::from_secs_f64(-s)).unwrap_or(self.base)
        }
    }

    /// The host time of one frame read at `read_time`, `later` frames of the same
    /// read still to come after it (used only without a sensor timestamp).
    pub fn map(&mut self, sensor_time_us: Option<u32>, read_time: Instant, later: usize) -> Instant {
        let read = self.secs(read_time);
        let estimate = match sensor_time_us {
            Some(t) => {
                let sensor = match self.last_sensor {
                    // Wrapping difference: the timestamp wraps at 2^32 µs (71.6 min).
                    Some((last, unwrapped)) => unwrapped + f64::from(t.wrapping_sub(last) as i32) * 1e-6,
                    None => f64::from(t) * 1e-6,
                };
                let step = self.last_sensor.map(|(_, u)| sensor - u);
                let candidate = read - sensor;
                match step {
                    Some(dt) if (0.0..=MAX_STEP_S).contains(&dt) => {
                        self.offset = (self.offset + DRIFT_ALLOWANCE * dt).min(candidate);
                    }
                    Some(_) => {
                        self.restarts += 1;
                        self.offset = candidate;
                        self.last_estimate = f64::NEG_INFINITY;
                    }
                    None => self.offset = candidate,
                }
                self.last_sensor = Some((t, sensor));
                sensor + self.offset
            }
            None => read - later as f64 * self.period_s,
        };
        let estimate = estimate.min(read).max(self.last_estimate);
        self.last_estimate = estimate;
        self.instant(estimate)
    }

    /// Sets the host time of each sample of one read (in arrival order) from its
    /// sensor time and its read time. The frames of a read are mapped together: the
    /// fit first takes in all of them (the read's last frame has the least delay), then
    /// each gets `sensor time + offset`, so frames a period apart on the sensor's clock
    /// are a period apart on the host's.
    pub fn map_batch(&mut self, samples: &mut [super::WrenchSample]) {
        let n = samples.len();
        let (last_sensor, last_estimate, restarts) = (self.last_sensor, self.last_estimate, self.restarts);
        for (i, s) in samples.iter_mut().enumerate() {
            s.host_time = self.map(s.sensor_time_us, s.read_time, n - 1 - i);
        }
        if self.restarts != restarts || samples.iter().any(|s| s.sensor_time_us.is_none()) {
            // A clock step inside the read, or no timestamps: the frame-by-frame map stands.
            return;
        }
        let mut last = last_sensor;
        let mut previous = last_estimate;
        for s in samples.iter_mut() {
            let t = s.sensor_time_us.expect("checked above");
            let sensor = match last {
                Some((l, u)) => u + f64::from(t.wrapping_sub(l) as i32) * 1e-6,
                None => f64::from(t) * 1e-6,
            };
            last = Some((t, sensor));
            let estimate = (sensor + self.offset).min(self.secs(s.read_time)).max(previous);
            previous = estimate;
            s.host_time = self.instant(estimate);
        }
        self.last_estimate = previous;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(base: Instant, s: f64) -> Instant {
        base + Duration::from_secs_f64(s)
    }

    #[test]
    fn a_burst_gets_one_time_per_frame_from_the_sensor_clock() {
        let base = Instant::now();
        let mut m = HostTimeMapper::new(1.25e-3);
        // 800 Hz, delivered in 16 ms bursts with 0.3 ms transport delay plus jitter.
        let mut prev = None;
        for k in 0..200u32 {
            let sensor_us = 1_000_000 + k * 1250;
            let taken = f64::from(k) * 1.25e-3;
            // One read per burst: its frames share the read time (jitter per burst).
            let burst = (taken / 0.016).floor();
            let read = burst * 0.016 + 0.016 + 3e-4 + 1e-5 * (burst % 7.0);
            let h = m.map(Some(sensor_us), at(base, read), 0);
            assert!(h <= at(base, read));
            if let Some(p) = prev {
                assert!(h >= p, "monotone");
            }
            prev = Some(h);
            if k > 20 {
                // The estimate is the sensor time plus the least delay seen so far.
                let err = h.duration_since(base).as_secs_f64() - taken;
                assert!((0.0..0.0164).contains(&err), "k {k}: {err}");
            }
        }
        // The frames of one read, mapped together, are a sensor period apart, not a read apart,
        // even when this read has the least delay yet.
        let mut burst: Vec<crate::sensor::WrenchSample> = (0..13u32)
            .map(|j| crate::sensor::WrenchSample {
                sensor_time_us: Some(1_000_000 + (200 + j) * 1250),
                ..crate::sensor::WrenchSample::at(at(base, 0.2662 + 1e-5), crate::BaseWrench::ZERO)
            })
            .collect();
        m.map_batch(&mut burst);
        for w in burst.windows(2) {
            let d = w[1].host_time.duration_since(w[0].host_time).as_secs_f64();
            assert!((d - 1.25e-3).abs() < 1e-9, "{d}");
        }
        assert!(burst[12].host_time <= burst[12].read_time);
    }

    #[test]
    fn wrap_is_followed_and_a_jump_restarts() {
        let base = Instant::now();
        let mut m = HostTimeMapper::new(1e-3);
        let start = u32::MAX - 2500;
        let a = m.map(Some(start), at(base, 1.0), 0);
        let b = m.map(Some(start.wrapping_add(5000)), at(base, 1.005), 0);
        assert!((b.duration_since(a).as_secs_f64() - 0.005).abs() < 1e-9);
        assert_eq!(m.restarts(), 0);
        // The sensor rebooted: its clock starts again near 0.
        let c = m.map(Some(100), at(base, 2.0), 0);
        assert_eq!(m.restarts(), 1);
        assert_eq!(c, at(base, 2.0));
    }

    #[test]
    fn without_timestamps_a_read_is_spread_back_at_the_period() {
        let base = Instant::now();
        let mut m = HostTimeMapper::new(0.01);
        let times: Vec<Instant> = (0..3).map(|i| m.map(None, at(base, 1.0), 2 - i)).collect();
        assert_eq!(times[2], at(base, 1.0));
        assert!((times[2].duration_since(times[0]).as_secs_f64() - 0.02).abs() < 1e-9);
        // Never before the previous estimate.
        let next = m.map(None, at(base, 1.001), 5);
        assert_eq!(next, times[2]);
    }
}
