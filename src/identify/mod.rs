//! Stiffness identification: the inverse of the shape map (docs/MODEL.md, identification,
//! paper section 5.4).
//!
//! Shape and stiffness commute, `diag(k) theta = diag(theta) k`, so from an
//! equilibrium shape and its base wrench each joint of a chain gives
//! `k_d,i = diag(theta_i)^-1 F_i^T tau_i` (docs/MODEL.md, identification). Four ways in:
//!
//! | function | data | method | exact for |
//! |---|---|---|---|
//! | [`joints_from_shape`] | one full shape | the formula above, per joint | the `chain` scheme |
//! | [`joints`] | many full shapes | per-joint linear least squares | the `chain` scheme |
//! | [`profile_from_shapes`] | many full shapes | linear least squares of a [`ProfileModel`] | the `chain` scheme |
//! | [`profile_by_forward_fit`] | full shapes, tip poses or markers | Levenberg-Marquardt over the `rk4` forward map | the continuous rod |
//!
//! [`fit_stiffness`] chooses among them for the data and the model asked for, as
//! `rodshape calibrate stiffness` does ([`method`]), and [`StiffnessFit::rod`] builds
//! the rod file.
//!
//! Shapes made by the `chain` scheme under two 3-D wrenches give the stiffness back
//! to round-off (`examples/identify.rs` fits tip poses of the continuous rod):
//!
//! ```
//! use rodshape::identify::{Component, IdentifySettings, ProfileModel, ShapeSample, profile_from_shapes};
//! use rodshape::{BaseWrench, Estimator, Rod, Scheme};
//! let truth = Rod::uniform(1.0, [0.7, 1.0, 1.5])?;
//! let mut est = Estimator::new(&truth, Scheme::Chain, 16)?;
//! let mut samples = Vec::new();
//! for w in [[0.0, 2.0, 0.5, 0.1, 0.3, 0.0], [0.0, -0.5, 1.0, -0.4, 0.2, 0.6]] {
//!     let (wrench, mut shape) = (BaseWrench::from_array(w), est.new_shape());
//!     est.estimate(&wrench, &mut shape)?;
//!     samples.push(ShapeSample { wrench, shape, weight: 1.0 });
//! }
//! let prior = Rod::uniform(1.0, [1.0, 1.0, 1.0])?; // length (and weight) only
//! let fit = profile_from_shapes(&prior, &samples, ProfileModel::Uniform, &IdentifySettings::default())?;
//! for (c, k) in Component::ALL.into_iter().zip([0.7, 1.0, 1.5]) {
//!     let found = fit.component(c).parameters[0].value().expect("identified");
//!     assert!((found - k).abs() < 1e-9 * k, "{c:?}: {found} vs {k}");
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Chain convention.** The linear methods read a shape as the paper's chain: the
//! `n + 1` points are the joints `p_0 .. p_n` (link length `l = L/n`), joint `i`
//! (0-based) sits at `p_i` with parent frame `F_i`, its angles are the Euler angles
//! of `F_i^T F_(i+1) = Rx(theta_t) Ry(theta_n) Rz(theta_b)` (eq. 23) and its moment is
//! `tau_i = m_b - p_i x f_b` (with weight: each link's weight at its centre,
//! docs/MODEL.md, internal force and moment). The joint spring is `k_d = k(s_i) / l` with `s_i = i l`.
//! On shapes made by [`crate::Scheme::Chain`] this recovers the chain's stiffness
//! to round-off. On shapes of the continuous rod (`rk4`, [`reference`](mod@crate::reference), a
//! real rod) the same formula is only first order in `1/n` (a few percent at
//! n = 32, see `tests/it/identification.rs`): use it as a starting guess and
//! [`profile_by_forward_fit`] where accuracy matters.
//!
//! **Identifiability.** Nothing is divided by a strain that is too small: a
//! component whose strain stays under [`IdentifySettings::min_strain`] (an unexcited
//! component: straight shapes, bending in one plane, no twist; not the paper's W0 of
//! eq. 19, which is the narrower set of wrenches leaving the rod straight and
//! untwisted, `f_b` along `e_x` and `m_b = 0`), a parameter the
//! data do not inform (forward fits: doubling it would move the predictions by less
//! than the stated noise), or parameters the data cannot tell apart (condition
//! number above [`IdentifySettings::max_condition`]) come back as
//! [`StiffnessEstimate::NotIdentifiable`] with the reason, never as inf or NaN.
//!
//! **Noise.** Each sample carries a weight (relative inverse variance, default 1).
//! Standard errors are cluster-robust (sandwich) with one cluster per sample: the
//! rows of one sample share its wrench error, so they are not independent, and the
//! residuals rather than the stated noise give the scale. The linear methods
//! assume the shape exact and the wrench noisy (an error in the shape would bias
//! `k` low); the forward fits assume the wrench exact and the measured geometry
//! noisy, and stay consistent to first order when the wrench is noisy too.
//!
//! **Outliers.** Off by default. With [`IdentifySettings::outlier_threshold`] set to
//! `z`, a fit is made, each sample's RMS residual is compared with the median over
//! samples in units of the scaled median absolute deviation (`1.4826 MAD`), samples
//! above `z` are dropped once and the fit is repeated; [`ProfileFit::rejected`]
//! lists them. One pass only: it removes gross errors (a marker swap, a bumped
//! rod), not a systematic model error.
//!
//! The module is pure: no I/O; long fits report progress through a callback.

