//! The record of an estimate as the daemon hands it to every sink and as `replay`
//! rebuilds it: [`ShapeRecord`] (with its [`Uncertainty`]), its [`flags`], the
//! [`Clock`] that stamps it, and its JSON encoding (one object per estimate: stdout
//! lines, UDP datagrams, recorder lines), written into a reused buffer without serde.
//! The daemon fills it; the sinks (`publish`, `recording`, `viewer`, `foxglove`, `ros2`)
//! read it, and none of them needs the daemon for it.

use std::fmt::Write as _;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use glam::{DMat3, DVec3};

use crate::internal::InternalLoad;
use crate::scheme::Scheme;
use crate::sensor::{SensorStatus, WrenchSample};
use crate::wrench::BaseWrench;

/// Flags of a published estimate.
pub mod flags {
    /// Its compute time was over the budget.
    pub const DEADLINE_MISS: u32 = 1 << 0;
    /// `chain-exact` left a joint above its residual tolerance.
    pub const CORRECTOR_RESIDUAL: u32 = 1 << 1;
    /// The tip ended farther than the rod's length: the steps did not resolve the bending.
    pub const UNRESOLVED: u32 = 1 << 2;
    /// The surface strain somewhere along the rod exceeds the rod file's `[section] max_strain`.
    pub const STRAIN_LIMIT: u32 = 1 << 3;
    /// With `--uncertainty`: the tip's standard deviation (`tip_sigma`) exceeds
    /// `--max-tip-sigma`: the shape is not observable from this wrench (docs/limits.md).
    pub const UNOBSERVABLE: u32 = 1 << 4;
    /// The live base pose (`--base-pose`) was older than `--max-pose-age-ms`, or none had
    /// come yet: the gravity may not be the base's now.
    pub const STALE_GRAVITY: u32 = 1 << 5;
    /// The live base pose (`--base-pose`) turns fast enough that the acceleration its rotation
    /// gives the rod, which the estimate does not model, may move the shape by more than 1%
    /// of the rod's length (`rodshape::daemon::base_pose::rotating_base_limit`).
    pub const ROTATING_BASE: u32 = 1 << 6;
    /// With `--error-estimate`: the estimate's own tip error (`error_estimate`) is above the
    /// planned `--tip-error`: the sample is outside the loads the discretisation was planned for.
    pub const INACCURATE: u32 = 1 << 7;
    /// Sensor status: the sensor skipped samples.
    pub const APP_TOOK_TOO_LONG: u32 = 1 << 8;
    /// A rod with `[dynamics]`: the bound of the quasi-static shape's error from the rod's
    /// motion (`dynamic_error`) is above `--max-dynamic-error`: the rod moves too fast for
    /// its equilibrium to be its shape (`--dynamics` estimates the moving shape).
    pub const DYNAMIC: u32 = 1 << 13;
    /// Live actuation (`--actuation`): the newest actuators' values were older than
    /// `--max-actuation-age-ms`, or none had come yet (then every value is taken as 0): the
    /// shape may not be the actuated rod's now.
    pub const STALE_ACTUATION: u32 = 1 << 14;
    /// Sensor status: over range.
    pub const OVERRANGE: u32 = 1 << 9;
    /// Sensor status: invalid measurements (saturation, short, open circuit).
    pub const INVALID_MEASUREMENTS: u32 = 1 << 10;
    /// Sensor status: raw gauge values, not forces.
    pub const RAW_MEASUREMENTS: u32 = 1 << 11;
    /// Sensor status bits not known here.
    pub const OTHER_STATUS: u32 = 1 << 12;

