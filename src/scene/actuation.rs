//! A scene's actuation (`[actuation]`): a program per actuator of the rod (its tendons'
//! tensions, its chambers' values), played as the actuators' controller would: its
//! setpoints at `rate_hz`, each held until the next (a zero-order hold), and each sent
//! as a datagram `{"t": s, "values": [...]}` (what `rodshape run --actuation udp://` reads)
//! `lead_ms` before the instant it applies from, but after the sensor's samples of earlier
//! instants (unless `hold_for_samples = false`), `t` on the sensor's clock (seconds since
//! the simulated sensor booted: a Bota frame's timestamp in µs is `t` × 1e6).
//!
//! Held for the samples, a setpoint arrives after every sample of the one before it: a
//! daemon estimating each sample with the newest values (`run --actuation-clock arrival`)
//! has each sample's own. Not held, setpoints go out `lead_ms` ahead whatever the sensor's
//! samples: a controller streaming its setpoints ahead, which a daemon follows on the
//! sensor's clock (`run --actuation-clock sensor`: each sample with the values in effect
//! at its timestamp).
//!
//! The truth of every sample is the rod under the scene's external loads and the values
//! held at the sample's instant; the sensor sees only the external loads, as a real one
//! under a robot whose actuators sit on its base plate ([`super::solver::TipLoadSolver`]).
//!
//! ```toml
//! [actuation]
//! rate_hz = 100        # setpoints a second [default: 100, or the sensor's rate if lower]
//! lead_ms = 0.5        # each sent this long before its instant [default 0.5]
//! hold_for_samples = true  # but not before the samples of earlier instants [default true]
//!
//! [actuation.t_y]      # an actuator of the rod file, by name
//! keyframes = [{ t = 0, value = 0 }, { t = 1, value = 8 }]   # linear between, held outside
//! sines = [{ offset = 2, amplitude = 2, frequency_hz = 0.5, phase = 0 }]  # added
//! ```
//!
//! An actuator the table does not name is held at 0.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use std::net::SocketAddr;

use serde::Deserialize;

use super::sender::LoopbackSender;
use super::{Scene, SceneError};
use crate::rod::{ActuatorKind, MAX_ACTUATORS, Rod};

/// Setpoints a second unless `rate_hz` says (or the sensor's rate, if lower).
pub const DEFAULT_RATE_HZ: f64 = 100.0;
/// Each setpoint is sent this long before its instant unless `lead_ms` says, ms.
pub const DEFAULT_LEAD_MS: f64 = 0.5;

/// One keyframe of an actuator's program: its value at time `t`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValueKeyframe {
    /// Time, s (keyframes in increasing time).
    pub t: f64,
    /// The value: a tendon's tension (N), a chamber's value (the unit its `curvature` is per).
    pub value: f64,
}

/// One sine of an actuator's program: `offset + amplitude sin(2 pi frequency_hz t + phase)`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValueSine {
    /// Added to the sine. Default 0.
    #[serde(default)]
    pub offset: f64,
    /// Amplitude.
    pub amplitude: f64,
    /// Frequency, Hz (>= 0).
    pub frequency_hz: f64,
    /// Phase, rad. Default 0.
    #[serde(default)]
    pub phase: f64,
}

impl ValueSine {
    fn at(&self, t: f64) -> f64 {
        self.offset + self.amplitude * (std::f64::consts::TAU * self.frequency_hz * t + self.phase).sin()
    }

    /// Its lowest value over all time (a frequency 0 holds it at its value at t = 0).
    fn lowest(&self) -> f64 {
        if self.frequency_hz == 0.0 {
            self.at(0.0)
        } else {
            self.offset - self.amplitude.abs()
        }
    }
}

/// One actuator's program: its keyframes (linear between, held before the first and after
/// the last; none: 0) plus the sum of its sines.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValueProgram {
    /// In increasing time. Default none.
    #[serde(default)]
    pub keyframes: Vec<ValueKeyframe>,
    /// Added to the keyframes. Default none.
    #[serde(default)]
    pub sines: Vec<ValueSine>,
}

