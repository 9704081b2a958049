//! How far a predicted shape is from what was measured: tip, full shape, markers.
//! Used by the forward fits and by `rodshape calibrate check`.

use glam::{DMat3, DVec3};

use crate::shape::RodShape;

/// The rotation vector `log(R)` (axis times angle, rad), accurate for small angles.
pub(crate) fn rotation_vector(r: &DMat3) -> DVec3 {
    // sin(phi) u from the skew part, cos(phi) from the trace.
    let a = 0.5
        * DVec3::new(
            r.y_axis.z - r.z_axis.y,
            r.z_axis.x - r.x_axis.z,
            r.x_axis.y - r.y_axis.x,
        );
    let s = a.length();
    let c = 0.5 * (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0);
    let phi = s.atan2(c);
    if s < 1e-12 {
        if c > 0.0 {
            return a;
        }
        // Half a turn: the axis from the symmetric part, `R + I = 2 u u^T`.
        let m = *r + DMat3::IDENTITY;
        let col = [m.x_axis, m.y_axis, m.z_axis]
            .into_iter()
            .max_by(|p, q| p.length_squared().total_cmp(&q.length_squared()))
            .expect("three columns");
        return col.normalize() * phi;
    }
    a * (phi / s)
}

/// The angle of the rotation taking frame `a` to frame `b`, rad (in `[0, pi]`).
pub fn rotation_angle_between(a: &DMat3, b: &DMat3) -> f64 {
    rotation_vector(&(a.transpose() * *b)).length()
}

/// Positions of the shape at arc lengths `s` (m), by cubic Hermite interpolation
/// between its evenly spaced points with their tangents (error O(h^4)).
pub fn interpolate_positions(shape: &RodShape, length: f64, s: &[f64], out: &mut Vec<DVec3>) {
    out.clear();
    let n = shape.segments();
    let h = length / n as f64;
    for &si in s {
        let x = (si / h).clamp(0.0, n as f64);
        let j = (x.floor() as usize).min(n - 1);
        let t = x - j as f64;
        let (p0, p1) = (shape.positions[j], shape.positions[j + 1]);
        let (m0, m1) = (shape.rotations[j].x_axis * h, shape.rotations[j + 1].x_axis * h);
        let (t2, t3) = (t * t, t * t * t);
        out.push(
            p0 * (2.0 * t3 - 3.0 * t2 + 1.0) + m0 * (t3 - 2.0 * t2 + t) + p1 * (-2.0 * t3 + 3.0 * t2) + m1 * (t3 - t2),
        );
    }
}

/// What was measured in one sample, to compare with a predicted shape.
#[derive(Clone, Copy, Debug, Default)]
pub struct Measured<'a> {
    /// Full shape, evenly spaced points base to tip.
    pub shape: Option<&'a RodShape>,
    /// Tip position, m.
    pub tip_position: Option<DVec3>,
    /// Tip frame.
    pub tip_rotation: Option<DMat3>,
    /// Marker arc lengths (m) and positions (m).
    pub markers: Option<(&'a [f64], &'a [DVec3])>,
}

/// The residuals of one sample (predicted minus measured); `None` where nothing was measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleResidual {
    /// Tip position error, m.
    pub tip_position: Option<f64>,
    /// Tip orientation error, rad.
    pub tip_rotation: Option<f64>,
    /// RMS position error over the shape's points, m.
    pub shape_rms: Option<f64>,
    /// Largest position error over the shape's points, m.
    pub shape_max: Option<f64>,
    /// Largest frame error over the shape's points, rad.
    pub shape_rotation_max: Option<f64>,
    /// RMS marker position error, m.
    pub markers_rms: Option<f64>,
    /// Largest marker position error, m.
    pub markers_max: Option<f64>,
}

