//! The simulated sensor firmware, sans-I/O: bytes from the host in, bytes to
//! the host out, driven by the caller's clock (seconds since boot). The same
//! machine runs on a pseudo-terminal ([`super::pty`]) and in-process
//! ([`super::source`]), and in tests with a made-up clock.
//!
//! Bota: boot text, the ASCII command/acknowledge protocol (`C`, `R`, `I`, `#`,
//! `c`, `f`, `b`, `m`, `s`, `l`, `w`), binary frames at the sinc filter's rate.
//! Robotiq: the Modbus start request and its reply, the stream at `rate_hz`,
//! stopped by any 0xFF byte.

use super::moving::TrueRod;
use super::{Scene, SceneError};
use crate::rng::Rng;
use crate::sensor::bota::{self, BotaAck, BotaCommand, BotaFrame, CommandCollector, DataFormat};
use crate::sensor::robotiq::{self, RobotiqFrame};
use crate::sensor::{Protocol, SensorStatus, SensorWrench};
use crate::wrench::BaseWrench;

/// After this long without a byte, a partly received `b` or `m` command (whose last
/// value has no terminator) is taken as complete, s. Long, because a busy host's
/// pauses between characters stretch; `c` and `f` end by their field count instead.
pub const COMMAND_IDLE_S: f64 = 0.25;
/// At most this many samples are generated in one poll after the caller fell behind
/// (older ones are skipped as if the sensor had been off).
pub const MAX_CATCH_UP: u64 = 10_000;

/// Return code the simulator acknowledges a command with when it cannot do it.
pub const RC_NOT_SIMULATED: i32 = 1;
/// Return code for a setup command sent outside configuration mode.
pub const RC_NOT_IN_CONFIG_MODE: i32 = 2;
/// Return code for a filter or baud setting whose stream the serial line cannot carry
/// (scenes with `[effects.link]`).
pub const RC_LINE_TOO_SLOW: i32 = 3;

/// Counts of one stream (from start to stop) or of all streams together.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Samples the sensor produced while streaming (written, dropped or corrupted).
    pub frames_generated: u64,
    /// Frames dropped on purpose (effect `dropped_frames`): never sent.
    pub dropped: u64,
    /// Frames sent with a flipped bit (effect `bit_flips`).
    pub corrupted: u64,
    /// Garbage bytes sent between frames (effect `garbage`).
    pub garbage_bytes: u64,
    /// Frames with a clamped channel (effect `saturation`).
    pub saturated: u64,
    /// Frames not sent because the output was full (the host did not read): like a
    /// UART's full FIFO, a new frame is dropped whole, never cut.
    pub undelivered: u64,
    /// Timestamp of the first sample generated, µs (Bota).
    pub first_timestamp_us: Option<u32>,
    /// Timestamp of the last sample generated, µs (Bota).
    pub last_timestamp_us: Option<u32>,
}

impl StreamStats {
    fn add(&mut self, o: &StreamStats) {
        self.frames_generated += o.frames_generated;
        self.dropped += o.dropped;
        self.corrupted += o.corrupted;
        self.garbage_bytes += o.garbage_bytes;
        self.saturated += o.saturated;
        self.undelivered += o.undelivered;
        self.first_timestamp_us = self.first_timestamp_us.or(o.first_timestamp_us);
        self.last_timestamp_us = o.last_timestamp_us.or(self.last_timestamp_us);
    }
}

/// What the firmware did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FirmwareStats {
    /// The stream running now, or the last one.
    pub last_stream: StreamStats,
    /// All earlier streams (not including `last_stream`).
    pub earlier_streams: StreamStats,
    /// Times streaming started.
    pub streams: u64,
    /// Commands received (Bota) or start requests (Robotiq).
    pub commands: u64,
    /// Command texts that were not understood.
    pub bad_commands: u64,
}

impl FirmwareStats {
    /// All streams together.
    pub fn total(&self) -> StreamStats {
        let mut t = self.earlier_streams;
        t.add(&self.last_stream);
        t
    }
}

/// The truth of one generated sample, for judging accuracy end to end.
#[derive(Clone, Copy, Debug)]
pub struct Truth<'a> {
    /// Time since boot, s.
    pub time: f64,
    /// The sensor timestamp the frame carries, µs (Bota; the sample's clock for Robotiq;
    /// ATI: the record's rdt_sequence).
    pub timestamp_us: u32,
    /// False when the frame was dropped on purpose; a corrupted frame counts as sent.
    pub sent: bool,
    /// The tip force and moment applied, N and N·m, base frame.
    pub tip_load: (glam::DVec3, glam::DVec3),
    /// Gravity in the base frame, m/s² (turns with a `[base_tilt]`; zero without weight).
    pub gravity: glam::DVec3,
    /// The true base wrench (before mounting and sensor effects).
    pub wrench: BaseWrench,
    /// The true shape, base frame.
    pub shape: &'a crate::shape::RodShape,
    /// The actuation values the truth was solved with, one per actuator of the rod
    /// (the scene's `[actuation]` held at `time`; none without one).
    pub actuation: &'a [f64],
}

