//! A scene as an in-process sensor, no pty: the firmware's bytes go straight
//! into the decoder, so every effect of the scene (faults included) is seen
//! exactly as over a serial line, bursts too: a burst of k frames is k samples.
//! The daemon's embedded default source.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use glam::DVec3;

use super::actuation::ActuationPublisher;
use super::firmware::{Firmware, FirmwareStats, Truth, TruthSink};
use super::sender::LoopbackSender;
use super::{Scene, SceneError};
use crate::sensor::bota::BotaCommand;
use crate::sensor::mounting::Mounting;
use crate::sensor::timing::HostTimeMapper;
use crate::sensor::{AnyDecoder, FaultCounters, Protocol, WrenchSample, robotiq};

/// How the simulated clock runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pace {
    /// Samples come at the sensor's rate in wall-clock time ([`SimulatedSensor::next_sample`] sleeps).
    RealTime,
    /// The clock jumps to the next sample at once: as fast as the caller asks.
    AsFastAsPossible,
}

/// Most samples one [`SimulatedSensor::poll`] hands on (a burst of the scene's).
pub const MAX_BATCH: usize = 4096;

/// Bytes one poll of the firmware makes at most (`Firmware::set_chunk`): 1771 Bota frames.
const CHUNK: usize = 64 * 1024;

/// A simulated sensor: every frame its firmware sends is decoded and handed on.
#[derive(Debug)]
pub struct SimulatedSensor {
    firmware: Firmware,
    decoder: AnyDecoder,
    mounting: Mounting,
    pace: Pace,
    start: Instant,
    clock: f64,
    bytes: Vec<u8>,
    sequence: u64,
    skipped: u64,
    bursts: u64,
    timing: HostTimeMapper,
    /// Truths of generated samples not yet matched to a decoded frame: (timestamp, sent, tip).
    truths: Arc<ArrayQueue<(u32, bool, DVec3)>>,
    /// The true tip of each sample of the last poll, in order.
    batch_truth: Vec<Option<DVec3>>,
    /// Samples decoded but not yet handed on by [`SimulatedSensor::next_sample`].
    pending: VecDeque<WrenchSample>,
    /// The base orientations it publishes (`[base_pose]`), when asked to.
    poses: Option<PosePublisher>,
    /// The actuation setpoints it publishes (`[actuation]`), when asked to.
    setpoints: Option<ActuationPublisher>,
}

/// The base orientations of a scene sent as UDP datagrams (`--base-pose`'s format) to one
/// loopback address, on the simulator's clock.
#[derive(Debug)]
struct PosePublisher {
    schedule: super::pose::PoseSchedule,
    sender: LoopbackSender,
}

impl PosePublisher {
    fn publish_due(&mut self, now: f64) {
        let Self { schedule, sender } = self;
        schedule.poll(now, |t, q, a| {
            super::pose::datagram(&mut sender.line, t, q, a);
            sender.send_line();
        });
    }
}

