//! The simulated ATI Net F/T, sans-I/O: request datagrams in, RDT datagrams out,
//! driven by the caller's clock (seconds since boot). [`super::udp`] runs it on
//! loopback UDP (what `firmware-sim --protocol ati` does); tests drive it directly.
//!
//! The device samples at `sensor.rate_hz` (its internal rate and RDT rate are the
//! same here: ft_sequence steps by one per record). It streams after a start request
//! (0x0002 real-time: one record a datagram; 0x0003 buffered: `sensor.rdt_buffer`
//! records a datagram), stops on 0x0000 or after the request's sample count, tares
//! itself on 0x0042, and serves its configuration as `/netftapi2.xml` ([`AtiDevice::xml`]).
//!
//! Effects: those every sensor has (noise, bias, drift, temperature, quantisation),
//! saturation as the status word [`SIM_OVERRANGE_STATUS`], `dropped_frames` as records
//! numbered but never sent (network loss: sequence gaps), `garbage` as extra datagrams
//! of random bytes and lengths, `timestamp_wrap` as the first sequence numbers, and
//! `reboot` as a silence after which the device waits for a new start request with
//! its sequences restarted from 0. The [`Truth`] of each record carries its
//! rdt_sequence in `timestamp_us`.

use std::time::{Duration, Instant};

use super::firmware::{Truth, TruthSink, apply_effects};
use super::moving::TrueRod;
use super::source::Pace;
use super::{Protocol, Scene, SceneError};
use crate::rng::Rng;
use crate::sensor::ati::{
    AtiCounters, AtiDecoder, AtiStatus, Command, CountsPerUnit, DeviceConfig, RDT_MAX_RECORDS, RdtMode, RdtRecord,
    Request,
};
use crate::sensor::{Mounting, WrenchSample};
use crate::wrench::BaseWrench;

/// The status bit the simulator sets when a channel saturated (the real device's
/// bits are its manual's; a reader treats any bit as "do not trust").
pub const SIM_OVERRANGE_STATUS: u32 = 1 << 16;
/// The status bit the simulator sets when the tip-load solve failed.
pub const SIM_INVALID_STATUS: u32 = 1 << 0;
/// At most this many records are generated in one poll after the caller fell behind.
pub const MAX_CATCH_UP: u64 = 10_000;

/// What the device did. All counts only grow (reboots included).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AtiStats {
    /// Records numbered while streaming: sent or dropped on purpose.
    pub records_generated: u64,
    /// Records in the datagrams handed to the transport.
    pub records_sent: u64,
    /// Records numbered but not sent (effect `dropped_frames`): gaps in rdt_sequence.
    pub dropped: u64,
    /// RDT datagrams handed to the transport (garbage not included).
    pub datagrams_sent: u64,
    /// Garbage datagrams sent (effect `garbage`).
    pub garbage_datagrams: u64,
    /// Records with a clamped channel (effect `saturation`).
    pub saturated: u64,
    /// Start requests obeyed.
    pub starts: u64,
    /// Stop requests obeyed.
    pub stops: u64,
    /// Software-bias requests obeyed.
    pub biases: u64,
    /// Datagrams received that are not a request (or arrived while the device was down).
    pub bad_requests: u64,
    /// Reboots (effect `reboot`).
    pub reboots: u64,
    /// rdt_sequence of the first record numbered since the last boot.
    pub first_rdt_sequence: Option<u32>,
    /// rdt_sequence of the last record numbered.
    pub last_rdt_sequence: Option<u32>,
}

