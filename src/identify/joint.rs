//! Per-joint identification in the chain convention (docs/MODEL.md: chain, identification):
//! `k_d,i = diag(theta_i)^-1 F_i^T tau_i` (eq. 34's balance), or for a chain of
//! Cardan joints `k_j = (a_j . F_i^T tau_i) / theta_j` (the stage-by-stage balance of
//! `chain-cardan`, docs/MODEL.md "Cardan joints solved exactly"), exact for shapes of that scheme.

use glam::{DMat3, DVec3};

use super::{
    Component, IdentifyError, IdentifySettings, NotIdentifiable, ShapeSample, StiffnessEstimate, check_wrench_weight,
};
use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Largest entrywise `|F^T F - I|` accepted in a measured frame.
use crate::shape::{MEASURED_ROTATION_TOLERANCE as ORTHONORMALITY_TOLERANCE, orthonormality_error};

/// Largest relative deviation of a measured link length from `L/n`.
const LINK_LENGTH_TOLERANCE: f64 = 0.05;

/// The Euler angles `(theta_t, theta_n, theta_b)` of a joint rotation
/// `R = Rx(theta_t) Ry(theta_n) Rz(theta_b)` (paper eq. 23), `|theta_n| <= pi/2`.
pub fn joint_angles(r: &DMat3) -> DVec3 {
    // With R = joint_rotation(theta): R02 = sin n, R12 = -sin t cos n, R22 = cos t cos n,
    // R01 = -cos n sin b, R00 = cos n cos b (rows, columns 0-based).
    let (r00, r01, r02) = (r.x_axis.x, r.y_axis.x, r.z_axis.x);
    let (r12, r22) = (r.z_axis.y, r.z_axis.z);
    let t = (-r12).atan2(r22);
    let n = r02.atan2(r00.hypot(r01));
    let b = (-r01).atan2(r00);
    DVec3::new(t, n, b)
}

/// What one joint of a measured shape shows, in the joint's parent frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointGeometry {
    /// Joint angles minus the intrinsic ones, `theta_i - l theta_hat(s_i)`, rad.
    pub angles: DVec3,
    /// Local moment `F_i^T tau_i`, N·m.
    pub moment: DVec3,
    /// The local moment about each Cardan stage's axis, `(a_t . b, a_n . b, a_b . b)`
    /// with `b = F_i^T tau_i`, `a_t = e_x`, `a_n = Rx(theta_t) e_y`,
    /// `a_b = Rx(theta_t) Ry(theta_n) e_z` (the measured angles), N·m.
    pub cardan_moment: DVec3,
}

/// Which joint balance a per-joint identification inverts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum JointBalance {
    /// Eq. 34, `k_d theta = F^T tau` per component: exact for `chain` shapes.
    #[default]
    Eq34,
    /// The Cardan stack's `k_j theta_j = a_j . F^T tau`: exact for `chain-cardan` shapes.
    Cardan,
}

/// The Cardan stage axes of a joint with angles `theta` (parent frame).
pub fn cardan_axes(theta: DVec3) -> [DVec3; 3] {
    let (st, ct) = theta.x.sin_cos();
    let (sn, cn) = theta.y.sin_cos();
    [DVec3::X, DVec3::new(0.0, ct, st), DVec3::new(sn, -st * cn, ct * cn)]
}

/// The joints of one measured shape under its wrench, in the chain convention (see
/// the module doc): joint `i` at `p_i`, parent frame `F_i`, the moment with weight
/// when the rod has it. `rod` gives the length, weight and intrinsic strain.
pub fn joint_geometry(rod: &Rod, wrench: &BaseWrench, shape: &RodShape) -> Result<Vec<JointGeometry>, IdentifyError> {
    joint_geometry_of(0, rod, wrench, shape)
}