/// Receives the [`Truth`] of every sample generated while streaming.
pub struct TruthSink(pub Box<dyn FnMut(&Truth<'_>) + Send>);

impl std::fmt::Debug for TruthSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TruthSink")
    }
}

/// The firmware of one simulated sensor.
#[derive(Debug)]
pub struct Firmware {
    truth: Option<TruthSink>,
    scene: Scene,
    protocol: Protocol,
    solver: TrueRod,
    rng: Rng,
    streaming: bool,
    /// Sample period, s.
    period: f64,
    /// The sensor clock: sample `index` is at `origin_time + (index - origin_index) * period`.
    origin_time: f64,
    origin_index: u64,
    next_index: u64,
    timestamp_origin: u32,
    collector: CommandCollector,
    last_rx: f64,
    modbus_rx: [u8; 11],
    offsets: [f64; 6],
    held: Vec<u8>,
    next_burst: f64,
    stats: FirmwareStats,
    last_wrench: BaseWrench,
    last_gravity: glam::DVec3,
    output_cap: Option<usize>,
    /// At most this many bytes in the output and the firmware's own buffers (the burst's
    /// held frames, the line's bytes) after a poll; frames due beyond it wait for the
    /// next poll (`set_chunk`).
    chunk: Option<usize>,
    /// With `[effects.link]`: the line's baud rate, the bytes waiting to go out on it,
    /// and the time up to which the line has sent.
    link_baud: Option<u32>,
    line: std::collections::VecDeque<u8>,
    line_time: f64,
}

impl Firmware {
    /// The firmware for a scene; call [`Firmware::boot`] first.
    pub fn new(scene: Scene) -> Result<Self, SceneError> {
        let solver = TrueRod::new(&scene)?;
        let protocol = crate::scene::serial_protocol(scene.sensor.protocol)?;
        let period = scene.sensor.sample_period();
        Ok(Self {
            truth: None,
            rng: Rng::new(scene.seed),
            timestamp_origin: scene.effects.timestamp_wrap.map_or(0, |w| w.start_us),
            protocol,
            solver,
            streaming: false,
            period,
            origin_time: 0.0,
            origin_index: 0,
            next_index: 0,
            collector: CommandCollector::new(),
            last_rx: 0.0,
            modbus_rx: [0; 11],
            offsets: [0.0; 6],
            // Room for a burst: held frames never reallocate on the way (the daemon's estimating
            // thread runs the in-process simulator, and allocates nothing).
            held: Vec::with_capacity(if scene.effects.burst.is_some() { 64 * 1024 } else { 0 }),
            next_burst: 0.0,
            stats: FirmwareStats::default(),
            last_wrench: BaseWrench::ZERO,
            last_gravity: glam::DVec3::ZERO,
            output_cap: None,
            chunk: None,
            link_baud: scene
                .effects
                .link
                .map(|l| l.baud.or(protocol.default_baud()).unwrap_or(0)),
            line: std::collections::VecDeque::with_capacity(if scene.effects.link.is_some() { 64 * 1024 } else { 0 }),
            line_time: 0.0,
            scene,
        })
    }

    /// Calls `sink` with the truth of every sample generated from now on.
    pub fn set_truth_sink(&mut self, sink: TruthSink) {
        self.truth = Some(sink);
    }

    /// Frames are not sent (counted [`StreamStats::undelivered`]) while the output
    /// buffer holds this many bytes or more. `None` (the default): no limit.
    pub fn set_output_cap(&mut self, cap: Option<usize>) {
        self.output_cap = cap;
    }

    /// At most `max_bytes` in the output buffer and the firmware's own (a burst's held
    /// frames, a slow line's bytes) after a poll: frames due beyond it are generated by the
    /// next polls, none lost. So a caller whose buffers hold `max_bytes` never has them
    /// grow when it falls behind (the in-process simulator on the daemon's estimating
    /// thread, which allocates nothing); a poll still makes at least one frame's progress
    /// when the buffers are empty. `None` (the default): every frame due in one poll.
    pub fn set_chunk(&mut self, max_bytes: Option<usize>) {
        self.chunk = max_bytes;
    }