/// The firmware of one simulated Net F/T.
#[derive(Debug)]
pub struct AtiDevice {
    truth: Option<TruthSink>,
    scene: Scene,
    solver: TrueRod,
    rng: Rng,
    scale: CountsPerUnit,
    period: f64,
    /// Sample `index` is at `origin_time + (index - origin_index) * period`.
    origin_time: f64,
    origin_index: u64,
    next_index: u64,
    /// The streaming mode, while streaming.
    streaming: Option<RdtMode>,
    /// Records still to send before stopping; `None`: endless.
    remaining: Option<u32>,
    rdt_sequence: u32,
    ft_origin: u32,
    datagram: Vec<u8>,
    buffer_records: usize,
    bias: [f64; 6],
    last_reading: [f64; 6],
    /// While down (rebooting): until this time.
    down_until: Option<f64>,
    rebooted: bool,
    stats: AtiStats,
    last_wrench: BaseWrench,
}

impl AtiDevice {
    /// The device of an ATI scene, powered on at time 0 and not streaming.
    pub fn new(scene: Scene) -> Result<Self, SceneError> {
        if scene.sensor.protocol != Protocol::Ati {
            return Err(SceneError::Invalid {
                key: "sensor.protocol".into(),
                value: format!("{:?}", scene.sensor.protocol).to_lowercase(),
                expected: "\"ati\" for the simulated Net F/T".into(),
            });
        }
        scene.validate()?;
        let solver = TrueRod::new(&scene)?;
        let scale = CountsPerUnit::new(scene.sensor.counts_per_force, scene.sensor.counts_per_torque).map_err(|e| {
            SceneError::Invalid {
                key: "sensor.counts_per_force".into(),
                value: e.to_string(),
                expected: "counts per unit greater than 0".into(),
            }
        })?;
        let start = scene.effects.timestamp_wrap.map_or(0, |w| w.start_us);
        let buffer_records = scene.sensor.rdt_buffer.clamp(1, RDT_MAX_RECORDS);
        Ok(Self {
            truth: None,
            rng: Rng::new(scene.seed),
            solver,
            scale,
            period: 1.0 / scene.sensor.rate_hz,
            origin_time: 0.0,
            origin_index: 0,
            next_index: 0,
            streaming: None,
            remaining: None,
            rdt_sequence: start,
            ft_origin: start,
            datagram: Vec::with_capacity(buffer_records * crate::sensor::ati::RECORD_LEN),
            buffer_records,
            bias: [0.0; 6],
            last_reading: [0.0; 6],
            down_until: None,
            rebooted: false,
            stats: AtiStats::default(),
            last_wrench: BaseWrench::ZERO,
            scene,
        })
    }

    /// Calls `sink` with the truth of every record numbered from now on.
    pub fn set_truth_sink(&mut self, sink: TruthSink) {
        self.truth = Some(sink);
    }

    /// The configuration the device serves.
    pub fn config(&self) -> DeviceConfig {
        DeviceConfig {
            cfgcpf: self.scale.counts_per_force(),
            cfgcpt: self.scale.counts_per_torque(),
            force_unit: "N".into(),
            torque_unit: "Nm".into(),
            rdt_rate_hz: self.scene.sensor.rate_hz,
            internal_rate_hz: Some(self.scene.sensor.rate_hz),
        }
    }

    /// The device's counts per N and per N·m.
    pub fn counts_per_unit(&self) -> CountsPerUnit {
        self.scale
    }

    /// `/netftapi2.xml`.
    pub fn xml(&self) -> String {
        self.config().to_xml()
    }

    /// The sample (record) period, s.
    pub fn sample_period(&self) -> f64 {
        self.period
    }

    /// The streaming mode, while streaming.
    pub fn streaming(&self) -> Option<RdtMode> {
        self.streaming
    }

    /// True while rebooting (silent).
    pub fn is_down(&self) -> bool {
        self.down_until.is_some()
    }

    /// What the device did so far.
    pub fn stats(&self) -> AtiStats {
        self.stats
    }

    /// The true base wrench of the last record numbered.
    pub fn last_wrench(&self) -> BaseWrench {
        self.last_wrench
    }

    /// The true shape of the last record numbered (base frame).
    pub fn last_shape(&self) -> &crate::shape::RodShape {
        self.solver.shape()
    }