fn joint_geometry_of(
    sample: usize,
    rod: &Rod,
    wrench: &BaseWrench,
    shape: &RodShape,
) -> Result<Vec<JointGeometry>, IdentifyError> {
    check_shape(sample, rod, shape)?;
    let n = shape.segments();
    let l = rod.length / n as f64;
    let weight = rod.active_gravity().map(|q| q * l);
    let base = shape.positions[0];
    let (mut force, mut moment) = (wrench.force, wrench.moment);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let p = shape.positions[i] - base;
        let f_parent = shape.rotations[i];
        let tau = match weight {
            Some(_) => moment,
            None => wrench.moment - p.cross(wrench.force),
        };
        let relative = f_parent.transpose() * shape.rotations[i + 1];
        let measured = joint_angles(&relative);
        let angles = measured - rod.intrinsic_at(i as f64 * l) * l;
        let b = f_parent.transpose() * tau;
        let [a_t, a_n, a_b] = cardan_axes(measured);
        out.push(JointGeometry {
            angles,
            moment: b,
            cardan_moment: DVec3::new(a_t.dot(b), a_n.dot(b), a_b.dot(b)),
        });
        if let Some(w) = weight {
            // The chain's pass over link i: its weight at its centre (docs/MODEL.md, internal force and moment).
            let d = shape.positions[i + 1] - shape.positions[i];
            moment += (0.5 * d).cross(w) - d.cross(force);
            force -= w;
        }
    }
    Ok(out)
}

fn check_shape(sample: usize, rod: &Rod, shape: &RodShape) -> Result<(), IdentifyError> {
    let bad = |field: String, problem: String| IdentifyError::BadSample { sample, field, problem };
    if shape.positions.len() < 2 || shape.positions.len() != shape.rotations.len() {
        return Err(bad(
            "positions/rotations".into(),
            format!(
                "have {} and {} entries: a shape needs the same number (at least 2) of each",
                shape.positions.len(),
                shape.rotations.len()
            ),
        ));
    }
    let l = rod.length / shape.segments() as f64;
    for (i, p) in shape.positions.iter().enumerate() {
        if !p.is_finite() {
            return Err(bad(format!("positions[{i}]"), format!("is {p}: must be finite")));
        }
        if i > 0 {
            let d = (*p - shape.positions[i - 1]).length();
            if (d - l).abs() > LINK_LENGTH_TOLERANCE * l {
                return Err(bad(
                    format!("positions[{i}]"),
                    format!(
                        "is {d:.4e} m from the previous point: points must be evenly spaced at L/n = {l:.4e} m (length {} m, {} segments)",
                        rod.length,
                        shape.segments()
                    ),
                ));
            }
        }
    }
    for (i, r) in shape.rotations.iter().enumerate() {
        let err = orthonormality_error(r);
        if err.is_nan() || err > ORTHONORMALITY_TOLERANCE {
            return Err(bad(
                format!("rotations[{i}]"),
                format!("is not a rotation (|F^T F - I| = {err:.1e}, at most {ORTHONORMALITY_TOLERANCE:.0e})"),
            ));
        }
    }
    Ok(())
}

/// The stiffness of one joint, continuous values `k = k_d l` (N·m²), per component.
#[derive(Clone, Debug, PartialEq)]
pub struct JointEstimate {
    /// Joint index, 0-based (joint i starts link i).
    pub joint: usize,
    /// Arc length of the joint, `s_i = i L / n`, m.
    pub arc_length: f64,
    /// `[twist, bend_y, bend_z]`; the joint spring is `k_d = value / l`.
    pub stiffness: [StiffnessEstimate; 3],
}

/// Per-joint stiffness from one shape: `k_d,i = diag(theta_i)^-1 F_i^T tau_i`,
/// each component reported not identifiable where its strain `|theta|/l` is under
/// [`IdentifySettings::min_strain`]. No standard errors from one shape.
pub fn joints_from_shape(
    rod: &Rod,
    sample: &ShapeSample,
    settings: &IdentifySettings,
) -> Result<Vec<JointEstimate>, IdentifyError> {
    joints(rod, std::slice::from_ref(sample), settings)
}

