//! A scene as an in-process sensor, no pty: the firmware's bytes go straight
//! into the decoder, so every effect of the scene (faults included) is seen
//! exactly as over a serial line. The daemon's embedded default source.

use std::time::{Duration, Instant};

use super::firmware::{Firmware, FirmwareStats};
use super::{Scene, SceneError};
use crate::sensor::bota::BotaCommand;
use crate::sensor::mounting::Mounting;
use crate::sensor::{AnyDecoder, FaultCounters, Protocol, WrenchSample, robotiq};

/// How the simulated clock runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pace {
    /// Samples come at the sensor's rate in wall-clock time ([`SimulatedSource::next_sample`] sleeps).
    RealTime,
    /// The clock jumps to the next sample at once: as fast as the caller asks.
    AsFastAsPossible,
}

/// A simulated sensor that hands on one sample per call.
#[derive(Debug)]
pub struct SimulatedSource {
    firmware: Firmware,
    decoder: AnyDecoder,
    mounting: Mounting,
    pace: Pace,
    start: Instant,
    clock: f64,
    bytes: Vec<u8>,
    sequence: u64,
    skipped: u64,
}

impl SimulatedSource {
    /// Boots the scene's firmware and starts its stream. `mounting` is what the
    /// reader applies (usually the scene's own, so the samples are base wrenches).
    pub fn new(scene: Scene, mounting: Mounting, pace: Pace) -> Result<Self, SceneError> {
        let protocol = Protocol::try_from(scene.sensor.protocol)?;
        let mut firmware = Firmware::new(scene)?;
        let mut bytes = Vec::new();
        firmware.boot(0.0, &mut bytes);
        match protocol {
            Protocol::Bota => {
                firmware.receive(BotaCommand::ConfigMode.to_ascii().as_bytes(), 0.0, &mut bytes);
                firmware.receive(BotaCommand::RunMode.to_ascii().as_bytes(), 0.0, &mut bytes);
            }
            Protocol::Robotiq => firmware.receive(&robotiq::start_stream_request(), 0.0, &mut bytes),
        }
        bytes.clear();
        let period_us = firmware.sample_period() * 1e6;
        Ok(Self {
            decoder: AnyDecoder::new(protocol, (protocol == Protocol::Bota).then_some(period_us)),
            firmware,
            mounting,
            pace,
            start: Instant::now(),
            clock: 0.0,
            bytes,
            sequence: 0,
            skipped: 0,
        })
    }

    /// The next sample: the newest complete frame once at least one is due.
    /// Frames decoded together before it are counted in [`SimulatedSource::skipped`].
    pub fn next_sample(&mut self) -> WrenchSample {
        loop {
            match self.pace {
                Pace::RealTime => {
                    let due = self.firmware.next_deadline();
                    let now = self.start.elapsed().as_secs_f64();
                    if due > now {
                        std::thread::sleep(Duration::from_secs_f64((due - now).min(0.1)));
                    }
                    self.clock = self.start.elapsed().as_secs_f64();
                }
                Pace::AsFastAsPossible => self.clock = self.clock.max(self.firmware.next_deadline()),
            }
            self.bytes.clear();
            self.firmware.poll(self.clock, &mut self.bytes);
            let host_time = Instant::now();
            let mut newest = None;
            for &b in &self.bytes {
                if let Some(frame) = self.decoder.push(b) {
                    if newest.is_some() {
                        self.skipped += 1;
                    }
                    newest = Some(WrenchSample {
                        host_time,
                        sensor_time_us: frame.sensor_time_us,
                        wrench: self.mounting.apply(&frame.wrench),
                        status: frame.status,
                        sequence: self.sequence,
                    });
                    self.sequence += 1;
                }
            }
            if let Some(s) = newest {
                return s;
            }
        }
    }

    /// The decoder's counters.
    pub fn counters(&self) -> &FaultCounters {
        self.decoder.counters()
    }

    /// Samples decoded but not handed on (a newer one came in the same step).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The firmware's counts.
    pub fn firmware_stats(&self) -> FirmwareStats {
        self.firmware.stats()
    }

    /// The firmware (for the true wrench and shape of the last sample).
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::Rod;
    use crate::scene::{Effects, LoadProgram, SceneProtocol, SensorTable};

    #[test]
    fn in_process_source_hands_on_the_true_wrench() {
        for protocol in [SceneProtocol::Bota, SceneProtocol::Robotiq] {
            let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
            let sensor = SensorTable {
                protocol,
                ..SensorTable::default()
            };
            let load = LoadProgram::Sine {
                mean_force: [0.0, 0.5, 0.0],
                mean_moment: [0.0; 3],
                amplitude_force: [0.0, 0.0, 0.3],
                amplitude_moment: [0.0; 3],
                frequency_hz: 2.0,
                phase: 0.0,
            };
            let scene = Scene::new(rod, sensor, load, Effects::default()).unwrap();
            let mut src = SimulatedSource::new(scene, Mounting::IDENTITY, Pace::AsFastAsPossible).unwrap();
            for i in 0..200 {
                let s = src.next_sample();
                assert_eq!(s.sequence, i);
                let truth = src.firmware().last_wrench();
                let tol = if protocol == SceneProtocol::Bota { 1e-6 } else { 6e-3 };
                for (a, b) in s.wrench.to_array().iter().zip(truth.to_array()) {
                    assert!((a - b).abs() < tol, "{protocol:?}: {a} vs {b}");
                }
            }
            assert!(src.counters().is_clean());
            assert_eq!(src.skipped(), 0);
        }
    }
}