    fn sample_time(&self, index: u64) -> f64 {
        self.origin_time + (index - self.origin_index) as f64 * self.period
    }

    /// How many samples are due by `now`: the index of the first one after it.
    fn due(&self, now: f64) -> u64 {
        let due = ((now - self.origin_time) / self.period + 1e-9).floor();
        if due < 0.0 || due.is_nan() {
            self.origin_index
        } else {
            self.origin_index.saturating_add(due as u64).saturating_add(1)
        }
    }

    /// The instant of the next record the device numbers, s (in the past while it does not
    /// stream: the clock runs on when it starts).
    pub fn next_sample_time(&self) -> f64 {
        self.sample_time(self.next_index)
    }

    /// The time of the next thing the device will do by itself, s.
    pub fn next_deadline(&self) -> f64 {
        let mut t = f64::INFINITY;
        if self.streaming.is_some() {
            t = self.sample_time(self.next_index);
        }
        if let Some(until) = self.down_until {
            t = t.min(until);
        } else if let Some(r) = self.scene.effects.reboot
            && !self.rebooted
        {
            t = t.min(r.at_s);
        }
        t
    }

    /// A datagram from the host, received at `now` (s); datagrams out go to
    /// `send(bytes, records in it)` (0 records: garbage).
    pub fn receive(&mut self, datagram: &[u8], now: f64, send: &mut dyn FnMut(&[u8], usize)) {
        self.poll(now, send);
        if self.down_until.is_some() {
            self.stats.bad_requests += 1;
            return;
        }
        let Some(request) = Request::decode(datagram) else {
            self.stats.bad_requests += 1;
            return;
        };
        match request.command {
            Command::StartRealTime | Command::StartBuffered => {
                self.flush(send);
                self.stats.starts += 1;
                let mode = if request.command == Command::StartBuffered {
                    RdtMode::Buffered
                } else {
                    RdtMode::RealTime
                };
                if self.streaming.is_none() {
                    // The clock ran on without records; the next one is the next due.
                    self.next_index = self.due(now);
                }
                self.streaming = Some(mode);
                self.remaining = (request.sample_count > 0).then_some(request.sample_count);
            }
            Command::Stop => {
                self.stats.stops += 1;
                self.stop(send);
            }
            Command::SetSoftwareBias => {
                self.stats.biases += 1;
                self.bias = self.last_reading;
            }
        }
    }

    fn stop(&mut self, send: &mut dyn FnMut(&[u8], usize)) {
        self.flush(send);
        self.streaming = None;
        self.remaining = None;
    }

    /// Sends the records gathered for a buffered datagram.
    fn flush(&mut self, send: &mut dyn FnMut(&[u8], usize)) {
        if !self.datagram.is_empty() {
            let records = self.datagram.len() / crate::sensor::ati::RECORD_LEN;
            send(&self.datagram, records);
            self.stats.datagrams_sent += 1;
            self.stats.records_sent += records as u64;
            self.datagram.clear();
        }
    }

    /// Advances to `now` (s): reboots when due, numbers every record due, sends datagrams.
    pub fn poll(&mut self, now: f64, send: &mut dyn FnMut(&[u8], usize)) {
        if let Some(until) = self.down_until {
            if now < until {
                return;
            }
            // Up again: a fresh boot at `until`, sequences from 0, not streaming.
            self.down_until = None;
            self.origin_time = until;
            self.origin_index = self.next_index;
            self.rdt_sequence = 0;
            self.ft_origin = 0u32.wrapping_sub(self.next_index as u32);
            self.stats.first_rdt_sequence = None;
        }
        let due = self.due(now);
        if self.streaming.is_none() || due > self.next_index.saturating_add(MAX_CATCH_UP) {
            let behind = if self.streaming.is_some() { MAX_CATCH_UP } else { 0 };
            self.next_index = self.next_index.max(due.saturating_sub(behind));
        }
        let reboot_at = match self.scene.effects.reboot {
            Some(r) if !self.rebooted => Some(r),
            _ => None,
        };
        while self.next_index < due && self.streaming.is_some() {
            if let Some(r) = reboot_at
                && self.sample_time(self.next_index) >= r.at_s
            {
                break;
            }
            let index = self.next_index;
            self.next_index += 1;
            self.generate(index, send);
        }
        if let Some(r) = reboot_at
            && now >= r.at_s
        {
            // Power lost: what was gathered is gone, nothing is sent until it is up.
            self.rebooted = true;
            self.stats.reboots += 1;
            self.datagram.clear();
            self.streaming = None;
            self.remaining = None;
            self.down_until = Some(r.at_s + r.down_s);
            self.next_index = self.due(now);
        }
    }