    /// True when one more frame (with its garbage) fits in the chunk.
    fn has_room(&self, out: &[u8]) -> bool {
        let Some(chunk) = self.chunk else {
            return true;
        };
        let pending = out.len() + self.held.len() + self.line.len();
        let frame = self.protocol.frame_len() + self.scene.effects.garbage.map_or(0, |g| g.max_len);
        pending == 0 || pending + frame <= chunk
    }

    /// The scene it plays.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The protocol the firmware speaks.
    pub fn protocol(&self) -> Protocol {
        self.protocol
    }

    /// True while streaming frames.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The sample period, s.
    pub fn sample_period(&self) -> f64 {
        self.period
    }

    /// What the firmware did so far.
    pub fn stats(&self) -> FirmwareStats {
        self.stats
    }

    /// Gravity in the base frame of the last sample generated, m/s² (with a `[base_tilt]`
    /// it turns; what `Estimator::estimate_with_gravity` needs).
    pub fn last_gravity(&self) -> glam::DVec3 {
        self.last_gravity
    }

    /// The true base wrench of the last sample generated.
    pub fn last_wrench(&self) -> BaseWrench {
        self.last_wrench
    }

    /// The true shape of the last sample generated (base frame).
    pub fn last_shape(&self) -> &crate::shape::RodShape {
        self.solver.shape()
    }

    /// The actuation values of the last sample generated (none without an `[actuation]`).
    pub fn last_actuation(&self) -> &[f64] {
        self.solver.actuation()
    }

    /// Powers on at time `now` (s): Bota prints its boot text and, if the scene
    /// says so, starts streaming; Robotiq waits for the start request.
    pub fn boot(&mut self, now: f64, out: &mut Vec<u8>) {
        self.set_streaming(false, out);
        self.reanchor(now);
        if self.protocol == Protocol::Bota {
            out.extend_from_slice(
                format!(
                    "App Init\r\nname: rodshape firmware-sim\r\nS/N: SIM{:08}\r\nFW version: sim-{}\r\n",
                    self.scene.seed % 100_000_000,
                    env!("CARGO_PKG_VERSION")
                )
                .as_bytes(),
            );
            if self.scene.sensor.stream_at_boot {
                self.set_streaming(true, out);
            }
        }
    }

    /// Restarts the sensor clock at `now` with the current period.
    fn reanchor(&mut self, now: f64) {
        self.origin_time = now;
        self.origin_index = self.next_index;
    }

    fn sample_time(&self, index: u64) -> f64 {
        self.origin_time + (index - self.origin_index) as f64 * self.period
    }

    fn set_streaming(&mut self, on: bool, out: &mut Vec<u8>) {
        if on && !self.streaming {
            self.stats.earlier_streams.add(&self.stats.last_stream);
            self.stats.last_stream = StreamStats::default();
            self.stats.streams += 1;
        }
        if !on {
            out.append(&mut self.held);
        }
        self.streaming = on;
    }

    /// Bytes from the host, received at `now` (s); replies go to `out`.
    pub fn receive(&mut self, bytes: &[u8], now: f64, out: &mut Vec<u8>) {
        if bytes.is_empty() {
            return;
        }
        // Samples due before these bytes arrived go out first.
        self.poll(now, out);
        let start = out.len();
        self.last_rx = now;
        for &b in bytes {
            match self.protocol {
                Protocol::Bota => {
                    if let Some(cmd) = self.collector.push(b) {
                        self.handle_bota(cmd, now, out);
                    }
                }
                Protocol::Robotiq => self.receive_robotiq(b, out),
                // Refused by `Firmware::new`: an ATI device is `scene::ati::AtiDevice`.
                Protocol::Ati => {}
            }
        }
        self.pace(start, now, out);
    }

    fn receive_robotiq(&mut self, b: u8, out: &mut Vec<u8>) {
        if self.streaming {
            if b == 0xFF {
                self.set_streaming(false, out);
            }
            return;
        }
        self.modbus_rx.copy_within(1.., 0);
        self.modbus_rx[10] = b;
        if self.modbus_rx == robotiq::start_stream_request() {
            self.stats.commands += 1;
            out.extend_from_slice(&robotiq::start_stream_reply());
            self.modbus_rx = [0; 11];
            self.set_streaming(true, out);
        }
    }