mod actuation;
mod forward;
mod joint;
mod linear;
pub mod method;
mod residuals;

use thiserror::Error;

use crate::rod::{Profile, Rod};
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

pub use actuation::{ActuationFit, ActuatorGainFit, fit_actuation};
pub use forward::{Observations, Progress, profile_by_forward_fit, rough_stiffness};
pub use joint::{
    JointBalance, JointEstimate, JointGeometry, cardan_axes, joint_angles, joint_geometry, joints, joints_from_shape,
    joints_with,
};
pub use linear::profile_from_shapes;
pub use method::{FitResult, IdentifiedRod, StiffnessFit, StiffnessModel, StiffnessRequest, fit_stiffness};
pub use residuals::{
    Measured, ResidualSummary, SampleResidual, interpolate_positions, rotation_angle_between, sample_residual,
    summarise,
};

/// Why an identification could not be run.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum IdentifyError {
    /// No samples were given (or none is left after rejecting outliers).
    #[error("no samples: {what}")]
    NoSamples {
        /// What was missing.
        what: String,
    },
    /// A sample's shape does not have the expected number of points.
    #[error("sample {sample}: the shape has {got} points, expected {expected}")]
    ShapeSize {
        /// Index of the sample.
        sample: usize,
        /// Points expected (the first sample's count, or the markers' count).
        expected: usize,
        /// Points found.
        got: usize,
    },
    /// A value in a sample is unusable.
    #[error("sample {sample}: {field} {problem}")]
    BadSample {
        /// Index of the sample.
        sample: usize,
        /// Which field (`wrench`, `weight`, `rotations[3]`, ...).
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A setting is outside what it can be.
    #[error("identification setting `{key}` = {value}: {expected}")]
    BadSetting {
        /// The setting.
        key: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// The stiffness profile model cannot be used.
    #[error("profile model: {0}")]
    BadModel(String),
    /// Marker arc lengths outside the rod or not increasing.
    #[error("marker arc lengths {arc_lengths:?}: {problem}")]
    BadMarkers {
        /// The arc lengths given, m.
        arc_lengths: Vec<f64>,
        /// What is wrong.
        problem: String,
    },
    /// The forward map failed for some parameter values (absurd stiffness).
    #[error("forward map failed during the fit: {0}")]
    ForwardMap(String),
    /// A rod cannot be built from the identified values.
    #[error("cannot build a rod: {component} is not identified from these samples and there is no prior value to keep")]
    NotIdentified {
        /// The component (`twist`, `bend_y`, `bend_z`).
        component: &'static str,
    },
    /// A combination of model, scheme and data the identification does not offer.
    #[error("{0}")]
    Unsupported(String),
}

/// One of the three stiffness components.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Component {
    /// Twist stiffness GJ about the local x-axis.
    Twist,
    /// Bending stiffness EI_y about the local y-axis.
    BendY,
    /// Bending stiffness EI_z about the local z-axis.
    BendZ,
}