    /// One record: true wrench, effects, counts, sent or dropped.
    fn generate(&mut self, index: u64, send: &mut dyn FnMut(&[u8], usize)) {
        let t = self.sample_time(index);
        let rdt = self.rdt_sequence;
        self.rdt_sequence = rdt.wrapping_add(1);
        let ft = self.ft_origin.wrapping_add(index as u32);
        let s = &mut self.stats;
        s.records_generated += 1;
        s.first_rdt_sequence = s.first_rdt_sequence.or(Some(rdt));
        s.last_rdt_sequence = Some(rdt);

        let (f_t, m_t) = self.scene.load.at(t);
        let mut status = 0u32;
        // The weight turns with a tilting base ([base_tilt]), as for the serial sensors.
        let gravity = self.scene.gravity_at(t);
        let wrench = match self.solver.wrench_at(&self.scene, t, (f_t, m_t), gravity) {
            Ok(w) => w,
            Err(_) => {
                status |= SIM_INVALID_STATUS;
                BaseWrench::ZERO
            }
        };
        self.last_wrench = wrench;
        let (reading, _temperature, saturated) = apply_effects(&self.scene, &mut self.rng, &self.bias, &wrench, t);
        self.last_reading = reading.to_array();
        // The bias request tares on the reading; the next readings are relative to it.
        for (x, b) in self.last_reading.iter_mut().zip(self.bias) {
            *x += b;
        }
        let (counts, clipped) = self.scale.quantise(&reading);
        if saturated || clipped {
            status |= SIM_OVERRANGE_STATUS;
            self.stats.saturated += 1;
        }
        let e = &self.scene.effects;
        let (drop_p, garbage) = (e.dropped_frames.map_or(0.0, |p| p.probability), e.garbage);
        let dropped = self.rng.chance(drop_p);
        if let Some(sink) = &mut self.truth {
            (sink.0)(&Truth {
                time: t,
                timestamp_us: rdt,
                sent: !dropped,
                tip_load: (f_t, m_t),
                gravity,
                wrench,
                shape: self.solver.shape(),
                actuation: self.solver.actuation(),
            });
        }
        if let Some(n) = &mut self.remaining {
            *n -= 1;
        }
        if dropped {
            self.stats.dropped += 1;
        } else {
            let record = RdtRecord {
                rdt_sequence: rdt,
                ft_sequence: ft,
                status: AtiStatus(status),
                counts,
            };
            self.datagram.extend_from_slice(&record.encode());
        }
        let full = match self.streaming {
            Some(RdtMode::Buffered) => self.datagram.len() >= self.buffer_records * crate::sensor::ati::RECORD_LEN,
            _ => true,
        };
        let last = self.remaining == Some(0);
        if full || last {
            self.flush(send);
        }
        if last {
            self.stop(send);
        }
        if let Some(g) = garbage
            && self.rng.chance(g.probability)
        {
            let n = 1 + self.rng.below(g.max_len);
            let mut junk = [0u8; 4096];
            for b in &mut junk[..n] {
                *b = self.rng.next_u64() as u8;
            }
            send(&junk[..n], 0);
            self.stats.garbage_datagrams += 1;
        }
    }
}