impl ValueProgram {
    /// The value at time `t`, s.
    pub fn at(&self, t: f64) -> f64 {
        let k = &self.keyframes;
        let held = match k.partition_point(|f| f.t <= t) {
            _ if k.is_empty() => 0.0,
            0 => k[0].value,
            i if i == k.len() => k[i - 1].value,
            i => {
                let (a, b) = (k[i - 1], k[i]);
                a.value + (b.value - a.value) * (t - a.t) / (b.t - a.t)
            }
        };
        held + self.sines.iter().map(|s| s.at(t)).sum::<f64>()
    }

    /// A bound under every value it takes: its lowest keyframe (0 without) plus each sine's
    /// lowest. Exact for keyframes alone or one sine alone; with both, or several sines, it
    /// may lie below what the sum reaches.
    pub fn lower_bound(&self) -> f64 {
        let keyframes = self.keyframes.iter().map(|k| k.value).fold(f64::INFINITY, f64::min);
        let keyframes = if keyframes.is_finite() { keyframes } else { 0.0 };
        keyframes + self.sines.iter().map(ValueSine::lowest).sum::<f64>()
    }

    /// Every number finite, keyframes in increasing time, frequencies 0 or more; `key`
    /// is the program's (`actuation.NAME`).
    fn validate(&self, key: &str) -> Result<(), SceneError> {
        for (i, k) in self.keyframes.iter().enumerate() {
            if !k.t.is_finite() || (i > 0 && k.t <= self.keyframes[i - 1].t) {
                return Err(invalid(
                    &format!("{key}.keyframes[{i}].t"),
                    k.t.to_string(),
                    "times must be finite and increasing (s)",
                ));
            }
            if !k.value.is_finite() {
                return Err(invalid(
                    &format!("{key}.keyframes[{i}].value"),
                    k.value.to_string(),
                    "must be finite",
                ));
            }
        }
        for (i, s) in self.sines.iter().enumerate() {
            for (name, v) in [("offset", s.offset), ("amplitude", s.amplitude), ("phase", s.phase)] {
                if !v.is_finite() {
                    return Err(invalid(
                        &format!("{key}.sines[{i}].{name}"),
                        v.to_string(),
                        "must be finite",
                    ));
                }
            }
            if !(s.frequency_hz.is_finite() && s.frequency_hz >= 0.0) {
                return Err(invalid(
                    &format!("{key}.sines[{i}].frequency_hz"),
                    s.frequency_hz.to_string(),
                    "must be 0 or more Hz",
                ));
            }
        }
        Ok(())
    }
}

/// The `[actuation]` table as written: its two keys and a program per actuator name.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub(super) struct ActuationTable {
    #[serde(default)]
    rate_hz: Option<f64>,
    #[serde(default)]
    lead_ms: Option<f64>,
    #[serde(default)]
    hold_for_samples: Option<toml::Value>,
    #[serde(flatten)]
    programs: BTreeMap<String, toml::Value>,
}

/// A scene's actuation, checked against its rod: a program per actuator in the rod file's
/// order, the setpoints' period and lead.
#[derive(Clone, Debug, PartialEq)]
pub struct Actuation {
    /// One per `[[actuator]]` of the rod, in file order (an unnamed one: held at 0).
    pub programs: Vec<ValueProgram>,
    /// Setpoints a second, Hz.
    pub rate_hz: f64,
    /// Each setpoint is sent this long before its instant, s.
    pub lead_s: f64,
    /// But not before the sensor's samples of earlier instants are out.
    pub hold_for_samples: bool,
}