impl Component {
    /// The three, in the order of `[k_t, k_n, k_b]`.
    pub const ALL: [Component; 3] = [Component::Twist, Component::BendY, Component::BendZ];

    /// The key used in rod files (`twist`, `bend_y`, `bend_z`).
    pub const fn name(self) -> &'static str {
        match self {
            Component::Twist => "twist",
            Component::BendY => "bend_y",
            Component::BendZ => "bend_z",
        }
    }

    /// Index in `[k_t, k_n, k_b]`.
    pub const fn index(self) -> usize {
        match self {
            Component::Twist => 0,
            Component::BendY => 1,
            Component::BendZ => 2,
        }
    }
}

/// Why a stiffness value cannot be told from the data.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum NotIdentifiable {
    /// The strain of this component stays below the threshold: dividing by it
    /// would divide by ~0 (straight shape, bending in another plane).
    SmallStrain {
        /// RMS strain seen by this parameter, rad/m.
        rms_strain: f64,
        /// The threshold, rad/m ([`IdentifySettings::min_strain`]).
        min_strain: f64,
    },
    /// The parameter moves the predicted measurements by less than their noise:
    /// doubling it changes the fit by less than one standard deviation.
    Uninformative {
        /// `sqrt` of the Fisher information of `ln k` (units of the stated noise); under 1.
        information: f64,
    },
    /// The parameters of this component cannot be told apart (they act alike on
    /// every sample): the column-scaled condition number is too large.
    IllConditioned {
        /// The condition number found.
        condition_number: f64,
        /// The threshold ([`IdentifySettings::max_condition`]).
        max_condition: f64,
    },
    /// The data carry no orientation (marker or tip positions only): twist is not
    /// identified (it is held at the prior value).
    NoOrientation,
    /// An actuator gain: the actuator's value is 0 in every sample, so nothing shows its gain.
    NotActuated,
    /// An actuator gain moves the predicted measurements by less than their noise:
    /// changing it by its scale changes the fit by less than one standard deviation.
    InsensitiveGain {
        /// The norm of the Jacobian column in units of the gain's scale; under 1.
        information: f64,
        /// The scale, m (a tendon's offset) or rad/m per unit (a chamber's curvature).
        scale: f64,
    },
}

impl std::fmt::Display for NotIdentifiable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NotIdentifiable::SmallStrain { rms_strain, min_strain } => write!(
                f,
                "not identifiable from these samples: RMS strain {rms_strain:.2e} rad/m below {min_strain:.1e} rad/m (no sample bends or twists the rod this way)"
            ),
            NotIdentifiable::Uninformative { information } => write!(
                f,
                "not identifiable from these samples: doubling it moves the predictions by {information:.2e} noise standard deviations"
            ),
            NotIdentifiable::IllConditioned {
                condition_number,
                max_condition,
            } => write!(
                f,
                "not identifiable from these samples: condition number {condition_number:.2e} above {max_condition:.1e} (parameters act alike)"
            ),
            NotIdentifiable::NotActuated => write!(
                f,
                "not identifiable from these samples: the actuator's value is 0 in every sample (it was never actuated; held at the prior value)"
            ),
            NotIdentifiable::InsensitiveGain { information, scale } => write!(
                f,
                "not identifiable from these samples: changing it by {scale:.2e} moves the predictions by {information:.2e} noise standard deviations (held at the prior value)"
            ),
            NotIdentifiable::NoOrientation => {
                write!(
                    f,
                    "not identified: positions carry no orientation, twist needs one (held at the prior value)"
                )
            }
        }
    }
}