    /// The flags a sensor's own status sets ([`super::status_flags`]); the others are the
    /// estimate's and the live inputs'.
    pub const SENSOR_STATUS: u32 =
        APP_TOOK_TOO_LONG | OVERRANGE | INVALID_MEASUREMENTS | RAW_MEASUREMENTS | OTHER_STATUS;
    /// Names, in output order.
    pub const NAMES: [(u32, &str); 15] = [
        (DEADLINE_MISS, "deadline_miss"),
        (CORRECTOR_RESIDUAL, "corrector_residual"),
        (UNRESOLVED, "unresolved"),
        (STRAIN_LIMIT, "strain_limit"),
        (UNOBSERVABLE, "unobservable"),
        (STALE_GRAVITY, "stale_gravity"),
        (ROTATING_BASE, "rotating_base"),
        (INACCURATE, "inaccurate"),
        (DYNAMIC, "dynamic"),
        (STALE_ACTUATION, "stale_actuation"),
        (APP_TOOK_TOO_LONG, "app_took_too_long"),
        (OVERRANGE, "overrange"),
        (INVALID_MEASUREMENTS, "invalid_measurements"),
        (RAW_MEASUREMENTS, "raw_measurements"),
        (OTHER_STATUS, "status_other"),
    ];
}

/// The flags a sensor status sets.
pub fn status_flags(status: SensorStatus) -> u32 {
    let mut f = 0;
    let known = [
        (SensorStatus::APP_TOOK_TOO_LONG, flags::APP_TOOK_TOO_LONG),
        (SensorStatus::OVERRANGE, flags::OVERRANGE),
        (SensorStatus::INVALID_MEASUREMENTS, flags::INVALID_MEASUREMENTS),
        (SensorStatus::RAW_MEASUREMENTS, flags::RAW_MEASUREMENTS),
    ];
    let mut rest = status.0;
    for (bit, flag) in known {
        if status.has(bit) {
            f |= flag;
            rest &= !bit;
        }
    }
    if rest != 0 {
        f |= flags::OTHER_STATUS;
    }
    f
}

/// The flags an estimate sets of itself, from its sensor status and the estimator's
/// diagnostics (`corrector_residual`, `unresolved`): the one place the daemon and
/// `rodshape replay` take them from. The strain limit, the uncertainty's and the base
/// pose's flags are added where those are computed.
pub fn estimate_flags(status: SensorStatus, diagnostics: &crate::estimator::Diagnostics) -> u32 {
    let mut bits = status_flags(status);
    if !diagnostics.corrector_converged() {
        bits |= flags::CORRECTOR_RESIDUAL;
    }
    if diagnostics.unresolved {
        bits |= flags::UNRESOLVED;
    }
    bits
}