/// A simulated Net F/T in process, no socket: the device's datagrams go straight into
/// the decoder, every record handed on in order, with the poll of
/// [`crate::sensor::netft::NetFtReader`] (for `sim:` scenes and deterministic tests).
/// A device that stopped (a reboot, a sample count) is asked to start again once it is up.
#[derive(Debug)]
pub struct SimulatedNetFt {
    device: AtiDevice,
    decoder: AtiDecoder,
    mounting: Mounting,
    mode: RdtMode,
    pace: Pace,
    start: Instant,
    clock: f64,
    sequence: u64,
    shed: u64,
}

impl SimulatedNetFt {
    /// The scene's device, started in `mode`; `mounting` is what the reader applies
    /// (usually the scene's own, so the samples are base wrenches).
    pub fn new(scene: Scene, mounting: Mounting, mode: RdtMode, pace: Pace) -> Result<Self, SceneError> {
        let mut device = AtiDevice::new(scene)?;
        let decoder = AtiDecoder::new(device.counts_per_unit());
        device.receive(&Request::start(mode).encode(), 0.0, &mut |_, _| {});
        Ok(Self {
            device,
            decoder,
            mounting,
            mode,
            pace,
            start: Instant::now(),
            clock: 0.0,
            sequence: 0,
            shed: 0,
        })
    }