/// An identified value or the reason it is not identifiable.
#[derive(Clone, Debug, PartialEq)]
pub enum StiffnessEstimate {
    /// Identified, N·m².
    Identified {
        /// The value, N·m².
        value: f64,
        /// Its standard error, N·m²; `None` when one observation cannot give one.
        std_error: Option<f64>,
    },
    /// Not identifiable, and why.
    NotIdentifiable(NotIdentifiable),
}

impl StiffnessEstimate {
    /// The value, if identified.
    pub fn value(&self) -> Option<f64> {
        match self {
            StiffnessEstimate::Identified { value, .. } => Some(*value),
            StiffnessEstimate::NotIdentifiable(_) => None,
        }
    }

    /// The standard error, if identified and known.
    pub fn std_error(&self) -> Option<f64> {
        match self {
            StiffnessEstimate::Identified { std_error, .. } => *std_error,
            StiffnessEstimate::NotIdentifiable(_) => None,
        }
    }
}

/// Settings of the identification. Every field has a default ([`Default`]).
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifySettings {
    /// Smallest RMS strain (rad/m, continuous units: joint angle / link length) under
    /// which a component counts as not excited. Default `1e-6`: well above round-off,
    /// below any strain a real calibration uses. Raise it to the strain noise of
    /// measured shapes (about position noise / l^2).
    pub min_strain: f64,
    /// Largest column-scaled condition number of a fit's design (or Jacobian) for its
    /// parameters to count as identified. Default `1e8`.
    pub max_condition: f64,
    /// Standard deviation of a measured position (tip, marker, shape point), m.
    /// Forward fits divide position residuals by it; it sets what "informative" means.
    /// Default `1e-4`.
    pub position_sigma: f64,
    /// Standard deviation of a measured orientation, rad. Default `1e-3`.
    pub rotation_sigma: f64,
    /// Steps of the `rk4` forward map in forward fits (at least this many; full shapes
    /// use a multiple of their segment count). Default 32.
    pub segments: usize,
    /// Most forward-map evaluations (of all samples) a Levenberg-Marquardt fit may use
    /// before it stops. Default 400.
    pub max_evaluations: usize,
    /// Outlier rejection: drop samples whose RMS residual is more than this many scaled
    /// MADs above the median, then fit again (once). Default `None` (off).
    pub outlier_threshold: Option<f64>,
    /// Forward fits: also fit a uniform axial stiffness `stretch` = EA (N) (Cosserat rod,
    /// docs/MODEL.md). It needs samples with an axial force that moves the measured
    /// points by more than their noise; else it is reported not identifiable. Default false.
    pub fit_stretch: bool,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self {
            min_strain: 1e-6,
            max_condition: 1e8,
            position_sigma: 1e-4,
            rotation_sigma: 1e-3,
            segments: 32,
            max_evaluations: 400,
            outlier_threshold: None,
            fit_stretch: false,
        }
    }
}

impl IdentifySettings {
    /// Rejects settings that cannot be meant (non-positive noise, zero segments, ...).
    pub fn validate(&self) -> Result<(), IdentifyError> {
        let bad = |key, value: f64, expected| IdentifyError::BadSetting {
            key,
            value: value.to_string(),
            expected,
        };
        if !(self.min_strain.is_finite() && self.min_strain > 0.0) {
            return Err(bad(
                "min_strain",
                self.min_strain,
                "must be a finite strain in rad/m > 0",
            ));
        }
        if !(self.max_condition.is_finite() && self.max_condition > 1.0) {
            return Err(bad("max_condition", self.max_condition, "must be finite and > 1"));
        }
        if !(self.position_sigma.is_finite() && self.position_sigma > 0.0) {
            return Err(bad(
                "position_sigma",
                self.position_sigma,
                "must be a finite length in m > 0",
            ));
        }
        if !(self.rotation_sigma.is_finite() && self.rotation_sigma > 0.0) {
            return Err(bad(
                "rotation_sigma",
                self.rotation_sigma,
                "must be a finite angle in rad > 0",
            ));
        }
        if self.segments == 0 {
            return Err(bad("segments", 0.0, "must be 1 or more"));
        }
        if self.max_evaluations == 0 {
            return Err(bad("max_evaluations", 0.0, "must be 1 or more"));
        }
        if let Some(z) = self.outlier_threshold
            && !(z.is_finite() && z > 0.0)
        {
            return Err(bad("outlier_threshold", z, "must be a finite number of MADs > 0"));
        }
        Ok(())
    }
}