/// Per-joint stiffness from many shapes with the same number of points: per joint and
/// component, the weighted least squares `k_d = sum w theta b / sum w theta^2` and its
/// standard error from the residuals (one row per sample: no within-sample correlation).
pub fn joints(
    rod: &Rod,
    samples: &[ShapeSample],
    settings: &IdentifySettings,
) -> Result<Vec<JointEstimate>, IdentifyError> {
    joints_with(rod, samples, settings, JointBalance::Eq34)
}

/// [`joints`] inverting the given joint balance: with [`JointBalance::Cardan`],
/// `k_j = (a_j . F_i^T tau_i) / theta_j` per stage (least squares over the samples).
pub fn joints_with(
    rod: &Rod,
    samples: &[ShapeSample],
    settings: &IdentifySettings,
    balance: JointBalance,
) -> Result<Vec<JointEstimate>, IdentifyError> {
    settings.validate()?;
    let geometry = all_geometry(rod, samples)?;
    let n = samples[0].shape.segments();
    let l = rod.length / n as f64;
    let weights: Vec<f64> = samples.iter().map(|s| s.weight).collect();
    let total_weight: f64 = weights.iter().sum();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let stiffness = Component::ALL.map(|c| {
            let c = c.index();
            let moment = |g: &JointGeometry| match balance {
                JointBalance::Eq34 => g.moment[c],
                JointBalance::Cardan => g.cardan_moment[c],
            };
            let (mut tt, mut tb) = (0.0, 0.0);
            for (g, w) in geometry.iter().zip(&weights) {
                tt += w * g[i].angles[c] * g[i].angles[c];
                tb += w * g[i].angles[c] * moment(&g[i]);
            }
            let rms_strain = (tt / total_weight).sqrt() / l;
            if rms_strain.is_nan() || rms_strain < settings.min_strain {
                return StiffnessEstimate::NotIdentifiable(NotIdentifiable::SmallStrain {
                    rms_strain,
                    min_strain: settings.min_strain,
                });
            }
            let kd = tb / tt;
            let std_error = (samples.len() > 1).then(|| {
                let sse: f64 = geometry
                    .iter()
                    .zip(&weights)
                    .map(|(g, w)| w * (moment(&g[i]) - kd * g[i].angles[c]).powi(2))
                    .sum();
                (sse / (samples.len() - 1) as f64 / tt).sqrt() * l
            });
            StiffnessEstimate::Identified {
                value: kd * l,
                std_error,
            }
        });
        out.push(JointEstimate {
            joint: i,
            arc_length: i as f64 * l,
            stiffness,
        });
    }
    Ok(out)
}

/// Validates the samples and computes every sample's joints.
pub(super) fn all_geometry(rod: &Rod, samples: &[ShapeSample]) -> Result<Vec<Vec<JointGeometry>>, IdentifyError> {
    let first = samples.first().ok_or_else(|| IdentifyError::NoSamples {
        what: "no sample has a full shape".into(),
    })?;
    let expected = first.shape.positions.len();
    samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            check_wrench_weight(i, &s.wrench, s.weight)?;
            if s.shape.positions.len() != expected {
                return Err(IdentifyError::ShapeSize {
                    sample: i,
                    expected,
                    got: s.shape.positions.len(),
                });
            }
            joint_geometry_of(i, rod, &s.wrench, &s.shape)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_angles_invert_the_joint_rotation() {
        for th in [
            DVec3::new(0.3, -1.1, 2.0),
            DVec3::new(1e-9, 0.0, -3e-9),
            DVec3::new(-2.5, 0.7, -0.2),
        ] {
            let r = DMat3::from_rotation_x(th.x) * DMat3::from_rotation_y(th.y) * DMat3::from_rotation_z(th.z);
            let got = joint_angles(&r);
            assert!((got - th).abs().max_element() < 1e-14, "{th} -> {got}");
        }
    }
}
