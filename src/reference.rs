//! A high-accuracy reference for the base-to-tip map, independent of the
//! estimator's schemes: the continuous rod (docs/MODEL.md, internal force and moment;
//! with stretch and shear the Cosserat rod, `p' = F v`) with state
//! (F, p, m) integrated by the adaptive Dormand-Prince 5(4) pair with tight
//! tolerances, F not re-orthonormalised, landing exactly on every output point
//! and every kink of a tapered profile. Offline use only (tests, `sweep`,
//! calibration): it allocates and its cost depends on the wrench.

use glam::{DMat3, DVec3};
use thiserror::Error;

use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::{BaseWrench, WrenchError};

/// Default relative and absolute tolerance per step (dimensionless state).
pub const DEFAULT_TOLERANCE: f64 = 1e-13;

/// At most this many accepted or rejected steps before giving up.
const MAX_STEPS: usize = 20_000_000;

/// Why the reference could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReferenceError {
    /// The wrench has a non-finite component.
    #[error(transparent)]
    Wrench(#[from] WrenchError),
    /// Zero output segments asked for.
    #[error("segments = 0: the reference needs at least one output segment")]
    ZeroSegments,
    /// The step size collapsed or the step budget ran out.
    #[error("reference integration did not reach the tip ({steps} steps, stopped at s/L = {at})")]
    Stalled {
        /// Steps taken.
        steps: usize,
        /// Where it stopped, as a fraction of the length.
        at: f64,
    },
}

/// What the reference integration did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReferenceStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
}

const N: usize = 15;
type State = [f64; N];

/// Dimensionless state: F (9, column-major), p / L (3), m / M0 (3), along u = s / L.
struct System<'a> {
    rod: &'a Rod,
    force: DVec3,
    q: DVec3,
    moment_scale: f64,
}

impl System<'_> {
    fn rate(&self, u: f64, y: &State) -> State {
        let l = self.rod.length;
        let s = u * l;
        let f = DMat3::from_cols_slice(&y[0..9]);
        let m = DVec3::from_slice(&y[12..15]) * self.moment_scale;
        let theta = self.rod.intrinsic_at(s) + (f.transpose() * m) / self.rod.stiffness_at(s);
        let th = theta * l;
        let df = DMat3::from_cols(
            th.z * f.y_axis - th.y * f.z_axis,
            th.x * f.z_axis - th.z * f.x_axis,
            th.y * f.x_axis - th.x * f.y_axis,
        );
        let n = self.force - self.q * s;
        // v = e_x + diag(EA, GA_y, GA_z)^-1 F^T n (zero compliance for an absent strain).
        let v = DVec3::X + self.rod.extension_compliance_at(s) * (f.transpose() * n);
        let dp = f * v;
        let dm = n.cross(dp) * (l / self.moment_scale);
        let mut out = [0.0; N];
        df.write_cols_to_slice(&mut out[0..9]);
        dp.write_to_slice(&mut out[9..12]);
        dm.write_to_slice(&mut out[12..15]);
        out
    }
}

fn axpy(y: &State, h: f64, terms: &[(f64, &State)]) -> State {
    let mut out = *y;
    for (c, k) in terms {
        for i in 0..N {
            out[i] += h * c * k[i];
        }
    }
    out
}