    fn handle_bota(&mut self, cmd: Result<BotaCommand, bota::BotaError>, now: f64, out: &mut Vec<u8>) {
        let Ok(cmd) = cmd else {
            self.stats.bad_commands += 1;
            return;
        };
        self.stats.commands += 1;
        let configuring = !self.streaming;
        let code = match cmd {
            BotaCommand::ConfigMode => {
                self.set_streaming(false, out);
                0
            }
            BotaCommand::RunMode => {
                self.set_streaming(true, out);
                0
            }
            BotaCommand::SoftReset => {
                out.extend_from_slice(BotaAck::ok('I').to_ascii().as_bytes());
                self.boot(now, out);
                return;
            }
            BotaCommand::HardReset => {
                self.boot(now, out);
                return;
            }
            _ if !configuring => RC_NOT_IN_CONFIG_MODE,
            BotaCommand::CommSetup { format, baud_code, .. } => {
                let baud = bota::BAUD_RATES.get(usize::from(baud_code)).copied();
                if format != DataFormat::Binary {
                    RC_NOT_SIMULATED
                } else if let (Some(link), Some(baud)) = (self.scene.effects.link, baud) {
                    // The line runs at the baud the host sets, unless the scene fixes it.
                    let previous = self.link_baud;
                    self.link_baud = Some(link.baud.unwrap_or(baud));
                    if self.line_carries(self.period) {
                        0
                    } else {
                        self.link_baud = previous;
                        RC_LINE_TOO_SLOW
                    }
                } else {
                    0
                }
            }
            BotaCommand::FilterSetup { sinc, .. } => {
                let period = bota::sample_period_us(sinc) * 1e-6;
                if self.line_carries(period) {
                    self.period = period;
                    self.reanchor(now.max(self.sample_time(self.next_index)));
                    0
                } else {
                    RC_LINE_TOO_SLOW
                }
            }
            BotaCommand::Offsets(v) => {
                self.offsets = v;
                0
            }
            BotaCommand::PrintConfig => {
                out.extend_from_slice(
                    format!(
                        "sinc period: {} us\r\noffsets: {:?}\r\n",
                        self.period * 1e6,
                        self.offsets
                    )
                    .as_bytes(),
                );
                0
            }
            BotaCommand::CalibrationRow { .. } | BotaCommand::Save | BotaCommand::Load => 0,
        };
        out.extend_from_slice(
            BotaAck {
                device: 0,
                letter: cmd.letter(),
                code,
            }
            .to_ascii()
            .as_bytes(),
        );
    }

    /// The line's baud rate (`[effects.link]`), `None` without the link effect.
    pub fn link_baud(&self) -> Option<u32> {
        self.link_baud
    }

    /// Moves what was written to `out` from `start` on onto the line, then lets out
    /// what the line has carried by `now`. Without the link effect: nothing to do.
    fn pace(&mut self, start: usize, now: f64, out: &mut Vec<u8>) {
        let Some(baud) = self.link_baud else {
            return;
        };
        let rate = crate::scene::line_bytes_per_second(baud);
        if self.line.is_empty() {
            // An idle line starts sending when the bytes come.
            self.line_time = self.line_time.max(now);
        }
        self.line.extend(out.drain(start..));
        let due = ((now - self.line_time) * rate + 1e-9).floor().max(0.0);
        let n = (due as usize).min(self.line.len());
        out.extend(self.line.drain(..n));
        self.line_time += n as f64 / rate;
        if self.line.is_empty() {
            self.line_time = self.line_time.min(now);
        }
    }

    /// True when `period_s` frames fit on the line (or there is no link effect).
    fn line_carries(&self, period_s: f64) -> bool {
        let len = self.protocol.frame_len();
        self.link_baud
            .is_none_or(|baud| crate::scene::check_link(len, period_s, baud).is_ok())
    }

    /// The instant of the next sample the sensor makes, s (in the past while it does not
    /// stream: the clock runs on at the next poll).
    pub fn next_sample_time(&self) -> f64 {
        self.sample_time(self.next_index)
    }

    /// The time of the next thing the firmware will do by itself, s.
    pub fn next_deadline(&self) -> f64 {
        // A full chunk (`set_chunk`) makes no frame until the burst or the line drains it.
        let mut t = if self.has_room(&[]) {
            self.sample_time(self.next_index)
        } else {
            f64::INFINITY
        };
        if let Some(baud) = self.link_baud
            && !self.line.is_empty()
        {
            let rate = crate::scene::line_bytes_per_second(baud);
            t = t.min(self.line_time + self.line.len().min(bota::FRAME_LEN) as f64 / rate);
        }
        if self.collector.awaits_idle() {
            t = t.min(self.last_rx + COMMAND_IDLE_S);
        }
        if !self.held.is_empty() {
            t = t.min(self.next_burst);
        }
        t
    }

    /// Advances to `now` (s): generates every sample due, writes frames to `out`
    /// (with `[effects.link]`: what the line has carried by `now`).
    pub fn poll(&mut self, now: f64, out: &mut Vec<u8>) {
        let start = out.len();
        self.poll_unpaced(now, out);
        self.pace(start, now, out);
    }