/// One equilibrium: the base wrench and the full shape measured with it.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeSample {
    /// Base wrench (base frame, moment about p0).
    pub wrench: BaseWrench,
    /// The shape: `n + 1` evenly spaced points base to tip with their frames.
    pub shape: RodShape,
    /// Relative weight (inverse variance), > 0; 1 for equal weights.
    pub weight: f64,
}

/// One equilibrium seen by a tracker at the tip: wrench and tip pose.
#[derive(Clone, Debug, PartialEq)]
pub struct TipSample {
    /// Base wrench (base frame, moment about p0).
    pub wrench: BaseWrench,
    /// Tip position, m, base frame.
    pub position: glam::DVec3,
    /// Tip frame (columns: local axes in base coordinates), if the tracker gives it.
    pub rotation: Option<glam::DMat3>,
    /// Relative weight (inverse variance), > 0.
    pub weight: f64,
}

/// One equilibrium seen by motion-capture markers on the centreline.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerSample {
    /// Base wrench (base frame, moment about p0).
    pub wrench: BaseWrench,
    /// Marker positions, m, base frame, in the order of the marker arc lengths.
    pub positions: Vec<glam::DVec3>,
    /// Relative weight (inverse variance), > 0.
    pub weight: f64,
}

/// The shape of a stiffness profile to fit: each of the three components gets
/// the same model and its own parameters (continuous stiffness at stations, N·m²).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileModel {
    /// One value per component.
    Uniform,
    /// Linear from base to tip: values at the base and at the tip.
    Taper,
    /// Piecewise linear: values at this many evenly spaced stations base..tip (>= 2),
    /// as [`Profile::Stations`].
    Stations(usize),
}

impl ProfileModel {
    /// Parameters per component.
    pub fn parameter_count(self) -> usize {
        match self {
            ProfileModel::Uniform => 1,
            ProfileModel::Taper => 2,
            ProfileModel::Stations(m) => m,
        }
    }

    /// Checks the model (at least two stations).
    pub fn validate(self) -> Result<(), IdentifyError> {
        match self {
            ProfileModel::Stations(m) if m < 2 => Err(IdentifyError::BadModel(format!(
                "{m} stations: a piecewise-linear profile needs at least 2 (use the uniform model for one value)"
            ))),
            _ => Ok(()),
        }
    }

    /// Normalised arc length `u = s/L` of parameter `j` (0 for the uniform model).
    pub fn station(self, j: usize) -> f64 {
        match self {
            ProfileModel::Uniform => 0.0,
            _ => j as f64 / (self.parameter_count() - 1) as f64,
        }
    }

    /// The basis functions at `u = s/L`: stiffness `k(u) = sum_j p_j phi_j(u)`
    /// (hat functions of [`Profile::Stations`]' linear interpolation).
    pub fn basis(self, u: f64, out: &mut [f64]) {
        out.fill(0.0);
        let m = self.parameter_count();
        if m == 1 {
            out[0] = 1.0;
            return;
        }
        let x = u.clamp(0.0, 1.0) * (m - 1) as f64;
        let i = (x.floor() as usize).min(m - 2);
        let t = x - i as f64;
        out[i] = 1.0 - t;
        out[i + 1] = t;
    }

    /// The rod-file profile with these parameter values.
    pub fn profile(self, values: &[f64]) -> Profile {
        match self {
            ProfileModel::Uniform => Profile::Uniform(values[0]),
            _ => Profile::Stations(values.to_vec()),
        }
    }

    /// Parameter values of this model that reproduce (or, for a finer profile,
    /// sample) the given profile.
    pub fn sample(self, profile: &Profile) -> Vec<f64> {
        (0..self.parameter_count())
            .map(|j| match self {
                ProfileModel::Uniform => {
                    // Mean over the rod, sampled finely.
                    (0..=64).map(|i| profile.at(i as f64 / 64.0)).sum::<f64>() / 65.0
                }
                _ => profile.at(self.station(j)),
            })
            .collect()
    }
}