/// The shape at `segments + 1` evenly spaced arc lengths, to about `tolerance`
/// relative to the rod length (checked against exact solutions in `tests/`).
///
/// The rod's weight is taken under its file's acceleration; for a sample estimated
/// under another gravity vector pass [`Rod::under_gravity`].
pub fn reference_shape(
    rod: &Rod,
    wrench: &BaseWrench,
    segments: usize,
    tolerance: f64,
) -> Result<(RodShape, ReferenceStats), ReferenceError> {
    wrench.validate()?;
    if segments == 0 {
        return Err(ReferenceError::ZeroSegments);
    }
    let l = rod.length;
    let q = rod.active_gravity().unwrap_or(DVec3::ZERO);
    let moment_scale = (wrench.moment.length() + wrench.force.length() * l + q.length() * l * l).max(f64::MIN_POSITIVE);
    let sys = System {
        rod,
        force: wrench.force,
        q,
        moment_scale,
    };
    // Output points and profile kinks, in u.
    let mut stops: Vec<(f64, Option<usize>)> = (1..=segments).map(|i| (i as f64 / segments as f64, Some(i))).collect();
    stops.extend(rod.breakpoints().into_iter().map(|u| (u, None)));
    stops.sort_by(|a, b| a.0.total_cmp(&b.0));

    let mut shape = RodShape::new(segments, l);
    let mut y: State = [0.0; N];
    DMat3::IDENTITY.write_cols_to_slice(&mut y[0..9]);
    (wrench.moment / moment_scale).write_to_slice(&mut y[12..15]);
    let mut stats = ReferenceStats::default();
    let mut u = 0.0;
    let mut h = 1e-3;
    let mut k1 = sys.rate(u, &y);
    for (target, index) in stops {
        while u < target {
            if stats.accepted + stats.rejected > MAX_STEPS || h < 1e-15 {
                return Err(ReferenceError::Stalled {
                    steps: stats.accepted + stats.rejected,
                    at: u,
                });
            }
            let last = u + h >= target;
            let hh = if last { target - u } else { h };
            let (y_new, k7, err) = dopri_step(&sys, u, &y, &k1, hh, tolerance);
            if err <= 1.0 {
                stats.accepted += 1;
                u = if last { target } else { u + hh };
                y = y_new;
                k1 = k7;
            } else {
                stats.rejected += 1;
            }
            let factor = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            h = if last && err <= 1.0 {
                h.max(hh * factor)
            } else {
                hh * factor
            };
        }
        if let Some(i) = index {
            shape.positions[i] = DVec3::from_slice(&y[9..12]) * l;
            shape.rotations[i] = DMat3::from_cols_slice(&y[0..9]);
        }
    }
    Ok((shape, stats))
}

/// One Dormand-Prince 5(4) step (FSAL): the new state, its rate, and the error
/// norm relative to the tolerance (accept when <= 1).
fn dopri_step(sys: &System, u: f64, y: &State, k1: &State, h: f64, tol: f64) -> (State, State, f64) {
    let k2 = sys.rate(u + h / 5.0, &axpy(y, h, &[(1.0 / 5.0, k1)]));
    let k3 = sys.rate(u + 3.0 * h / 10.0, &axpy(y, h, &[(3.0 / 40.0, k1), (9.0 / 40.0, &k2)]));
    let k4 = sys.rate(
        u + 4.0 * h / 5.0,
        &axpy(y, h, &[(44.0 / 45.0, k1), (-56.0 / 15.0, &k2), (32.0 / 9.0, &k3)]),
    );
    let k5 = sys.rate(
        u + 8.0 * h / 9.0,
        &axpy(
            y,
            h,
            &[
                (19372.0 / 6561.0, k1),
                (-25360.0 / 2187.0, &k2),
                (64448.0 / 6561.0, &k3),
                (-212.0 / 729.0, &k4),
            ],
        ),
    );
    let k6 = sys.rate(
        u + h,
        &axpy(
            y,
            h,
            &[
                (9017.0 / 3168.0, k1),
                (-355.0 / 33.0, &k2),
                (46732.0 / 5247.0, &k3),
                (49.0 / 176.0, &k4),
                (-5103.0 / 18656.0, &k5),
            ],
        ),
    );
    let y_new = axpy(
        y,
        h,
        &[
            (35.0 / 384.0, k1),
            (500.0 / 1113.0, &k3),
            (125.0 / 192.0, &k4),
            (-2187.0 / 6784.0, &k5),
            (11.0 / 84.0, &k6),
        ],
    );
    let k7 = sys.rate(u + h, &y_new);
    // Difference of the 5th- and 4th-order weights.
    let e = [
        71.0 / 57600.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ];
    let mut sum = 0.0;
    for i in 0..N {
        let err = h * (e[0] * k1[i] + e[1] * k3[i] + e[2] * k4[i] + e[3] * k5[i] + e[4] * k6[i] + e[5] * k7[i]);
        let scale = tol * (1.0 + y[i].abs().max(y_new[i].abs()));
        sum += (err / scale).powi(2);
    }
    let norm = (sum / N as f64).sqrt();
    // A non-finite state is never accepted.
    let norm = if norm.is_finite() && y_new.iter().all(|v| v.is_finite()) {
        norm
    } else {
        f64::INFINITY
    };
    (y_new, k7, norm)
}
