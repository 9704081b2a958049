//! What the viewer draws of one estimate: the shape, the tip frame, the wrench, the
//! true shape of a simulated stream, as one JSON message.

use std::fmt::Write as _;

use glam::{DMat3, DVec3};

use super::*;
use crate::actuator_view::ActuatorDrawing;

/// One frame for the page: an estimate and the counters of the overlay.
#[derive(Clone, Debug)]
pub struct ViewerUpdate {
    /// Sample sequence number.
    pub seq: u64,
    /// Host time of the sample, Unix s.
    pub host_time: f64,
    /// Base wrench `fx, fy, fz, mx, my, mz`, N and N·m.
    pub wrench: [f64; 6],
    /// Scheme name.
    pub scheme: &'static str,
    /// Segments.
    pub segments: usize,
    /// Compute time of this estimate, ns.
    pub compute_ns: u64,
    /// Largest compute time since the previous frame, ns.
    pub compute_max_ns: u64,
    /// Estimates published a second, over the time since the previous frame.
    pub rate_hz: f64,
    /// Deadline misses so far.
    pub misses: u64,
    /// This estimate missed its deadline.
    pub deadline_miss: bool,
    /// Estimated positions p_0..p_n, m, base frame.
    pub positions: Vec<DVec3>,
    /// Tip frame.
    pub tip_rotation: DMat3,
    /// For a simulated source, the true shape (empty when not known).
    pub true_positions: Vec<DVec3>,
    /// For a simulated source, the true tip.
    pub true_tip: Option<DVec3>,
    /// With `--uncertainty`: per point the position covariance, m², base frame (the page
    /// draws each point's 2-sigma ellipse); empty without.
    pub position_covariances: Vec<DMat3>,
    /// With `--uncertainty`: the tip's standard deviation, m.
    pub tip_sigma: Option<f64>,
    /// An actuated rod's actuators as drawn (`run --actuation`; else `None`).
    pub actuators: Option<Arc<ActuatorDrawing>>,
    /// The values the estimate was made with, one per actuator (empty: none drawn).
    pub actuation: Vec<f64>,
    /// Every actuator's points ([`ActuatorDrawing::points`]), one after the other.
    pub actuator_points: Vec<DVec3>,
    /// Where each actuator's points end in `actuator_points`.
    pub actuator_ends: Vec<usize>,
}

impl ViewerUpdate {
    pub(super) fn with_capacity(points: usize) -> Self {
        Self {
            seq: 0,
            host_time: 0.0,
            wrench: [0.0; 6],
            scheme: "",
            segments: 0,
            compute_ns: 0,
            compute_max_ns: 0,
            rate_hz: 0.0,
            misses: 0,
            deadline_miss: false,
            positions: Vec::with_capacity(points),
            tip_rotation: DMat3::IDENTITY,
            true_positions: Vec::with_capacity(MAX_TRUE_POINTS + 1),
            true_tip: None,
            position_covariances: Vec::with_capacity(points),
            tip_sigma: None,
            actuators: None,
            actuation: Vec::new(),
            actuator_points: Vec::new(),
            actuator_ends: Vec::new(),
        }
    }

    /// Draws `actuators` too, with the room for shapes of `points` points.
    pub(super) fn draw_actuators(&mut self, actuators: &Arc<ActuatorDrawing>, points: usize) {
        self.actuation.reserve_exact(actuators.actuators.len());
        self.actuator_ends.reserve_exact(actuators.actuators.len());
        self.actuator_points.reserve_exact(actuators.capacity(points));
        self.actuators = Some(Arc::clone(actuators));
    }

    /// The actuators of the estimate `e` (with its values and frames), when it has them.
    pub(super) fn set_actuators(&mut self, e: &ShapeRecord) {
        self.actuation.clear();
        self.actuator_points.clear();
        self.actuator_ends.clear();
        let Some(d) = self.actuators.as_deref() else {
            return;
        };
        if e.actuation.len() != d.actuators.len() {
            return;
        }
        self.actuation.extend_from_slice(&e.actuation);
        for k in 0..d.actuators.len() {
            d.points(k, &e.positions, &e.rotations, &mut self.actuator_points);
            self.actuator_ends.push(self.actuator_points.len());
        }
    }