impl std::fmt::Display for ProfileModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ProfileModel::Uniform => f.write_str("uniform"),
            ProfileModel::Taper => f.write_str("taper"),
            ProfileModel::Stations(m) => write!(f, "stations({m})"),
        }
    }
}

/// The fit of one component's profile.
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentFit {
    /// Which component.
    pub component: Component,
    /// One estimate per model parameter (stations base..tip), N·m².
    pub parameters: Vec<StiffnessEstimate>,
    /// Column-scaled condition number of this component's identified parameters
    /// (1 for a single parameter; `None` when none is identified).
    pub condition_number: Option<f64>,
}

impl ComponentFit {
    /// The profile, if every parameter is identified.
    pub fn profile(&self, model: ProfileModel) -> Option<Profile> {
        let values: Option<Vec<f64>> = self.parameters.iter().map(StiffnessEstimate::value).collect();
        values.map(|v| model.profile(&v))
    }
}

/// How well a fit explains its samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FitResiduals {
    /// RMS joint-moment residual `|F^T tau - k_d theta|`, N·m (linear fits only).
    pub rms_moment: Option<f64>,
    /// RMS position residual over every fitted point, m (forward fits).
    pub rms_position: Option<f64>,
    /// Largest position residual, m (forward fits).
    pub max_position: Option<f64>,
    /// RMS orientation residual, rad (forward fits with orientations).
    pub rms_rotation: Option<f64>,
    /// Largest orientation residual, rad.
    pub max_rotation: Option<f64>,
}

/// The result of a profile fit.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileFit {
    /// The model fitted.
    pub model: ProfileModel,
    /// Twist, bend_y, bend_z, in that order.
    pub components: [ComponentFit; 3],
    /// The uniform axial stiffness EA (N), when [`IdentifySettings::fit_stretch`] asked for it.
    pub stretch: Option<StiffnessEstimate>,
    /// Column-scaled condition number of all identified parameters together.
    pub condition_number: Option<f64>,
    /// Residuals at the solution.
    pub residuals: FitResiduals,
    /// Samples used (after outlier rejection).
    pub samples: usize,
    /// Indices of the samples rejected as outliers.
    pub rejected: Vec<usize>,
    /// Forward-map evaluations of the whole sample set (0 for linear fits).
    pub evaluations: usize,
    /// For forward fits: whether Levenberg-Marquardt reported convergence.
    pub converged: bool,
    /// The covariance of the `3 m` stiffness parameters (twist's `m`, then bend_y's, then
    /// bend_z's), (N·m²)², rows; the rows and columns of a parameter not identified (or
    /// without a standard error) are zero. `None` when no standard error is known (one
    /// sample). Linear fits have no terms between components (they are separate problems).
    pub covariance: Option<Vec<Vec<f64>>>,
}

impl ProfileFit {
    /// The component's fit.
    pub fn component(&self, c: Component) -> &ComponentFit {
        &self.components[c.index()]
    }