/// One estimate on its way to the publishers. Preallocated in a pool and reused:
/// the estimator thread fills it without allocating.
#[derive(Clone, Debug)]
pub struct ShapeRecord {
    /// The sample it was computed from.
    pub sample: WrenchSample,
    /// Scheme used.
    pub scheme: Scheme,
    /// Segments used.
    pub segments: usize,
    /// Compute time, ns.
    pub compute_ns: u64,
    /// Positions p_0..p_n, m, base frame (capacity for the largest configuration).
    pub positions: Vec<DVec3>,
    /// Tip frame.
    pub tip_rotation: DMat3,
    /// [`flags`] bits.
    pub flags: u32,
    /// Frames F_0..F_n (columns: tangent and the principal axes, base frame), when a
    /// sink asked for them ([`crate::daemon::Sink::wants_frames`]); else empty.
    pub rotations: Vec<DMat3>,
    /// For a simulated source, the true tip.
    pub true_tip: Option<DVec3>,
    /// For a simulated source, the true shape, when a sink asked for it
    /// ([`crate::daemon::Sink::wants_true_shape`]); else empty.
    pub true_positions: Vec<DVec3>,
    /// Deadline misses in the run so far, this one included.
    pub misses: u64,
    /// The gravity it was estimated under (base frame, m/s²), when the run reads a live
    /// base pose (`--base-pose`); else `None` (not published).
    pub gravity: Option<DVec3>,
    /// The sender's time of the base orientation it was estimated under (`--base-pose`;
    /// `None` before the first).
    pub base_pose_t: Option<f64>,
    /// The actuators' values it was estimated with, one per `[[actuator]]` in file order,
    /// when the run reads live actuation (`--actuation`; zeros before the first values);
    /// else empty (not published). Room for [`crate::rod::MAX_ACTUATORS`].
    pub actuation: Vec<f64>,
    /// The internal loads at every point (`--internal`; else empty).
    pub internal: Vec<InternalLoad>,
    /// With `--internal` and live actuation: each actuator's force at every point, N, base
    /// frame (`actuation.len()` a point, zero for a chamber; [`crate::internal::ActuatedLoads`]);
    /// else empty.
    pub tendon_forces: Vec<DVec3>,
    /// The tendons named in `"tendons"` ([`crate::internal::tendon_names`]), when
    /// `tendon_forces` holds their forces; else `None`.
    pub tendon_names: Option<std::sync::Arc<[(usize, String)]>>,
    /// The points' velocities, m/s, base frame (`--dynamics`; else empty).
    pub velocities: Vec<DVec3>,
    /// How far the moving estimate moved the quasi-static shape, at most along the rod, m
    /// (`--dynamics`; else `None`).
    pub dynamic_correction: Option<f64>,
    /// The estimate's own tip error, m (`--error-estimate`; else `None`): the same scheme on a
    /// second grid ([`crate::estimator::ErrorEstimator`]); infinite when that pass overflowed.
    pub error_estimate: Option<f64>,
    /// A rod with `[dynamics]`: a bound of the quasi-static shape's error from the rod's
    /// motion, m, from the modal filter (`crate::dynamics::DYNAMIC_ERROR_MARGIN` times its
    /// largest correction); else `None`.
    pub dynamic_error: Option<f64>,
    /// With `--uncertainty`, the covariance of this estimate; else `None` (and the
    /// buffers below are empty).
    pub uncertainty: Option<Uncertainty>,
    /// With `--uncertainty`: per point p_0..p_n the position covariance, m², base frame.
    pub position_covariances: Vec<DMat3>,
}

/// What an estimate with `--uncertainty` carries besides the position covariances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Uncertainty {
    /// The method (`"linear"`, `"sigma-point"`).
    pub method: &'static str,
    /// Sources included: bit 0 the wrench's noise, bit 1 the stiffness's uncertainty, bit 2
    /// the actuation values' noise.
    pub sources: u8,
    /// The tip frame's rotation covariance, rad², tip axes.
    pub tip_rotation_covariance: DMat3,
    /// The square root of the largest eigenvalue of the tip's position covariance, m
    /// (infinite when a sigma pass overflowed).
    pub tip_sigma: f64,
}

impl Uncertainty {
    /// Bit of [`Uncertainty::sources`]: the wrench's noise.
    pub const WRENCH: u8 = 1;
    /// Bit of [`Uncertainty::sources`]: the stiffness's uncertainty.
    pub const STIFFNESS: u8 = 2;
    /// Bit of [`Uncertainty::sources`]: the actuation values' noise.
    pub const ACTUATION: u8 = 4;
    /// Each source's bit and name, in the output's order.
    pub const SOURCES: [(u8, &'static str); 3] = [
        (Self::WRENCH, "wrench"),
        (Self::STIFFNESS, "stiffness"),
        (Self::ACTUATION, "actuation"),
    ];

    /// The bits of the sources named (`"wrench"`, `"stiffness"`, `"actuation"`).
    pub fn source_bits(names: &[&str]) -> u8 {
        names.iter().fold(0, |b, n| {
            b | Self::SOURCES
                .iter()
                .find(|(_, name)| name == n)
                .map_or(0, |(bit, _)| *bit)
        })
    }
}

impl ShapeRecord {
    /// An empty record with room for `max_segments`.
    pub fn with_capacity(max_segments: usize) -> Self {
        Self {
            sample: WrenchSample::at(Instant::now(), BaseWrench::ZERO),
            scheme: Scheme::Rk4,
            segments: 0,
            compute_ns: 0,
            positions: Vec::with_capacity(max_segments + 1),
            tip_rotation: DMat3::IDENTITY,
            flags: 0,
            rotations: Vec::new(),
            true_tip: None,
            true_positions: Vec::new(),
            misses: 0,
            uncertainty: None,
            position_covariances: Vec::new(),
            gravity: None,
            base_pose_t: None,
            actuation: Vec::with_capacity(crate::rod::MAX_ACTUATORS),
            internal: Vec::new(),
            tendon_forces: Vec::new(),
            tendon_names: None,
            velocities: Vec::new(),
            dynamic_correction: None,
            error_estimate: None,
            dynamic_error: None,
        }
    }