    /// `,"actuators":[{"name", "kind", "value", "label", "points"}, ...]` when drawn.
    fn push_actuators(&self, out: &mut String) {
        let Some(d) = self.actuators.as_deref().filter(|_| !self.actuation.is_empty()) else {
            return;
        };
        out.push_str(",\"actuators\":[");
        let mut start = 0;
        let mut label = String::new();
        for (k, (a, end)) in d.actuators.iter().zip(&self.actuator_ends).enumerate() {
            if k > 0 {
                out.push(',');
            }
            out.push_str("{\"name\":");
            crate::output::push_string(out, &a.name);
            let kind = match a.kind {
                crate::rod::ActuatorKind::Tendon => "tendon",
                crate::rod::ActuatorKind::Chamber => "chamber",
            };
            let _ = write!(out, ",\"kind\":\"{kind}\",\"value\":");
            crate::output::push_number(out, self.actuation[k]);
            label.clear();
            d.label(k, self.actuation[k], &mut label);
            out.push_str(",\"label\":");
            crate::output::push_string(out, &label);
            out.push_str(",\"points\":");
            push_points(out, &self.actuator_points[start..*end]);
            out.push('}');
            start = *end;
        }
        out.push(']');
    }

    /// The frame as the page's JSON message (numbers parse back to the same f64).
    pub fn write_json(&self, out: &mut String) {
        out.clear();
        let _ = write!(
            out,
            "{{\"type\":\"frame\",\"seq\":{},\"host_time\":{:?},\"wrench\":[",
            self.seq, self.host_time
        );
        for (i, v) in self.wrench.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let _ = write!(out, "{v:?}");
        }
        let _ = write!(
            out,
            "],\"scheme\":\"{}\",\"segments\":{},\"compute_ns\":{},\"compute_max_ns\":{},\"rate_hz\":{:?},\"misses\":{},\"deadline_miss\":{},\"positions\":",
            self.scheme,
            self.segments,
            self.compute_ns,
            self.compute_max_ns,
            self.rate_hz,
            self.misses,
            self.deadline_miss
        );
        push_points(out, &self.positions);
        out.push_str(",\"tip\":{\"position\":");
        push_vec(out, self.positions.last().copied().unwrap_or(DVec3::ZERO));
        // Columns: the tip frame's x, y, z axes in base coordinates.
        out.push_str(",\"axes\":[");
        for (i, c) in [
            self.tip_rotation.x_axis,
            self.tip_rotation.y_axis,
            self.tip_rotation.z_axis,
        ]
        .into_iter()
        .enumerate()
        {
            if i > 0 {
                out.push(',');
            }
            push_vec(out, c);
        }
        out.push_str("]}");
        if !self.true_positions.is_empty() {
            out.push_str(",\"true_positions\":");
            push_points(out, &self.true_positions);
        }
        if let Some(t) = self.true_tip {
            out.push_str(",\"true_tip\":");
            push_vec(out, t);
        }
        if !self.position_covariances.is_empty() {
            // Row-major 9 numbers a point, as in the JSON lines.
            out.push_str(",\"covariances\":[");
            for (i, c) in self.position_covariances.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push('[');
                for (k, v) in crate::uncertainty::rows(c).iter().enumerate() {
                    if k > 0 {
                        out.push(',');
                    }
                    crate::output::push_number(out, *v);
                }
                out.push(']');
            }
            out.push_str("],\"tip_sigma\":");
            crate::output::push_number(out, self.tip_sigma.unwrap_or(f64::NAN));
        }
        self.push_actuators(out);
        out.push('}');
    }
}

use crate::output::push_vec;

pub(super) fn push_points(out: &mut String, points: &[DVec3]) {
    out.push('[');
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_vec(out, *p);
    }
    out.push(']');
}