    /// A rod like `prior` with the identified stiffness. A component not fully
    /// identified keeps the prior's profile when `keep_prior` is true (it is listed
    /// in the second value), and is an error otherwise.
    pub fn apply_to(&self, prior: &Rod, keep_prior: bool) -> Result<(Rod, Vec<Component>), IdentifyError> {
        let mut kept = Vec::new();
        let mut profiles = Vec::new();
        for c in Component::ALL {
            match self.component(c).profile(self.model) {
                Some(p) => profiles.push(p),
                None if keep_prior => {
                    kept.push(c);
                    let k = &prior.stiffness;
                    profiles.push(match c {
                        Component::Twist => k.twist.clone(),
                        Component::BendY => k.bend_y.clone(),
                        Component::BendZ => k.bend_z.clone(),
                    });
                }
                None => return Err(IdentifyError::NotIdentified { component: c.name() }),
            }
        }
        let [t, y, z]: [Profile; 3] = profiles.try_into().expect("three components");
        let mut rod = prior
            .clone()
            .with_stiffness(t, y, z)
            .map_err(|e| IdentifyError::BadModel(format!("identified stiffness rejected: {e}")))?;
        // The covariance in the rod's parameter layout: identified components take the fit's
        // block, kept ones (whatever their station count) zero rows.
        if let Some(cov) = &self.covariance {
            let m = self.model.parameter_count();
            let counts: Vec<usize> = Component::ALL
                .iter()
                .map(|c| {
                    if kept.contains(c) {
                        let k = &rod.stiffness;
                        match c {
                            Component::Twist => &k.twist,
                            Component::BendY => &k.bend_y,
                            Component::BendZ => &k.bend_z,
                        }
                        .at_stations()
                        .len()
                    } else {
                        m
                    }
                })
                .collect();
            // The fit's parameter index of each rod parameter, or None for a kept one.
            let mut from: Vec<Option<usize>> = Vec::new();
            for (ci, c) in Component::ALL.iter().enumerate() {
                for q in 0..counts[ci] {
                    from.push((!kept.contains(c)).then_some(ci * m + q));
                }
            }
            let n = from.len();
            let mat: Vec<Vec<f64>> = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| match (from[i], from[j]) {
                            (Some(a), Some(b)) => cov[a][b],
                            _ => 0.0,
                        })
                        .collect()
                })
                .collect();
            rod = rod
                .with_stiffness_covariance(Some(mat))
                .map_err(|e| IdentifyError::BadModel(format!("the stiffness covariance is rejected: {e}")))?;
        }
        // An identified stretch replaces the prior's; one not identified keeps it.
        if let Some(ea) = self.stretch.as_ref().and_then(StiffnessEstimate::value) {
            let k = &rod.stiffness;
            rod = rod
                .clone()
                .with_extension(Some(Profile::Uniform(ea)), k.shear_y.clone(), k.shear_z.clone())
                .map_err(|e| IdentifyError::BadModel(format!("identified stretch rejected: {e}")))?;
        }
        Ok((rod, kept))
    }
}

/// Checks a sample's wrench and weight.
fn check_wrench_weight(i: usize, wrench: &BaseWrench, weight: f64) -> Result<(), IdentifyError> {
    wrench.validate().map_err(|e| IdentifyError::BadSample {
        sample: i,
        field: "wrench".into(),
        problem: e.to_string(),
    })?;
    if !(weight.is_finite() && weight > 0.0) {
        return Err(IdentifyError::BadSample {
            sample: i,
            field: "weight".into(),
            problem: format!("is {weight}: must be a finite number > 0"),
        });
    }
    Ok(())
}

/// Indices of outliers among per-sample RMS residuals (median + z scaled MADs).
fn outliers(per_sample: &[f64], z: f64) -> Vec<usize> {
    if per_sample.len() < 4 {
        return Vec::new();
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    let med = median(&mut per_sample.to_vec());
    let mad = 1.4826 * median(&mut per_sample.iter().map(|r| (r - med).abs()).collect());
    if mad <= 0.0 || !mad.is_finite() {
        return Vec::new();
    }
    per_sample
        .iter()
        .enumerate()
        .filter(|(_, r)| (**r - med) / mad > z)
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_matches_profile_interpolation() {
        let model = ProfileModel::Stations(4);
        let values = [1.0, 3.0, 2.0, 5.0];
        let profile = model.profile(&values);
        let mut phi = [0.0; 4];
        for i in 0..=20 {
            let u = i as f64 / 20.0;
            model.basis(u, &mut phi);
            let k: f64 = phi.iter().zip(values).map(|(a, b)| a * b).sum();
            assert!((k - profile.at(u)).abs() < 1e-14, "{u}");
        }
    }

    #[test]
    fn outliers_by_mad() {
        let r = [1.0, 1.1, 0.9, 1.05, 0.95, 9.0];
        assert_eq!(outliers(&r, 5.0), vec![5]);
        assert!(outliers(&[1.0; 6], 5.0).is_empty());
    }
}
