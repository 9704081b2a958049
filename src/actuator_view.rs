//! What the live views (the browser viewer, `run --viewer`, and Foxglove, `run --foxglove`)
//! draw of an actuated rod's actuators, computed once here for both: each tendon's path at
//! its offset along the estimated shape, `p + R r` at every point to the tip (`R` the
//! point's frame, `r = (0, y, z)` the tendon's offset in the section), a chamber's span
//! `from`..`to` as the backbone's points in it, and each actuator's label, its name and
//! the value the sample was estimated with (a tendon's tension in N; a chamber's value in
//! the unit its gain is per, and the gain, its curvature per unit).

use std::fmt::Write as _;

use glam::{DMat3, DVec3};

use crate::rod::{ActuatorKind, Rod};

/// One actuator as the views draw it.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawnActuator {
    /// Its name (the rod file's, else `a<i>`).
    pub name: String,
    /// Tendon or chamber.
    pub kind: ActuatorKind,
    /// A tendon's offset in its section, `(0, y, z)` m (zero for a chamber).
    pub offset: DVec3,
    /// A chamber's gain: its intrinsic strain per unit of its value, `[twist, bend_y,
    /// bend_z]` 1/m per unit (zero for a tendon).
    pub curvature: DVec3,
    /// The arc lengths it acts over, m: a tendon the whole rod, a chamber `from`..`to`.
    pub span: (f64, f64),
}

/// A rod's actuators as the views draw them (one per `[[actuator]]`, file order).
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorDrawing {
    /// The rod's length, m.
    pub rod_length: f64,
    /// The actuators.
    pub actuators: Vec<DrawnActuator>,
}

impl ActuatorDrawing {
    /// The actuators of `rod`; `None` for a rod without any.
    pub fn of(rod: &Rod) -> Option<Self> {
        if rod.actuators.is_empty() {
            return None;
        }
        let actuators = rod
            .actuators
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let [y, z] = a.offset.unwrap_or([0.0; 2]);
                DrawnActuator {
                    name: rod.actuator_name(i),
                    kind: a.kind,
                    offset: DVec3::new(0.0, y, z),
                    curvature: DVec3::from_array(a.curvature.unwrap_or([0.0; 3])),
                    span: match a.kind {
                        ActuatorKind::Tendon => (0.0, rod.length),
                        ActuatorKind::Chamber => (a.from.unwrap_or(0.0), a.to.unwrap_or(rod.length)),
                    },
                }
            })
            .collect();
        Some(Self {
            rod_length: rod.length,
            actuators,
        })
    }

    /// The points drawn for actuator `k` of a shape's `positions` and `frames` (p_0..p_n,
    /// equally spaced in arc length), appended to `out` (no allocation when it has the
    /// room): a tendon's path `p_i + R_i r` from the base to the tip, a chamber's backbone
    /// points within its span. Nothing without a frame per point.
    pub fn points(&self, k: usize, positions: &[DVec3], frames: &[DMat3], out: &mut Vec<DVec3>) {
        let Some(a) = self.actuators.get(k) else {
            return;
        };
        if positions.len() < 2 || frames.len() != positions.len() {
            return;
        }
        let h = self.rod_length / (positions.len() - 1) as f64;
        // A point on the span's ends is in it (their arc lengths rounded to the grid's).
        let tolerance = 1e-9 * h;
        let within = |i: usize| {
            let s = i as f64 * h;
            s >= a.span.0 - tolerance && s <= a.span.1 + tolerance
        };
        for (i, (p, frame)) in positions.iter().zip(frames).enumerate() {
            match a.kind {
                ActuatorKind::Tendon => out.push(*p + *frame * a.offset),
                ActuatorKind::Chamber if within(i) => out.push(*p),
                ActuatorKind::Chamber => {}
            }
        }
    }

    /// Actuator `k`'s label under `value` into `out` (appended): `t_y 6.000 N` for a
    /// tendon, `tip_chamber 0.500 x [0, -0.5, 0] 1/m` for a chamber (its value, then its gain).
    pub fn label(&self, k: usize, value: f64, out: &mut String) {
        let Some(a) = self.actuators.get(k) else {
            return;
        };
        let _ = match a.kind {
            ActuatorKind::Tendon => write!(out, "{} {value:.3} N", a.name),
            ActuatorKind::Chamber => write!(
                out,
                "{} {value:.3} x [{}, {}, {}] 1/m",
                a.name, a.curvature.x, a.curvature.y, a.curvature.z
            ),
        };
    }

    /// The most points [`ActuatorDrawing::points`] gives for all the actuators of a shape of
    /// `points` points.
    pub fn capacity(&self, points: usize) -> usize {
        self.actuators.len() * points
    }
}