    fn poll_unpaced(&mut self, now: f64, out: &mut Vec<u8>) {
        if self.collector.awaits_idle()
            && now - self.last_rx >= COMMAND_IDLE_S
            && let Some(cmd) = self.collector.flush()
        {
            self.handle_bota(cmd, now, out);
        }
        // The epsilon makes a clock standing exactly on a sample time count that sample as due.
        // Saturating: a clock at inf (or 1e300 s at a 1e-300 Hz rate) must not overflow
        // (found by tests/it/fuzz_long.rs).
        let due = ((now - self.origin_time) / self.period + 1e-9).floor();
        let due = if due < 0.0 || due.is_nan() {
            0
        } else {
            self.origin_index.saturating_add(due as u64).saturating_add(1)
        };
        if due > self.next_index.saturating_add(MAX_CATCH_UP) || !self.streaming {
            // Not streaming (or far behind): the clock runs on without frames.
            self.next_index = self
                .next_index
                .max(due.saturating_sub(if self.streaming { MAX_CATCH_UP } else { 0 }));
        }
        while self.next_index < due && self.streaming && self.has_room(out) {
            let index = self.next_index;
            self.next_index += 1;
            self.generate(index, out);
        }
        if let Some(b) = self.scene.effects.burst {
            let p = b.period_ms * 1e-3;
            if now >= self.next_burst {
                out.append(&mut self.held);
                self.next_burst = (now / p).floor() * p + p;
            }
        }
    }

    /// One sample: true wrench, sensor effects, frame, frame faults.
    fn generate(&mut self, index: u64, out: &mut Vec<u8>) {
        let t = self.sample_time(index);
        let timestamp = self.timestamp_origin.wrapping_add((t * 1e6).round() as u64 as u32);
        let s = &mut self.stats.last_stream;
        s.frames_generated += 1;
        s.first_timestamp_us = s.first_timestamp_us.or(Some(timestamp));
        s.last_timestamp_us = Some(timestamp);

        let (f_t, m_t) = self.scene.load.at(t);
        let gravity = self.scene.gravity_at(t);
        let mut status = 0u16;
        let wrench = match self.solver.wrench_at(&self.scene, t, (f_t, m_t), gravity) {
            Ok(w) => w,
            Err(_) => {
                status |= SensorStatus::INVALID_MEASUREMENTS;
                BaseWrench::ZERO
            }
        };
        self.last_wrench = wrench;
        self.last_gravity = gravity;
        let (reading, temperature, saturated) = self.apply_effects(&wrench, t);
        if saturated {
            status |= SensorStatus::OVERRANGE;
            self.stats.last_stream.saturated += 1;
        }
        let e = &self.scene.effects;
        let (drop_p, flip_p, garbage) = (
            e.dropped_frames.map_or(0.0, |p| p.probability),
            e.bit_flips.map_or(0.0, |p| p.probability),
            e.garbage,
        );
        let burst = e.burst.is_some();
        let dropped = self.rng.chance(drop_p);
        if let Some(sink) = &mut self.truth {
            (sink.0)(&Truth {
                time: t,
                timestamp_us: timestamp,
                sent: !dropped,
                tip_load: (f_t, m_t),
                gravity,
                wrench,
                shape: self.solver.shape(),
                actuation: self.solver.actuation(),
            });
        }
        if dropped {
            self.stats.last_stream.dropped += 1;
            return;
        }
        let mut frame = [0u8; bota::FRAME_LEN];
        let len = match self.protocol {
            Protocol::Bota => {
                let a = reading.to_array().map(|x| x as f32);
                frame.copy_from_slice(
                    &BotaFrame {
                        status,
                        force: [a[0], a[1], a[2]],
                        moment: [a[3], a[4], a[5]],
                        timestamp_us: timestamp,
                        temperature: temperature as f32,
                    }
                    .encode(),
                );
                bota::FRAME_LEN
            }
            Protocol::Robotiq => {
                let (f, _) = RobotiqFrame::quantise(&reading);
                frame[..robotiq::FRAME_LEN].copy_from_slice(&f.encode());
                robotiq::FRAME_LEN
            }
            // Refused by `Firmware::new`: an ATI device sends no serial frames.
            Protocol::Ati => return,
        };
        if self.rng.chance(flip_p) {
            let bit = self.rng.below(len * 8);
            frame[bit / 8] ^= 1 << (bit % 8);
            self.stats.last_stream.corrupted += 1;
        }
        let sink = if burst { &mut self.held } else { &mut *out };
        if self.output_cap.is_some_and(|cap| sink.len() >= cap) {
            self.stats.last_stream.undelivered += 1;
            return;
        }
        sink.extend_from_slice(&frame[..len]);
        if let Some(g) = garbage
            && self.rng.chance(g.probability)
        {
            let n = 1 + self.rng.below(g.max_len);
            for _ in 0..n {
                let b = self.rng.next_u64() as u8;
                sink.push(b);
            }
            self.stats.last_stream.garbage_bytes += n as u64;
        }
    }