impl Actuation {
    /// The table of a scene whose rod is `rod` and whose sensor samples every
    /// `sensor_period` s; the errors name the key.
    pub(super) fn from_table(table: ActuationTable, rod: &Rod, sensor_period: f64) -> Result<Self, SceneError> {
        let names: Vec<String> = (0..rod.actuators.len()).map(|i| rod.actuator_name(i)).collect();
        if names.is_empty() {
            return Err(invalid(
                "actuation",
                "(present)".into(),
                "the scene's rod file has no [[actuator]] tables to play a program on",
            ));
        }
        let mut programs = vec![ValueProgram::default(); names.len()];
        for (name, value) in table.programs {
            let key = format!("actuation.{name}");
            let Some(i) = names.iter().position(|n| *n == name) else {
                return Err(invalid(
                    &key,
                    "(a program)".into(),
                    &format!(
                        "unknown key: `rate_hz`, `lead_ms`, `hold_for_samples` or an actuator of the rod file ({})",
                        names.join(", ")
                    ),
                ));
            };
            let program: ValueProgram = value
                .try_into()
                .map_err(|e: toml::de::Error| SceneError::Syntax(format!("`{key}`: {}", e.message())))?;
            program.validate(&key)?;
            let lowest = program.lower_bound();
            if rod.actuators[i].kind == ActuatorKind::Tendon && lowest < 0.0 {
                return Err(invalid(
                    &key,
                    format!("a program reaching {lowest} N"),
                    "a tendon's tension is never negative (a tendon only pulls; slack is 0): its lowest \
                     keyframe plus each sine's offset minus its amplitude must be 0 or more",
                ));
            }
            programs[i] = program;
        }
        let rate_hz = match table.rate_hz {
            None => DEFAULT_RATE_HZ.min(1.0 / sensor_period),
            Some(hz) if hz.is_finite() && hz > 0.0 && hz <= 10_000.0 => hz,
            Some(hz) => return Err(invalid("actuation.rate_hz", hz.to_string(), "must be in (0, 10000] Hz")),
        };
        let lead_ms = table.lead_ms.unwrap_or(DEFAULT_LEAD_MS);
        if !(lead_ms.is_finite() && (0.0..=1000.0).contains(&lead_ms)) {
            return Err(invalid(
                "actuation.lead_ms",
                lead_ms.to_string(),
                "must be 0 to 1000 ms (each setpoint is sent this long before its instant)",
            ));
        }
        let hold_for_samples = match table.hold_for_samples {
            None => true,
            Some(toml::Value::Boolean(b)) => b,
            Some(v) => {
                return Err(invalid(
                    "actuation.hold_for_samples",
                    v.to_string(),
                    "must be true or false (whether a setpoint waits for the sensor's samples of earlier instants)",
                ));
            }
        };
        Ok(Self {
            programs,
            rate_hz,
            lead_s: lead_ms * 1e-3,
            hold_for_samples,
        })
    }

    /// The setpoints' period, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The index of the setpoint held at time `t` (s): the last at or before it.
    pub fn setpoint_at(&self, t: f64) -> u64 {
        // The epsilon puts a sample standing on a setpoint's instant under that setpoint.
        let k = (t * self.rate_hz + 1e-9).floor();
        if k.is_nan() || k < 0.0 { 0 } else { k as u64 }
    }

    /// The instant setpoint `k` applies from, s.
    pub fn instant(&self, k: u64) -> f64 {
        k as f64 / self.rate_hz
    }

    /// The values of setpoint `k` (one per actuator) into `out`; returns them.
    pub fn setpoint<'a>(&self, k: u64, out: &'a mut [f64; MAX_ACTUATORS]) -> &'a [f64] {
        let t = self.instant(k);
        for (v, p) in out.iter_mut().zip(&self.programs) {
            *v = p.at(t);
        }
        &out[..self.programs.len()]
    }

    /// The values held at time `t` (s): those of [`Actuation::setpoint_at`].
    pub fn held_at<'a>(&self, t: f64, out: &'a mut [f64; MAX_ACTUATORS]) -> &'a [f64] {
        self.setpoint(self.setpoint_at(t), out)
    }
}

/// The setpoints of a scene's actuation as they are sent, on the simulator's clock (s
/// since boot).
#[derive(Clone, Debug)]
pub struct ActuationSchedule {
    actuation: Actuation,
    next: u64,
    values: [f64; MAX_ACTUATORS],
}

impl ActuationSchedule {
    /// The schedule of a scene's actuation, from its first setpoint.
    pub fn new(actuation: Actuation) -> Self {
        Self {
            actuation,
            next: 0,
            values: [0.0; MAX_ACTUATORS],
        }
    }