    /// Copies `other` into `self` without allocating when `self` has the capacity
    /// (the true shape when `with_true_shape`, the frames when `with_frames`).
    pub fn copy_from(&mut self, other: &ShapeRecord, with_true_shape: bool, with_frames: bool) {
        self.sample = other.sample;
        self.scheme = other.scheme;
        self.segments = other.segments;
        self.compute_ns = other.compute_ns;
        self.positions.clear();
        self.positions.extend_from_slice(&other.positions);
        self.tip_rotation = other.tip_rotation;
        self.flags = other.flags;
        self.rotations.clear();
        if with_frames {
            self.rotations.extend_from_slice(&other.rotations);
        }
        self.true_tip = other.true_tip;
        self.true_positions.clear();
        if with_true_shape {
            self.true_positions.extend_from_slice(&other.true_positions);
        }
        self.misses = other.misses;
        self.uncertainty = other.uncertainty;
        self.position_covariances.clear();
        if other.uncertainty.is_some() {
            self.position_covariances.extend_from_slice(&other.position_covariances);
        }
        self.gravity = other.gravity;
        self.base_pose_t = other.base_pose_t;
        self.actuation.clear();
        self.actuation.extend_from_slice(&other.actuation);
        // Empty unless the run computes them, and then the pool's records have the room.
        self.internal.clear();
        self.internal.extend_from_slice(&other.internal);
        self.tendon_forces.clear();
        self.tendon_forces.extend_from_slice(&other.tendon_forces);
        // A count on the shared names (allocates nothing).
        self.tendon_names.clone_from(&other.tendon_names);
        self.velocities.clear();
        self.velocities.extend_from_slice(&other.velocities);
        self.dynamic_correction = other.dynamic_correction;
        self.error_estimate = other.error_estimate;
        self.dynamic_error = other.dynamic_error;
    }
}

impl ShapeRecord {
    /// Each tendon's force along the rod, when the record carries them (`--internal` with
    /// live actuation).
    pub fn tendons(&self) -> Option<TendonForces<'_>> {
        self.tendon_names.as_deref().map(|names| TendonForces {
            names,
            row: self.actuation.len(),
            forces: &self.tendon_forces,
        })
    }
}

/// Turns the host's monotonic sample times into Unix time, s.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: Instant,
    start_unix: f64,
}

impl Clock {
    /// Now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            start_unix: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap_or(Duration::ZERO)
                .as_secs_f64(),
        }
    }

    /// The monotonic instant of Unix time `unix`, s (the inverse of [`Clock::unix`]);
    /// `None` when the monotonic clock cannot represent it (before the machine booted).
    pub fn instant(&self, unix: f64) -> Option<Instant> {
        let d = unix - self.start_unix;
        if d >= 0.0 {
            self.start.checked_add(Duration::try_from_secs_f64(d).ok()?)
        } else {
            self.start.checked_sub(Duration::try_from_secs_f64(-d).ok()?)
        }
    }

    /// Unix time of `t`, s.
    pub fn unix(&self, t: Instant) -> f64 {
        if t >= self.start {
            self.start_unix + (t - self.start).as_secs_f64()
        } else {
            self.start_unix - (self.start - t).as_secs_f64()
        }
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}