    /// Mounting, bias, drift, temperature, noise, offsets, saturation and
    /// quantisation; returns the reading, the temperature and whether it saturated.
    fn apply_effects(&mut self, wrench: &BaseWrench, t: f64) -> (SensorWrench, f64, bool) {
        apply_effects(&self.scene, &mut self.rng, &self.offsets, wrench, t)
    }
}

/// Mounting, bias, drift, temperature, noise, offsets, saturation and
/// quantisation (the sensor effects shared by every protocol); returns the reading, the temperature and whether it saturated.
pub(crate) fn apply_effects(
    scene: &Scene,
    rng: &mut Rng,
    offsets: &[f64; 6],
    wrench: &BaseWrench,
    t: f64,
) -> (SensorWrench, f64, bool) {
    let e = &scene.effects;
    let mut a = scene.mounting.reading_for(wrench).to_array();
    let add = |a: &mut [f64; 6], c: &super::Channels, k: f64| {
        for i in 0..3 {
            a[i] += c.force[i] * k;
            a[i + 3] += c.moment[i] * k;
        }
    };
    if let Some(b) = &e.bias {
        add(&mut a, b, 1.0);
    }
    if let Some(d) = &e.bias_drift {
        add(&mut a, d, t);
    }
    let mut temperature = 25.0;
    if let Some(tc) = &e.temperature {
        temperature = tc.start_c + tc.rise_c_per_s * t;
        add(&mut a, &tc.drift_per_c, tc.rise_c_per_s * t);
    }
    if let Some(n) = e.noise {
        for i in 0..3 {
            a[i] += n.force[i] * rng.normal();
            a[i + 3] += n.moment[i] * rng.normal();
        }
    }
    for (x, o) in a.iter_mut().zip(offsets) {
        *x -= o;
    }
    let mut saturated = false;
    if let Some(s) = &e.saturation {
        for (i, x) in a.iter_mut().enumerate() {
            let limit = if i < 3 { s.force[i] } else { s.moment[i - 3] };
            if x.abs() > limit {
                *x = x.clamp(-limit, limit);
                saturated = true;
            }
        }
    }
    if let Some(q) = &e.quantisation {
        for (i, x) in a.iter_mut().enumerate() {
            let step = if i < 3 { q.force[i] } else { q.moment[i - 3] };
            if step > 0.0 {
                *x = (*x / step).round() * step;
            }
        }
    }
    (SensorWrench::from_array(a), temperature, saturated)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::Rod;
    use crate::scene::{Effects, LoadProgram, Protocol, SensorTable};
    use crate::sensor::FrameDecoder;
    use crate::sensor::bota::{AckScanner, BotaDecoder};
    use crate::sensor::robotiq::RobotiqDecoder;

    fn scene(protocol: Protocol, effects: Effects) -> Scene {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        let sensor = SensorTable {
            protocol,
            stream_at_boot: false,
            rate_hz: 800.0,
            ..SensorTable::default()
        };
        let load = LoadProgram::Constant {
            force: [0.0, 0.5, 0.0],
            moment: [0.0; 3],
        };
        Scene::new(rod, sensor, load, effects).unwrap()
    }

    #[test]
    fn bota_commands_are_acknowledged_and_the_stream_follows() {
        let mut fw = Firmware::new(scene(Protocol::Bota, Effects::default())).unwrap();
        let mut out = Vec::new();
        fw.boot(0.0, &mut out);
        assert!(String::from_utf8_lossy(&out).contains("App Init"));
        out.clear();
        for (i, cmd) in ["C", "c,0,1,0,3", "f,64,0,1,0", "R"].iter().enumerate() {
            fw.receive(cmd.as_bytes(), 0.001 * i as f64, &mut out);
        }
        let mut acks = AckScanner::new();
        let letters: String = out.iter().filter_map(|b| acks.push(*b)).map(|a| a.letter).collect();
        assert_eq!(letters, "CcfR");
        out.clear();
        fw.poll(0.1, &mut out);
        let mut d = BotaDecoder::with_sample_period_us(1250.0);
        let mut frames = Vec::new();
        d.push_slice(&out, |f| frames.push(f));
        assert_eq!(frames.len() as u64, fw.stats().last_stream.frames_generated);
        assert!((75..=80).contains(&frames.len()), "{}", frames.len());
        // The tip force bends the rod about z: the base moment has a z-component near 0.5 N·m, less than L f.
        let m = frames[0].wrench.moment.z;
        assert!(m > 0.3 && m < 0.5, "{m}");
        assert!(d.counters().is_clean(), "{}", d.counters());
        out.clear();
        fw.receive(b"C", 0.1, &mut out);
        fw.poll(0.2, &mut out);
        assert_eq!(out, BotaAck::ok('C').to_ascii().as_bytes());
        // A setup command while streaming is refused.
        fw.receive(b"R", 0.2, &mut out);
        out.clear();
        fw.receive(b"f,256,0,1,0", 0.2, &mut out);
        let mut acks = AckScanner::new();
        let codes: Vec<i32> = out.iter().filter_map(|b| acks.push(*b)).map(|a| a.code).collect();
        assert_eq!(codes, [RC_NOT_IN_CONFIG_MODE]);
    }

    /// With a chunk, a caller far behind gets every frame due over several polls, in
    /// order, and its buffer never grows (the in-process simulator on the daemon's
    /// estimating thread); with a burst too.
    #[test]
    fn a_chunk_spreads_a_catch_up_over_polls_and_loses_nothing() {
        const CHUNK: usize = 4096;
        for burst in [None, Some(crate::scene::BurstEffect { period_ms: 20.0 })] {
            let effects = Effects {
                burst,
                ..Effects::default()
            };
            let mut fw = Firmware::new(scene(Protocol::Bota, effects)).unwrap();
            let mut out = Vec::with_capacity(8192);
            fw.boot(0.0, &mut out);
            fw.receive(b"R", 0.0, &mut out);
            fw.set_chunk(Some(CHUNK));
            let (room, mut decoder, mut frames) = (out.capacity(), BotaDecoder::with_sample_period_us(1250.0), 0);
            // 5 s behind: every frame of 5 s due at once (4000 at 800 Hz, 148 kB).
            let due = (5.0 / fw.scene().sensor.sample_period()).round() as usize;
            let fewest_polls = due * bota::FRAME_LEN / CHUNK;
            let mut polls = 0;
            while frames < due && polls < 10_000 {
                let now = 5.0 + 1e-4 * polls as f64;
                out.clear();
                fw.poll(now, &mut out);
                assert!(out.len() <= CHUNK + bota::FRAME_LEN, "{} bytes in one poll", out.len());
                assert_eq!(out.capacity(), room, "the buffer grew");
                decoder.push_slice(&out, |_| frames += 1);
                // Behind, the next deadline is now, unless the chunk is full: then the
                // burst's (no spinning on a full chunk).
                assert!(fw.has_room(&[]) || fw.next_deadline() > now, "burst {burst:?}");
                polls += 1;
            }
            assert!(
                frames >= due && polls >= fewest_polls,
                "{frames} of {due} frames in {polls} polls, burst {burst:?}"
            );
            assert!(decoder.counters().is_clean(), "{}", decoder.counters());
            assert_eq!(fw.stats().last_stream.undelivered, 0);
        }
    }

    /// `[effects.link]`: bytes leave at the baud rate (10 bits a byte), and a filter
    /// whose stream the line cannot carry is refused with its own return code.
    #[test]
    fn the_link_paces_bytes_at_its_baud_rate_and_refuses_what_it_cannot_carry() {
        let effects = Effects {
            link: Some(crate::scene::LinkEffect { baud: Some(460_800) }),
            ..Effects::default()
        };
        let mut fw = Firmware::new(scene(Protocol::Bota, effects.clone())).unwrap();
        let mut out = Vec::new();
        fw.boot(0.0, &mut out);
        fw.receive(b"C", 0.0, &mut out);
        out.clear();
        // 6.4 kHz of 37-byte frames is 236800 bytes/s: 460800 baud carries 46080.
        fw.receive(b"f,8,0,1,0", 0.01, &mut out);
        // The acknowledgements take their time on the line too.
        fw.poll(0.015, &mut out);
        let mut acks = AckScanner::new();
        let codes: Vec<(char, i32)> = out
            .iter()
            .filter_map(|b| acks.push(*b))
            .map(|a| (a.letter, a.code))
            .collect();
        assert_eq!(codes, [('C', 0), ('f', RC_LINE_TOO_SLOW)]);
        // 800 Hz fits (29600 bytes/s); then the line carries exactly what its rate allows.
        out.clear();
        fw.receive(b"f,64,0,1,0", 0.02, &mut out);
        fw.receive(b"R", 0.03, &mut out);
        let mut total = 0usize;
        let mut t = 0.03;
        while t < 1.0 {
            t += 0.0005;
            out.clear();
            fw.poll(t, &mut out);
            total += out.len();
            assert!(total as f64 <= (t - 0.0) * 46_080.0 + 1.0, "{total} bytes by {t} s");
        }
        // Everything generated went out (the line is not saturated at 800 Hz) ...
        let frames = fw.stats().last_stream.frames_generated as usize;
        assert!(total + fw.line.len() >= frames * bota::FRAME_LEN);
        // ... and never faster than the line: a frame takes 37 / 46080 s = 0.8 ms.
        assert!(fw.line.len() <= 2 * bota::FRAME_LEN, "{} bytes waiting", fw.line.len());
        // The scene itself is refused at a rate its line cannot carry.
        let sensor = crate::scene::SensorTable {
            sinc: 8,
            ..Default::default()
        };
        let err = Scene::new(
            crate::rod::Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap(),
            sensor,
            LoadProgram::Constant {
                force: [0.0, 0.1, 0.0],
                moment: [0.0; 3],
            },
            effects,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("46080 bytes/s") && err.contains("a real sensor could not"),
            "{err}"
        );
    }

    #[test]
    fn slow_characters_do_not_split_a_setup_command() {
        let mut fw = Firmware::new(scene(Protocol::Bota, Effects::default())).unwrap();
        let mut out = Vec::new();
        fw.boot(0.0, &mut out);
        out.clear();
        for (i, b) in b"c,0,1,0,3".iter().enumerate() {
            let t = i as f64 * 10.0 * COMMAND_IDLE_S;
            fw.poll(t, &mut out);
            fw.receive(&[*b], t, &mut out);
        }
        let mut acks = AckScanner::new();
        let got: Vec<_> = out.iter().filter_map(|b| acks.push(*b)).collect();
        assert_eq!(got, [BotaAck::ok('c')]);
        assert_eq!(fw.stats().bad_commands, 0);
    }

    #[test]
    fn robotiq_starts_on_request_and_stops_on_ff() {
        let mut fw = Firmware::new(scene(Protocol::Robotiq, Effects::default())).unwrap();
        let mut out = Vec::new();
        fw.boot(0.0, &mut out);
        fw.poll(0.5, &mut out);
        assert!(out.is_empty());
        fw.receive(&robotiq::start_stream_request(), 0.5, &mut out);
        assert_eq!(out, robotiq::start_stream_reply());
        out.clear();
        fw.poll(0.6, &mut out);
        let mut d = RobotiqDecoder::new();
        let mut n = 0;
        d.push_slice(&out, |_| n += 1);
        assert_eq!(n, fw.stats().last_stream.frames_generated);
        assert!(n >= 79);
        fw.receive(&robotiq::STOP, 0.6, &mut out);
        out.clear();
        fw.poll(1.0, &mut out);
        assert!(out.is_empty() && !fw.is_streaming());
    }

    #[test]
    fn faults_are_what_the_decoder_counts() {
        let effects: Effects = toml::from_str(
            "[dropped_frames]\nprobability = 0.05\n[bit_flips]\nprobability = 0.05\n\
             [timestamp_wrap]\nstart_us = 4294000000\n[noise]\nforce = [0.01, 0.01, 0.01]\n",
        )
        .unwrap();
        let mut fw = Firmware::new(scene(Protocol::Bota, effects)).unwrap();
        let mut out = Vec::new();
        fw.boot(0.0, &mut out);
        fw.receive(b"R", 0.0, &mut out);
        fw.poll(3.0, &mut out);
        fw.receive(b"C", 3.0, &mut out);
        let mut d = BotaDecoder::with_sample_period_us(1250.0);
        let mut frames = Vec::new();
        d.push_slice(&out, |f| frames.push(f));
        let s = fw.stats().last_stream;
        let c = d.counters();
        assert!(s.dropped > 50 && s.corrupted > 50, "{s:?}");
        // Every sample generated is a frame or a counted gap, across the timestamp wrap.
        let first = frames[0].sensor_time_us.unwrap();
        let last = frames.last().unwrap().sensor_time_us.unwrap();
        let head = u64::from(first.wrapping_sub(s.first_timestamp_us.unwrap())) / 1250;
        let tail = u64::from(s.last_timestamp_us.unwrap().wrapping_sub(last)) / 1250;
        assert_eq!(c.frames + c.lost_samples + head + tail, s.frames_generated, "{c} {s:?}");
        assert_eq!(c.timestamp_irregular, 0);
    }
}