    /// Advances the clock (in real time: waits at most `timeout` for the next record;
    /// as fast as possible: jumps to it) and pushes every record due to `out`, never
    /// beyond its capacity (the excess counted in [`SimulatedNetFt::shed`]).
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>) -> usize {
        if self.device.streaming().is_none() && !self.device.is_down() {
            self.device
                .receive(&Request::start(self.mode).encode(), self.clock, &mut |_, _| {});
            self.decoder.expect_restart();
        }
        let due = self.device.next_deadline();
        match self.pace {
            Pace::RealTime => {
                let now = self.start.elapsed().as_secs_f64();
                if due > now {
                    std::thread::sleep(Duration::from_secs_f64((due - now).min(timeout.as_secs_f64())));
                }
                self.clock = self.start.elapsed().as_secs_f64();
            }
            Pace::AsFastAsPossible => {
                if due.is_finite() {
                    self.clock = self.clock.max(due);
                }
            }
        }
        let host_time = Instant::now();
        let Self {
            device,
            decoder,
            mounting,
            sequence,
            shed,
            clock,
            ..
        } = self;
        let mut pushed = 0;
        device.poll(*clock, &mut |datagram, _| {
            decoder.push_datagram(datagram, |f| {
                if out.len() < out.capacity() {
                    out.push(WrenchSample {
                        host_time,
                        read_time: host_time,
                        sensor_time_us: None,
                        wrench: mounting.apply(&f.frame.wrench),
                        status: f.frame.status,
                        sequence: *sequence,
                    });
                    *sequence += 1;
                    pushed += 1;
                } else {
                    *shed += 1;
                }
            });
        });
        pushed
    }

    /// The device (its counts, the true wrench and shape of its last record).
    pub fn device(&self) -> &AtiDevice {
        &self.device
    }

    /// The decoder's counts.
    pub fn counters(&self) -> &AtiCounters {
        self.decoder.counters()
    }

    /// Records decoded that did not fit in the caller's vector.
    pub fn shed(&self) -> u64 {
        self.shed
    }

    /// The record period, s.
    pub fn sample_period(&self) -> f64 {
        self.device.sample_period()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::Rod;
    use crate::scene::{Effects, LoadProgram, SensorTable};
    use crate::sensor::ati::{AtiDecoder, RECORD_LEN};

    fn scene(rate_hz: f64, effects: Effects) -> Scene {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        let sensor = SensorTable {
            protocol: Protocol::Ati,
            rate_hz,
            ..SensorTable::default()
        };
        let load = LoadProgram::Constant {
            force: [0.0, 0.5, 0.0],
            moment: [0.0; 3],
        };
        Scene::new(rod, sensor, load, effects).unwrap()
    }

    fn collect(datagrams: &mut Vec<Vec<u8>>) -> impl FnMut(&[u8], usize) + '_ {
        |d, _| datagrams.push(d.to_vec())
    }

    #[test]
    fn silent_until_asked_then_streams_and_stops() {
        let mut dev = AtiDevice::new(scene(1000.0, Effects::default())).unwrap();
        let mut out = Vec::new();
        dev.poll(0.5, &mut collect(&mut out));
        assert!(out.is_empty());
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.5, &mut collect(&mut out));
        dev.poll(0.6, &mut collect(&mut out));
        assert!((99..=101).contains(&out.len()), "{}", out.len());
        assert!(out.iter().all(|d| d.len() == RECORD_LEN));
        let mut d = AtiDecoder::new(CountsPerUnit::new(1e6, 1e6).unwrap());
        let mut frames = Vec::new();
        for g in &out {
            d.push_datagram(g, |f| frames.push(f));
        }
        assert_eq!(frames.len() as u64, dev.stats().records_sent);
        assert_eq!(frames[0].record.rdt_sequence, 0);
        // The tip force bends the rod about z: a base moment near 0.5 N·m, less than L f.
        let mz = frames[0].frame.wrench.moment.z;
        assert!(mz > 0.3 && mz < 0.5, "{mz}");
        assert!(d.counters().is_clean(), "{}", d.counters());
        out.clear();
        dev.receive(&Request::STOP.encode(), 0.6, &mut collect(&mut out));
        dev.poll(1.0, &mut collect(&mut out));
        assert!(out.is_empty());
        // A sample count stops by itself; buffered packs rdt_buffer records.
        let mut dev = AtiDevice::new(scene(1000.0, Effects::default())).unwrap();
        let start = Request {
            command: Command::StartBuffered,
            sample_count: 25,
        };
        dev.receive(&start.encode(), 0.0, &mut collect(&mut out));
        dev.poll(1.0, &mut collect(&mut out));
        let lens: Vec<usize> = out.iter().map(Vec::len).collect();
        assert_eq!(lens, [360, 360, 180]);
        assert_eq!(dev.streaming(), None);
        assert_eq!(dev.stats().bad_requests, 0);
        dev.receive(b"hello", 1.0, &mut collect(&mut out));
        assert_eq!(dev.stats().bad_requests, 1);
    }

    #[test]
    fn drops_are_gaps_and_a_reboot_is_a_silence() {
        let effects: Effects = toml::from_str(
            "[dropped_frames]\nprobability = 0.1\n[reboot]\nat_s = 0.5\ndown_s = 0.25\n\
             [timestamp_wrap]\nstart_us = 4294967000\n",
        )
        .unwrap();
        let mut dev = AtiDevice::new(scene(2000.0, effects)).unwrap();
        let mut out = Vec::new();
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.0, &mut collect(&mut out));
        dev.poll(0.7, &mut collect(&mut out));
        let s = dev.stats();
        assert_eq!(s.reboots, 1);
        assert!(dev.is_down());
        assert!((999..=1001).contains(&s.records_generated), "{s:?}");
        let mut d = AtiDecoder::new(CountsPerUnit::new(1e6, 1e6).unwrap());
        let mut n = 0;
        for g in &out {
            d.push_datagram(g, |_| n += 1);
        }
        let c = d.counters();
        // Across the sequence wrap: every record numbered is received or a counted gap
        // (the last ones dropped are after the last received).
        let last = d.last_sequence().unwrap().0;
        let tail = u64::from(s.last_rdt_sequence.unwrap().wrapping_sub(last));
        assert_eq!(
            c.faults.frames + c.faults.lost_samples + tail,
            s.records_generated,
            "{c}"
        );
        assert_eq!(s.dropped, c.faults.lost_samples + tail);
        // Down: requests are ignored, nothing is sent.
        out.clear();
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.7, &mut collect(&mut out));
        dev.poll(0.74, &mut collect(&mut out));
        assert!(out.is_empty());
        // Up again (0.75): not streaming until asked, then from rdt_sequence 0.
        dev.poll(0.8, &mut collect(&mut out));
        assert!(out.is_empty() && !dev.is_down());
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.8, &mut collect(&mut out));
        dev.poll(0.81, &mut collect(&mut out));
        assert_eq!(dev.stats().first_rdt_sequence, Some(0));
        assert!(!out.is_empty());
    }

    #[test]
    fn saturation_sets_the_status_and_bias_tares() {
        let effects: Effects =
            toml::from_str("[saturation]\nforce = [10, 10, 10]\nmoment = [0.2, 0.2, 0.2]\n").unwrap();
        let mut dev = AtiDevice::new(scene(1000.0, effects)).unwrap();
        let mut out = Vec::new();
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.0, &mut collect(&mut out));
        dev.poll(0.01, &mut collect(&mut out));
        let r = RdtRecord::decode(out[0].as_slice().try_into().unwrap());
        assert!(r.status.has(SIM_OVERRANGE_STATUS));
        assert_eq!(r.counts[5], 200_000);
        let mut dev = AtiDevice::new(scene(1000.0, Effects::default())).unwrap();
        dev.receive(&Request::start(RdtMode::RealTime).encode(), 0.0, &mut collect(&mut out));
        dev.poll(0.01, &mut collect(&mut out));
        let bias = Request {
            command: Command::SetSoftwareBias,
            sample_count: 0,
        };
        out.clear();
        dev.receive(&bias.encode(), 0.01, &mut collect(&mut out));
        dev.poll(0.02, &mut collect(&mut out));
        let r = RdtRecord::decode(out.last().unwrap().as_slice().try_into().unwrap());
        assert!(r.counts.iter().all(|c| c.abs() <= 1), "{r:?}");
        assert!(dev.xml().contains("<cfgcpf>1000000</cfgcpf>"));
    }

    #[test]
    fn in_process_every_record_in_order_through_a_reboot() {
        let effects: Effects =
            toml::from_str("[dropped_frames]\nprobability = 0.01\n[reboot]\nat_s = 0.2\ndown_s = 0.1\n").unwrap();
        let mut sim = SimulatedNetFt::new(
            scene(7000.0, effects),
            Mounting::IDENTITY,
            RdtMode::Buffered,
            Pace::AsFastAsPossible,
        )
        .unwrap();
        let mut out = Vec::with_capacity(64);
        let mut total = 0u64;
        let mut worst: f64 = 0.0;
        while sim.device().stats().records_generated < 3000 {
            out.clear();
            total += sim.poll(Duration::from_millis(10), &mut out) as u64;
            // A constant load: every record's truth is the last one's, to the counts' resolution.
            let truth = sim.device().last_wrench();
            for s in &out {
                worst = worst.max((s.wrench.moment - truth.moment).length() + (s.wrench.force - truth.force).length());
            }
        }
        let (s, c) = (sim.device().stats(), sim.counters());
        assert_eq!(s.reboots, 1);
        assert_eq!(s.starts, 2, "asked again once it was up");
        assert_eq!((c.restarts, c.out_of_sequence), (1, 0));
        assert_eq!(total, c.faults.frames);
        assert_eq!(sim.shed(), 0);
        // Every record numbered is decoded or a counted gap, but the last dropped before
        // the reboot (invisible: the new stream starts again at 0) and the trailing ones.
        assert!(c.faults.frames + c.faults.lost_samples <= s.records_generated);
        assert!(s.records_generated - c.faults.frames - c.faults.lost_samples <= s.dropped);
        assert!(worst < 2e-6, "{worst}");
    }
}