/// One number as JSON: written so it parses back to the same f64; JSON has no NaN
/// or infinity, so a non-finite value is `null` (the project's one rule for them).
pub fn push_number(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v:?}");
    } else {
        out.push_str("null");
    }
}

/// The names of the bits set in `bits`, as JSON strings separated by commas.
fn push_names(out: &mut String, bits: u32, names: &[(u32, &str)]) {
    let mut first = true;
    for (bit, name) in names {
        if bits & bit != 0 {
            if !first {
                out.push(',');
            }
            first = false;
            let _ = write!(out, "\"{name}\"");
        }
    }
}

/// A 3 x 3 matrix as three rows `[[..],[..],[..]]` by [`push_number`].
pub fn push_matrix(out: &mut String, m: &DMat3) {
    let rows = m.transpose();
    out.push('[');
    for (i, r) in [rows.x_axis, rows.y_axis, rows.z_axis].into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_vec(out, r);
    }
    out.push(']');
}

/// `[x,y,z]` by [`push_number`].
pub fn push_vec(out: &mut String, v: DVec3) {
    out.push('[');
    push_number(out, v.x);
    out.push(',');
    push_number(out, v.y);
    out.push(',');
    push_number(out, v.z);
    out.push(']');
}

/// A wrench as six numbers; a non-finite value (possible only in a raw sample,
/// which the estimator then rejects) is written `null`, so the line stays JSON.
/// Vectors separated by commas (the brackets are the caller's).
fn push_vecs(out: &mut String, vs: &[DVec3]) {
    for (i, v) in vs.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_vec(out, *v);
    }
}

fn push_wrench(out: &mut String, w: &BaseWrench) {
    out.push('[');
    for (i, v) in w.to_array().iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_number(out, *v);
    }
    out.push(']');
}

fn push_sensor_time(out: &mut String, t: Option<u32>) {
    match t {
        Some(t) => {
            let _ = write!(out, "{t}");
        }
        None => out.push_str("null"),
    }
}