    /// When the next setpoint is to be sent, s.
    pub fn next_due(&self) -> f64 {
        (self.actuation.instant(self.next) - self.actuation.lead_s).max(0.0)
    }

    /// The instant the next setpoint applies from, s.
    pub fn next_instant(&self) -> f64 {
        self.actuation.instant(self.next)
    }

    /// When the next setpoint goes out, s, the sensor's next sample being of instant
    /// `next_sample`: when due, or (held for the samples) once that sample is made if it is
    /// of an earlier instant ([`ActuationSchedule::poll`]).
    pub fn next_send(&self, next_sample: f64) -> f64 {
        if self.held_for(next_sample) {
            self.next_due().max(next_sample)
        } else {
            self.next_due()
        }
    }

    /// Calls `send(t, values)` for every setpoint due by `now`, oldest first, but (held for
    /// the samples) none before the sensor's samples of an earlier instant are out
    /// (`next_sample`: the instant of the sensor's next sample, s; those samples are the
    /// previous setpoint's, so they go first on a simulator that fell behind). Returns up to
    /// when the sensor's samples are to be made now: `now`, or just before the instant of
    /// the first setpoint held back.
    pub fn poll(&mut self, now: f64, next_sample: f64, mut send: impl FnMut(f64, &[f64])) -> f64 {
        while self.next_due() <= now {
            let t = self.next_instant();
            if self.held_for(next_sample) {
                return now.min(t - INSTANT_GUARD);
            }
            let k = self.next;
            self.next += 1;
            send(t, self.actuation.setpoint(k, &mut self.values));
        }
        now
    }

    /// Whether the next setpoint waits for the sensor's next sample, of instant
    /// `next_sample`: held for the samples, and that sample of an earlier instant.
    fn held_for(&self, next_sample: f64) -> bool {
        self.actuation.hold_for_samples && next_sample < self.next_instant() - INSTANT_GUARD
    }
}

/// The samples made before a setpoint is sent are those this long before its instant or
/// earlier, s (far under a sample period, far over the firmware's rounding).
const INSTANT_GUARD: f64 = 1e-7;

/// A scene's setpoints sent as UDP datagrams (`--actuation udp://`'s format) to one loopback
/// address, each when it is due on the simulator's clock: what the in-process simulator
/// ([`super::source::SimulatedSensor::with_actuation`]) and `firmware-sim --actuation-to`
/// run beside the sensor.
#[derive(Debug)]
pub struct ActuationPublisher {
    schedule: ActuationSchedule,
    sender: LoopbackSender,
}

impl ActuationPublisher {
    /// The publisher of `scene`'s `[actuation]` to `target` (a loopback address).
    pub fn new(scene: &Scene, target: SocketAddr) -> Result<Self, SceneError> {
        let Some(actuation) = &scene.actuation else {
            return Err(invalid(
                "actuation",
                "(absent)".into(),
                "a scene with an [actuation] table to stream its setpoints",
            ));
        };
        Ok(Self {
            schedule: ActuationSchedule::new(actuation.clone()),
            sender: LoopbackSender::bind(target, "actuation", "actuation socket")?,
        })
    }

    /// When the next setpoint goes out, s, the sensor's next sample being of instant
    /// `next_sample` ([`ActuationSchedule::next_send`]).
    pub fn next_send(&self, next_sample: f64) -> f64 {
        self.schedule.next_send(next_sample)
    }

    /// Sends every setpoint due by `now` (s on the simulator's clock), oldest first, none
    /// before the sensor's samples of an earlier instant (`next_sample`, the next one's
    /// instant) are out; returns up to when the sensor's samples are to be made now
    /// ([`ActuationSchedule::poll`]).
    pub fn publish_due(&mut self, now: f64, next_sample: f64) -> f64 {
        let Self { schedule, sender } = self;
        schedule.poll(now, next_sample, |t, values| {
            datagram(&mut sender.line, t, values);
            sender.send_line();
        })
    }

    /// The address the setpoints are sent from.
    pub fn local_addr(&self) -> Result<SocketAddr, SceneError> {
        self.sender.local_addr().map_err(|e| SceneError::Io {
            what: "actuation socket",
            path: self.sender.target().to_string(),
            message: e.to_string(),
        })
    }