impl SimulatedSensor {
    /// Boots the scene's firmware and starts its stream. `mounting` is what the
    /// reader applies (usually the scene's own, so the samples are base wrenches).
    pub fn new(scene: Scene, mounting: Mounting, pace: Pace) -> Result<Self, SceneError> {
        let protocol = crate::scene::serial_protocol(scene.sensor.protocol)?;
        let mut firmware = Firmware::new(scene)?;
        let truths = Arc::new(ArrayQueue::new(MAX_BATCH));
        {
            let truths = Arc::clone(&truths);
            firmware.set_truth_sink(TruthSink(Box::new(move |t: &Truth<'_>| {
                truths.force_push((t.timestamp_us, t.sent, t.shape.tip()));
            })));
        }
        // The frames one poll makes fit the buffers (`Firmware::set_chunk`): the output
        // holds a chunk of frames and a burst's held chunk with them.
        let mut bytes = Vec::with_capacity(2 * CHUNK);
        firmware.set_chunk(Some(CHUNK));
        firmware.boot(0.0, &mut bytes);
        match protocol {
            Protocol::Bota => {
                firmware.receive(BotaCommand::ConfigMode.to_ascii().as_bytes(), 0.0, &mut bytes);
                firmware.receive(BotaCommand::RunMode.to_ascii().as_bytes(), 0.0, &mut bytes);
            }
            Protocol::Robotiq => firmware.receive(&robotiq::start_stream_request(), 0.0, &mut bytes),
            // `serial_protocol` above refused it.
            Protocol::Ati => {}
        }
        bytes.clear();
        let period = firmware.sample_period();
        Ok(Self {
            decoder: AnyDecoder::new(protocol, (protocol == Protocol::Bota).then_some(period * 1e6))
                .ok_or_else(|| crate::scene::serial_protocol(protocol).unwrap_err())?,
            firmware,
            mounting,
            pace,
            start: Instant::now(),
            clock: 0.0,
            bytes,
            sequence: 0,
            skipped: 0,
            bursts: 0,
            timing: HostTimeMapper::new(period),
            truths,
            batch_truth: Vec::with_capacity(MAX_BATCH),
            pending: VecDeque::with_capacity(MAX_BATCH),
            poses: None,
            setpoints: None,
        })
    }

    /// Also sends the scene's base orientations (its `[base_pose]` table, else the
    /// defaults: one per sample, 0.5 ms ahead) as JSON datagrams to `target`, a loopback
    /// address (what `rodshape run --base-pose udp://...` reads), each when it is due on
    /// the simulator's clock.
    pub fn with_base_pose(mut self, target: std::net::SocketAddr) -> Result<Self, SceneError> {
        let scene = self.firmware.scene();
        let table = scene.base_pose.unwrap_or_default();
        let schedule = super::pose::PoseSchedule::new(scene, table, self.firmware.sample_period())?;
        self.poses = Some(PosePublisher {
            schedule,
            sender: LoopbackSender::bind(target, "base_pose", "base-pose socket")?,
        });
        Ok(self)
    }

    /// The address the base orientations are sent from (`with_base_pose`).
    pub fn base_pose_sender(&self) -> Result<std::net::SocketAddr, SceneError> {
        let p = self.poses.as_ref().ok_or_else(|| SceneError::Invalid {
            key: "base_pose".into(),
            value: "none".into(),
            expected: "a simulator publishing its base poses (with_base_pose)".into(),
        })?;
        p.sender.local_addr().map_err(|e| SceneError::Io {
            what: "base-pose socket",
            path: p.sender.target().to_string(),
            message: e.to_string(),
        })
    }

    /// Base orientations sent and those the system refused (`with_base_pose`).
    pub fn base_poses_sent(&self) -> (u64, u64) {
        self.poses.as_ref().map_or((0, 0), |p| p.sender.counts())
    }

    /// Also sends the scene's actuation setpoints (its `[actuation]`) as JSON datagrams to
    /// `target`, a loopback address (what `rodshape run --actuation udp://...` reads), each
    /// `lead_ms` before its instant on the simulator's clock.
    pub fn with_actuation(mut self, target: std::net::SocketAddr) -> Result<Self, SceneError> {
        self.setpoints = Some(ActuationPublisher::new(self.firmware.scene(), target)?);
        Ok(self)
    }

    /// The address the actuation setpoints are sent from (`with_actuation`).
    pub fn actuation_sender(&self) -> Result<std::net::SocketAddr, SceneError> {
        let a = self.setpoints.as_ref().ok_or_else(|| SceneError::Invalid {
            key: "actuation".into(),
            value: "none".into(),
            expected: "a simulator sending its actuation setpoints (with_actuation)".into(),
        })?;
        a.local_addr()
    }

    /// Actuation setpoints sent and those the system refused (`with_actuation`).
    pub fn setpoints_sent(&self) -> (u64, u64) {
        self.setpoints.as_ref().map_or((0, 0), ActuationPublisher::counts)
    }

    /// When the next base orientation or actuation setpoint is due, s (infinite without
    /// those streams).
    fn next_pose_due(&self) -> f64 {
        let poses = self.poses.as_ref().map_or(f64::INFINITY, |p| p.schedule.next_due());
        let next_sample = self.firmware.next_sample_time();
        poses.min(
            self.setpoints
                .as_ref()
                .map_or(f64::INFINITY, |a| a.next_send(next_sample)),
        )
    }

    /// Advances the firmware until at least one frame is decoded (real time: sleeping
    /// until it is due) and appends every frame decoded, in order, to `out` (at most
    /// its spare capacity; frames beyond it are counted in [`SimulatedSensor::skipped`]).
    /// Returns how many; 0 when none came within `timeout` (wall-clock time in real time,
    /// simulated time as fast as possible: a scene that drops every frame never hangs
    /// its caller). Each sample's true tip is then [`SimulatedSensor::true_tip`].
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>) -> usize {
        let before = out.len();
        self.batch_truth.clear();
        let until = match self.pace {
            Pace::RealTime => self.start.elapsed().as_secs_f64(),
            Pace::AsFastAsPossible => self.clock,
        } + timeout.as_secs_f64();
        loop {
            match self.pace {
                Pace::RealTime => {
                    let due = self.firmware.next_deadline().min(self.next_pose_due());
                    let now = self.start.elapsed().as_secs_f64();
                    if now >= until {
                        return 0;
                    }
                    if due > now {
                        std::thread::sleep(Duration::from_secs_f64((due.min(until) - now).min(0.1)));
                    }
                    self.clock = self.start.elapsed().as_secs_f64();
                }
                Pace::AsFastAsPossible => {
                    if self.clock >= until {
                        return 0;
                    }
                    self.clock = self.clock.max(self.firmware.next_deadline().min(self.next_pose_due()))
                }
            }
            // The base orientations and setpoints due go out before the frames of the same
            // time; a setpoint after the frames of earlier instants (the previous setpoint's:
            // handed on first, and estimated before the next poll). With base poses a
            // simulator that fell behind catches up an instant at a time (the poses due by
            // the next sample, then its frame), so that each sample still meets its own
            // instant's pose, not the newest of the whole catch-up.
            let now = match &mut self.poses {
                Some(p) => {
                    let streaming = self.firmware.is_streaming();
                    let next = if streaming {
                        self.firmware.next_sample_time()
                    } else {
                        f64::INFINITY
                    };
                    let now = self.clock.min(next);
                    p.publish_due(now);
                    now
                }
                None => self.clock,
            };
            let frames_until = match &mut self.setpoints {
                Some(a) => a.publish_due(now, self.firmware.next_sample_time()),
                None => now,
            };
            self.bytes.clear();
            self.firmware.poll(frames_until, &mut self.bytes);
            let read_time = Instant::now();
            for &b in &self.bytes {
                let Some(frame) = self.decoder.push(b) else {
                    continue;
                };
                let sample = WrenchSample {
                    host_time: read_time,
                    read_time,
                    sensor_time_us: frame.sensor_time_us,
                    wrench: self.mounting.apply(&frame.wrench),
                    status: frame.status,
                    sequence: self.sequence,
                };
                self.sequence += 1;
                // The truth of this frame: the next one sent (with its timestamp when it has one).
                let mut tip = None;
                while let Some((ts, sent, t)) = self.truths.pop() {
                    if sent && frame.sensor_time_us.is_none_or(|s| s == ts) {
                        tip = Some(t);
                        break;
                    }
                }
                if out.len() < out.capacity() && self.batch_truth.len() < self.batch_truth.capacity() {
                    out.push(sample);
                    self.batch_truth.push(tip);
                } else {
                    self.skipped += 1;
                }
            }
            if out.len() > before {
                if out.len() - before >= crate::sensor::BURST_FRAMES {
                    self.bursts += 1;
                }
                self.timing.map_batch(&mut out[before..]);
                return out.len() - before;
            }
        }
    }

    /// The true tip of sample `i` of the last [`SimulatedSensor::poll`], base frame.
    pub fn true_tip(&self, i: usize) -> Option<DVec3> {
        self.batch_truth.get(i).copied().flatten()
    }

    /// The next sample, in order (frames decoded together wait their turn); waits as
    /// long as it takes (a scene that drops every frame never gives one: use
    /// [`SimulatedSensor::poll`], which has a timeout).
    pub fn next_sample(&mut self) -> WrenchSample {
        loop {
            if let Some(s) = self.pending.pop_front() {
                return s;
            }
            let mut batch = Vec::with_capacity(MAX_BATCH);
            self.poll(Duration::from_secs(1), &mut batch);
            self.pending.extend(batch);
        }
    }

    /// The decoder's counters.
    pub fn counters(&self) -> &FaultCounters {
        self.decoder.counters()
    }

    /// Polls that delivered [`crate::sensor::BURST_FRAMES`] or more frames at once.
    pub fn bursts(&self) -> u64 {
        self.bursts
    }

    /// Samples decoded but not handed on (more than the caller had room for).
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
    use crate::scene::{Effects, LoadProgram, Protocol, SensorTable};

    #[test]
    fn in_process_source_hands_on_the_true_wrench() {
        for protocol in [Protocol::Bota, Protocol::Robotiq] {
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
            let mut src = SimulatedSensor::new(scene, Mounting::IDENTITY, Pace::AsFastAsPossible).unwrap();
            for i in 0..200 {
                let s = src.next_sample();
                assert_eq!(s.sequence, i);
                let truth = src.firmware().last_wrench();
                let tol = if protocol == Protocol::Bota { 1e-6 } else { 6e-3 };
                for (a, b) in s.wrench.to_array().iter().zip(truth.to_array()) {
                    assert!((a - b).abs() < tol, "{protocol:?}: {a} vs {b}");
                }
            }
            assert!(src.counters().is_clean());
            assert_eq!(src.skipped(), 0);
        }
    }
}