/// Writes the estimate as one JSON object (no newline) into `out`, replacing it:
/// `seq, host_time, sensor_time, wrench, scheme, segments, compute_ns, positions,
/// tip {position, rotation (rows)}, flags`, and `true_tip` for simulated sources.
/// Numbers are written so that they parse back to the same f64.
pub fn estimate_json(out: &mut String, e: &ShapeRecord, host_time_unix: f64) {
    out.clear();
    let _ = write!(out, "{{\"seq\":{},\"host_time\":", e.sample.sequence);
    push_number(out, host_time_unix);
    out.push_str(",\"sensor_time\":");
    push_sensor_time(out, e.sample.sensor_time_us);
    out.push_str(",\"wrench\":");
    push_wrench(out, &e.sample.wrench);
    let _ = write!(
        out,
        ",\"scheme\":\"{}\",\"segments\":{},\"compute_ns\":{},\"positions\":[",
        e.scheme, e.segments, e.compute_ns
    );
    push_vecs(out, &e.positions);
    out.push_str("],\"tip\":{\"position\":");
    push_vec(out, *e.positions.last().unwrap_or(&DVec3::ZERO));
    out.push_str(",\"rotation\":[");
    let rows = e.tip_rotation.transpose();
    for (i, r) in [rows.x_axis, rows.y_axis, rows.z_axis].into_iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_vec(out, r);
    }
    out.push(']');
    if let Some(u) = &e.uncertainty {
        out.push_str(",\"position_covariance\":");
        push_matrix(out, e.position_covariances.last().unwrap_or(&DMat3::ZERO));
        out.push_str(",\"rotation_covariance\":");
        push_matrix(out, &u.tip_rotation_covariance);
        out.push_str(",\"sigma\":");
        push_number(out, u.tip_sigma);
    }
    out.push_str("},\"flags\":[");
    push_names(out, e.flags, &flags::NAMES);
    out.push(']');
    if let Some(u) = &e.uncertainty {
        out.push_str(",\"position_covariances\":[");
        for (i, c) in e.position_covariances.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            out.push('[');
            for (k, v) in crate::uncertainty::rows(c).iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                push_number(out, *v);
            }
            out.push(']');
        }
        let _ = write!(out, "],\"uncertainty\":{{\"method\":\"{}\",\"sources\":[", u.method);
        let sources = Uncertainty::SOURCES.map(|(bit, name)| (bit.into(), name));
        push_names(out, u.sources.into(), &sources);
        out.push_str("]}");
    }
    if let Some(t) = e.true_tip {
        out.push_str(",\"true_tip\":");
        push_vec(out, t);
    }
    if let Some(g) = e.gravity {
        out.push_str(",\"gravity\":");
        push_vec(out, g);
        out.push_str(",\"base_pose_t\":");
        push_number(out, e.base_pose_t.unwrap_or(f64::NAN));
    }
    if !e.actuation.is_empty() {
        out.push_str(",\"actuation\":[");
        for (i, v) in e.actuation.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            push_number(out, *v);
        }
        out.push(']');
    }
    if !e.internal.is_empty() {
        out.push_str(",\"internal\":");
        push_internal(out, &e.internal, e.tendons());
    }
    for (key, value) in [("error_estimate", e.error_estimate), ("dynamic_error", e.dynamic_error)] {
        if let Some(x) = value {
            let _ = write!(out, ",\"{key}\":");
            push_number(out, x);
        }
    }
    if let Some(c) = e.dynamic_correction {
        out.push_str(",\"dynamic_correction\":");
        push_number(out, c);
        out.push_str(",\"velocities\":[");
        push_vecs(out, &e.velocities);
        out.push(']');
    }
    out.push('}');
}

/// Each tendon's force at every point of an actuated rod's internal loads (`--internal`
/// with actuation: [`crate::internal::ActuatedLoads`]), as [`push_internal`] writes them.
#[derive(Clone, Copy, Debug)]
pub struct TendonForces<'a> {
    /// The tendons: index among the actuators, name ([`crate::internal::tendon_names`]).
    pub names: &'a [(usize, String)],
    /// Actuators per point in `forces`.
    pub row: usize,
    /// Each actuator's force per point, N, base frame (`row` a point; zero for a chamber).
    pub forces: &'a [DVec3],
}

/// The internal loads as JSON, `[{"s", "force", "moment", "axial_strain",
/// "bending_strain", "surface_strain"}, ...]` (a strain null without a radius); on an
/// actuated rod each point also has `"backbone": {"force", "moment"}` (its share) and, with
/// `tendons`, `"tendons": {NAME: [x, y, z], ...}` (each tendon's force `tau t`): the one
/// form of `rodshape shape --internal` and the daemon's `--internal`.
pub fn push_internal(out: &mut String, loads: &[InternalLoad], tendons: Option<TendonForces<'_>>) {
    out.push('[');
    for (i, l) in loads.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str("{\"s\":");
        push_number(out, l.arc_length);
        out.push_str(",\"force\":");
        push_vec(out, l.force);
        out.push_str(",\"moment\":");
        push_vec(out, l.moment);
        out.push_str(",\"axial_strain\":");
        push_number(out, l.axial_strain);
        out.push_str(",\"bending_strain\":");
        push_number(out, l.bending_strain.unwrap_or(f64::NAN));
        out.push_str(",\"surface_strain\":");
        push_number(out, l.surface_strain.unwrap_or(f64::NAN));
        if let Some(b) = l.backbone {
            out.push_str(",\"backbone\":{\"force\":");
            push_vec(out, b.force);
            out.push_str(",\"moment\":");
            push_vec(out, b.moment);
            out.push('}');
        }
        if let Some(t) = tendons.filter(|t| t.row > 0 && t.forces.len() >= (i + 1) * t.row) {
            out.push_str(",\"tendons\":{");
            for (k, (index, name)) in t.names.iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                push_string(out, name);
                out.push(':');
                push_vec(out, t.forces[i * t.row + index]);
            }
            out.push('}');
        }
        out.push('}');
    }
    out.push(']');
}