/// Compares a predicted shape (any number of segments; for frames of a measured
/// shape, a multiple of its segments) with what was measured. The tip of a
/// measured full shape counts as a measured tip when no tip pose is given.
pub fn sample_residual(predicted: &RodShape, length: f64, measured: &Measured) -> SampleResidual {
    let mut out = SampleResidual::default();
    let tip_position = measured.tip_position.or(measured.shape.map(|s| s.tip()));
    let tip_rotation = measured.tip_rotation.or(measured.shape.map(|s| s.tip_rotation()));
    out.tip_position = tip_position.map(|p| (predicted.tip() - p).length());
    out.tip_rotation = tip_rotation.map(|r| rotation_angle_between(&predicted.tip_rotation(), &r));
    let mut buf = Vec::new();
    if let Some(shape) = measured.shape {
        let n = shape.segments();
        let s: Vec<f64> = (0..=n).map(|i| length * i as f64 / n as f64).collect();
        interpolate_positions(predicted, length, &s, &mut buf);
        let errors: Vec<f64> = buf
            .iter()
            .zip(&shape.positions)
            .map(|(a, b)| (*a - *b).length())
            .collect();
        out.shape_rms = Some(rms(&errors));
        out.shape_max = Some(errors.iter().copied().fold(0.0, f64::max));
        let ratio = predicted.segments() / n;
        if ratio * n == predicted.segments() {
            out.shape_rotation_max = Some(
                shape
                    .rotations
                    .iter()
                    .enumerate()
                    .map(|(i, r)| rotation_angle_between(&predicted.rotations[i * ratio], r))
                    .fold(0.0, f64::max),
            );
        }
    }
    if let Some((s, positions)) = measured.markers {
        interpolate_positions(predicted, length, s, &mut buf);
        let errors: Vec<f64> = buf.iter().zip(positions).map(|(a, b)| (*a - *b).length()).collect();
        out.markers_rms = Some(rms(&errors));
        out.markers_max = Some(errors.iter().copied().fold(0.0, f64::max));
    }
    out
}

/// The summary of one residual over samples: RMS, largest, and the sample with the largest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualSummary {
    /// RMS over the samples that have it.
    pub rms: f64,
    /// Largest value.
    pub max: f64,
    /// Index of the sample with the largest value.
    pub worst_sample: usize,
    /// Samples that have it.
    pub count: usize,
}

/// Summarises one field of many sample residuals (`None` when no sample has it).
pub fn summarise(values: impl IntoIterator<Item = Option<f64>>) -> Option<ResidualSummary> {
    let mut sum = 0.0;
    let mut count = 0;
    let mut max = (0.0, 0);
    for (i, v) in values.into_iter().enumerate() {
        if let Some(v) = v {
            sum += v * v;
            count += 1;
            if v >= max.0 {
                max = (v, i);
            }
        }
    }
    (count > 0).then(|| ResidualSummary {
        rms: (sum / count as f64).sqrt(),
        max: max.0,
        worst_sample: max.1,
        count,
    })
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_vector_inverts_axis_angle() {
        for (axis, angle) in [
            (DVec3::new(1.0, 2.0, -0.5).normalize(), 0.7),
            (DVec3::Z, 1e-9),
            (DVec3::new(0.0, 1.0, 1.0).normalize(), 3.0),
            (DVec3::X, std::f64::consts::PI),
        ] {
            let r = DMat3::from_axis_angle(axis, angle);
            let v = rotation_vector(&r);
            assert!((v.length() - angle).abs() < 1e-12, "{angle}: {v}");
            assert!((v.normalize() - axis).length() < 1e-9 || angle < 1e-6, "{axis}: {v}");
        }
    }

    #[test]
    fn hermite_is_exact_on_a_straight_rod() {
        let shape = RodShape::new(4, 2.0);
        let mut out = Vec::new();
        interpolate_positions(&shape, 2.0, &[0.0, 0.3, 1.99, 2.0], &mut out);
        for (p, s) in out.iter().zip([0.0, 0.3, 1.99, 2.0]) {
            assert!((*p - DVec3::X * s).length() < 1e-15);
        }
    }
}