    /// Setpoints sent and those the system refused.
    pub fn counts(&self) -> (u64, u64) {
        self.sender.counts()
    }
}

/// One setpoint as the daemon's UDP stream takes it, `{"t":..,"values":[..]}`, into `out`
/// (replaced; no allocation once it has the room: 32 values take under 1 kB).
pub fn datagram(out: &mut String, t: f64, values: &[f64]) {
    out.clear();
    let _ = write!(out, "{{\"t\":{t:?},\"values\":[");
    for (i, v) in values.iter().enumerate() {
        let _ = write!(out, "{}{v:?}", if i == 0 { "" } else { "," });
    }
    out.push_str("]}");
}

/// An `actuation.` key's value outside what it can be.
fn invalid(key: &str, value: String, expected: &str) -> SceneError {
    SceneError::Invalid {
        key: key.to_owned(),
        value,
        expected: expected.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> std::path::PathBuf {
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calib/scenes")
    }

    /// A scene on the tendon robot (tendons t_y, t_z, chamber tip_chamber) with `actuation`.
    fn scene(actuation: &str) -> Result<Scene, SceneError> {
        let text =
            format!("rod = \"../tendon-rod.toml\"\n[load]\nkind = \"constant\"\nforce = [0, 0, -0.2]\n{actuation}");
        Scene::from_toml_str(&text, &dir())
    }

    fn err(actuation: &str) -> String {
        scene(actuation).unwrap_err().to_string()
    }

    #[test]
    fn programs_evaluate_and_are_held_between_setpoints() {
        let s = scene(
            "[actuation]\nrate_hz = 10\n[actuation.t_y]\nkeyframes = [{ t = 0, value = 0 }, { t = 1, value = 4 }]\n\
             sines = [{ offset = 1, amplitude = 0.5, frequency_hz = 1, phase = 0 }]\n\
             [actuation.tip_chamber]\nsines = [{ amplitude = -2, frequency_hz = 0 , phase = 0.5 }]\n",
        )
        .unwrap();
        let a = s.actuation.as_ref().unwrap();
        assert_eq!(a.programs.len(), 3);
        assert_eq!((a.rate_hz, a.lead_s), (10.0, DEFAULT_LEAD_MS * 1e-3));
        let t_y = &a.programs[0];
        // Keyframes linear between, held outside; the sine added.
        assert!((t_y.at(0.25) - (1.0 + 1.0 + 0.5 * (std::f64::consts::TAU * 0.25).sin())).abs() < 1e-15);
        assert_eq!(t_y.at(-1.0), 1.0 + 0.5 * (-std::f64::consts::TAU).sin());
        assert!((t_y.at(3.0) - 5.0).abs() < 1e-12);
        // The unnamed tendon is held at 0; a frequency 0 holds its sine.
        assert_eq!(a.programs[1].at(0.7), 0.0);
        assert_eq!(a.programs[2].at(5.0), -2.0 * 0.5f64.sin());
        // Held: every sample between two setpoints has the earlier one's values.
        let mut v = [0.0; MAX_ACTUATORS];
        let at_setpoint = a.setpoint(3, &mut v).to_vec();
        assert_eq!(at_setpoint[0], t_y.at(0.3));
        for t in [0.3, 0.3125, 0.35, 0.399_999] {
            assert_eq!(a.held_at(t, &mut v), &at_setpoint[..], "{t}");
        }
        assert_ne!(a.held_at(0.4, &mut v), &at_setpoint[..]);
        // The sensor's 800 Hz samples (index x period) standing on a setpoint's instant are
        // under that setpoint: 80 samples a setpoint at 10 Hz.
        for index in 0..4000u64 {
            assert_eq!(a.setpoint_at(index as f64 * 0.00125), index / 80, "{index}");
        }
    }

    #[test]
    fn the_schedule_sends_each_setpoint_ahead_as_the_daemon_reads_it() {
        let s = scene(
            "[actuation]\nlead_ms = 2\n[actuation.t_z]\nkeyframes = [{ t = 0, value = 1 }, { t = 1, value = 2 }]\n",
        )
        .unwrap();
        let a = s.actuation.clone().unwrap();
        // The sensor's 800 Hz is faster than 100 Hz: the default rate is 100 Hz.
        assert_eq!(a.rate_hz, DEFAULT_RATE_HZ);
        let mut schedule = ActuationSchedule::new(a);
        let mut sent = Vec::new();
        assert_eq!(
            schedule.poll(0.0285, f64::INFINITY, |t, v| sent.push((t, v.to_vec()))),
            0.0285
        );
        // Instants 0, 10, 20, 30 ms, each due 2 ms before (the first at once).
        assert_eq!(sent.len(), 4);
        assert!((schedule.next_due() - 0.038).abs() < 1e-12);
        let actuators = crate::daemon::actuation::Actuators::of(&s.rod);
        let mut line = String::new();
        datagram(&mut line, sent[0].0, &sent[0].1);
        assert_eq!(line, r#"{"t":0.0,"values":[0.0,1.0,0.0]}"#);
        for (k, (t, values)) in sent.iter().enumerate() {
            assert!((t - k as f64 * 0.01).abs() < 1e-15);
            assert_eq!(values, &[0.0, 1.0 + t, 0.0]);
            datagram(&mut line, *t, values);
            let (got_t, got) = crate::daemon::actuation::parse_datagram(line.as_bytes(), &actuators).unwrap();
            assert_eq!((got_t, got), (*t, values.clone()), "{line}");
        }
        // Setpoint 4 (40 ms) is due at 38 ms, but a simulator behind (at 40.5 ms) with its
        // sample of 38.75 ms not made yet makes that first (up to just before 40 ms).
        let behind = schedule.poll(0.0405, 0.03875, |t, v| sent.push((t, v.to_vec())));
        assert!((behind - (0.04 - INSTANT_GUARD)).abs() < 1e-15, "{behind}");
        assert_eq!(sent.len(), 4);
        assert!((schedule.next_send(0.03875) - 0.03875).abs() < 1e-15);
        assert!((schedule.next_send(0.04) - 0.038).abs() < 1e-12);
        assert_eq!(schedule.poll(0.0405, 0.04, |t, v| sent.push((t, v.to_vec()))), 0.0405);
        assert_eq!(sent.len(), 5);
        // Not held for the samples: due is due, whatever the sensor's next sample.
        let free = scene(
            "[actuation]\nlead_ms = 50\nhold_for_samples = false\n[actuation.t_z]\nkeyframes = [{ t = 0, value = 1 }]\n",
        )
        .unwrap();
        let mut schedule = ActuationSchedule::new(free.actuation.unwrap());
        let mut ahead = Vec::new();
        // At 0.5 ms, the sensor's first sample (0) not out yet: instants 0 to 50 ms go.
        assert_eq!(schedule.poll(0.0005, 0.0, |t, _| ahead.push(t)), 0.0005);
        assert_eq!(ahead.len(), 6, "{ahead:?}");
        assert!((schedule.next_send(0.0) - 0.01).abs() < 1e-12);
        // A sensor slower than 100 Hz sets the default rate.
        let slow = Actuation::from_table(ActuationTable::default(), &s.rod, 1.0 / 40.0).unwrap();
        assert_eq!(slow.rate_hz, 40.0);
    }

    #[test]
    fn bad_programs_are_refused_naming_the_key() {
        for (actuation, key, also) in [
            (
                "[actuation]\nrat_hz = 100\n",
                "actuation.rat_hz",
                "t_y, t_z, tip_chamber",
            ),
            ("[actuation.t_x]\nsines = []\n", "actuation.t_x", "unknown key"),
            ("[actuation.t_y]\nsine = []\n", "actuation.t_y", "sine"),
            (
                "[actuation.t_y]\nsines = [{ offset = 1, amplitude = 2, frequency_hz = 1 }]\n",
                "actuation.t_y",
                "-1 N",
            ),
            (
                "[actuation.t_z]\nkeyframes = [{ t = 0, value = 1 }, { t = 1, value = -0.5 }]\n",
                "actuation.t_z",
                "never negative",
            ),
            (
                "[actuation.t_y]\nkeyframes = [{ t = 1, value = 1 }, { t = 1, value = 2 }]\n",
                "actuation.t_y.keyframes[1].t",
                "increasing",
            ),
            (
                "[actuation.t_y]\nkeyframes = [{ t = 0, value = nan }]\n",
                "actuation.t_y.keyframes[0].value",
                "finite",
            ),
            (
                "[actuation.t_y]\nsines = [{ amplitude = 1, frequency_hz = -1, offset = 2 }]\n",
                "actuation.t_y.sines[0].frequency_hz",
                "-1",
            ),
            (
                "[actuation.t_y]\nsines = [{ amplitude = 1, frequency_hz = 1, offset = 2, colour = 3 }]\n",
                "actuation.t_y",
                "colour",
            ),
            ("[actuation]\nrate_hz = 0\n", "actuation.rate_hz", "(0, 10000]"),
            ("[actuation]\nlead_ms = -1\n", "actuation.lead_ms", "-1"),
            (
                "[actuation]\nhold_for_samples = 1\n",
                "actuation.hold_for_samples",
                "true or false",
            ),
        ] {
            let e = err(actuation);
            assert!(e.contains(key) && e.contains(also), "{actuation:?}: {e}");
        }
        // A chamber's value may be negative (a vacuum); a tendon's never.
        scene("[actuation.tip_chamber]\nsines = [{ amplitude = 1, frequency_hz = 1 }]\n").unwrap();
        // A rod without actuators, and a moving rod, have no actuation to play.
        let e = Scene::from_toml_str(
            "rod = \"../example-rod.toml\"\n[load]\nkind = \"constant\"\n[actuation]\n",
            &dir(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`actuation`") && e.contains("[[actuator]]"), "{e}");
        let e = err("[dynamics]\ndamping = 1\n[actuation]\n");
        assert!(e.contains("`actuation`") && e.contains("moving"), "{e}");
        // Without the table the rod is passive, as before.
        assert!(scene("").unwrap().actuation.is_none());
    }

    /// The truth is the actuated rod: one tendon's pull with nothing at the tip curls it
    /// into the closed-form arc of curvature tau r / EI while the sensor reads zero.
    #[test]
    fn the_truth_is_the_actuated_rod_and_the_sensor_sees_only_the_external_load() {
        let text = "rod = \"../tendon-rod.toml\"\n[load]\nkind = \"constant\"\n\
                    [actuation.t_y]\nkeyframes = [{ t = 0, value = 10 }]\n";
        let scene = Scene::from_toml_str(text, &dir()).unwrap();
        let mut truth = super::super::TrueRod::new(&scene).unwrap();
        let g = scene.gravity_at(0.0);
        let w = truth.wrench_at(&scene, 0.0, scene.load.at(0.0), g).unwrap();
        assert_eq!(truth.actuation(), &[10.0, 0.0, 0.0]);
        assert!(w.force.length() < 1e-15 && w.moment.length() < 1e-12, "{w:?}");
        let k = 10.0 * 0.005 / 0.14;
        for (i, p) in truth.shape().positions.iter().enumerate() {
            let s = 0.2 * i as f64 / 32.0;
            let arc = glam::DVec3::new((k * s).sin(), 1.0 - (k * s).cos(), 0.0) / k;
            assert!((*p - arc).length() < 1e-9, "{p} vs {arc}");
        }
        // A tip force then loads the base through the actuated tip: m_b = p_tip x f.
        let pushed = Scene::from_toml_str(
            &text.replace("kind = \"constant\"\n", "kind = \"constant\"\nforce = [0, 0, -0.3]\n"),
            &dir(),
        )
        .unwrap();
        let mut truth = super::super::TrueRod::new(&pushed).unwrap();
        let w = truth.wrench_at(&pushed, 0.0, pushed.load.at(0.0), g).unwrap();
        let tip = truth.shape().tip();
        assert!(tip.y > 5e-3, "curled towards +y: {tip}");
        let expected = tip.cross(glam::DVec3::new(0.0, 0.0, -0.3));
        assert!((w.moment - expected).length() < 1e-10, "{w:?} vs {expected}");
    }
}