/// A JSON string (`"` and `\` escaped, control characters as `\u00XX`).
pub fn push_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// A raw sample as a recorder line:
/// `{"type":"wrench", seq, host_time, read_time, sensor_time, wrench, status}`.
pub fn wrench_json(out: &mut String, s: &WrenchSample, clock: &Clock) {
    out.clear();
    let _ = write!(out, "{{\"type\":\"wrench\",\"seq\":{},\"host_time\":", s.sequence);
    push_number(out, clock.unix(s.host_time));
    out.push_str(",\"read_time\":");
    push_number(out, clock.unix(s.read_time));
    out.push_str(",\"sensor_time\":");
    push_sensor_time(out, s.sensor_time_us);
    out.push_str(",\"wrench\":");
    push_wrench(out, &s.wrench);
    let _ = write!(out, ",\"status\":{}}}", s.status.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_json_parses_back_exactly() {
        let clock = Clock::new();
        let mut e = ShapeRecord::with_capacity(4);
        e.sample.wrench = BaseWrench::from_array([0.1, -2.5e-7, 3.0, 1e300, 0.0, -0.0]);
        e.sample.sensor_time_us = Some(123456);
        e.sample.status = SensorStatus(SensorStatus::OVERRANGE);
        e.positions
            .extend([DVec3::ZERO, DVec3::new(0.3333333333333333, 1e-20, -4.0)]);
        e.tip_rotation = DMat3::from_rotation_z(0.3);
        e.flags = status_flags(e.sample.status) | flags::DEADLINE_MISS;
        e.segments = 1;
        let mut s = String::new();
        estimate_json(&mut s, &e, clock.unix(e.sample.host_time));
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["wrench"][1].as_f64().unwrap(), -2.5e-7);
        assert_eq!(v["wrench"][3].as_f64().unwrap(), 1e300);
        assert_eq!(v["positions"][1][0].as_f64().unwrap(), 0.3333333333333333);
        assert_eq!(v["tip"]["position"][2].as_f64().unwrap(), -4.0);
        assert_eq!(v["tip"]["rotation"][0][1].as_f64().unwrap(), e.tip_rotation.y_axis.x);
        assert_eq!(v["sensor_time"], 123456);
        assert_eq!(v["flags"], serde_json::json!(["deadline_miss", "overrange"]));
        assert!(v.get("true_tip").is_none());
        // A non-finite number anywhere is written null, never as a bare NaN.
        e.true_tip = Some(DVec3::new(f64::NAN, f64::INFINITY, 1.0));
        estimate_json(&mut s, &e, f64::NAN);
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["true_tip"], serde_json::json!([null, null, 1.0]));
        assert_eq!(v["host_time"], serde_json::Value::Null);
    }

    #[test]
    fn a_non_finite_raw_wrench_is_written_as_null() {
        let clock = Clock::new();
        let s = WrenchSample {
            sequence: 7,
            ..WrenchSample::at(
                Instant::now(),
                BaseWrench::from_array([f64::NAN, f64::INFINITY, 0.5, 0.0, 0.0, 0.0]),
            )
        };
        let mut line = String::new();
        wrench_json(&mut line, &s, &clock);
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["wrench"], serde_json::json!([null, null, 0.5, 0.0, 0.0, 0.0]));
        assert_eq!(v["sensor_time"], serde_json::Value::Null);
    }
}
