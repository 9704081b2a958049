//! Actuator gains from actuated samples: each tendon's effective offset `[y, z]` (m) and
//! each chamber's curvature per unit `[twist, bend_y, bend_z]` (rad/m per unit), with the
//! rod's stiffness held (docs/MODEL.md, "Tendons and chambers"). The fit is the forward
//! fit of [`profile_by_forward_fit`](super::profile_by_forward_fit) (one Levenberg-Marquardt,
//! one residual model): only the parameters differ. A gain is fitted over its scale
//! (`GainLayout`), so "not informative" means what it means for the stiffness: changing
//! the gain by its scale moves the predictions by less than one noise standard deviation.

use super::forward::{Fitted, Observations, Prepared, Progress, Setup, Unknowns, fit_from};
use super::{FitResiduals, IdentifyError, IdentifySettings, NotIdentifiable, StiffnessEstimate};
use crate::rod::{Actuator, ActuatorKind, Rod};

/// One fitted gain component.
#[derive(Clone, Debug, PartialEq)]
struct Gain {
    /// The actuator, index in the rod's `[[actuator]]` tables.
    actuator: usize,
    /// The actuator's place among those fitted (its group).
    group: usize,
    /// Component: 0, 1 of a tendon's `offset`; 0, 1, 2 of a chamber's `curvature`.
    component: usize,
    /// The unit the fit measures this gain in: the parameter is `gain / scale`.
    scale: f64,
}

/// The gains a fit varies and their scales: a tendon's offset over its length (else
/// the section radius, else 1% of the rod's length), a chamber's curvature over its
/// norm (else one radian over the rod per largest value recorded).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct GainLayout {
    gains: Vec<Gain>,
}

impl GainLayout {
    fn new(rod: &Rod, fit: &[usize], actuation: &[Vec<f64>]) -> Self {
        let mut gains = Vec::new();
        for (group, &a) in fit.iter().enumerate() {
            let act = &rod.actuators[a];
            let (count, scale) = match act.kind {
                ActuatorKind::Tendon => {
                    let r = act.offset_vector().length();
                    let radius = rod.section.and_then(|s| s.radius).unwrap_or(0.0);
                    let scale = [r, radius, 0.01 * rod.length].into_iter().find(|v| *v > 0.0);
                    (2, scale.unwrap_or(1.0))
                }
                ActuatorKind::Chamber => {
                    let c = act.curvature.unwrap_or([0.0; 3]);
                    let norm = c.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let biggest = actuation.iter().map(|v| v[a].abs()).fold(0.0, f64::max);
                    let scale = if norm > 0.0 {
                        norm
                    } else if biggest > 0.0 {
                        1.0 / (rod.length * biggest)
                    } else {
                        1.0
                    };
                    (3, scale)
                }
            };
            gains.extend((0..count).map(|component| Gain {
                actuator: a,
                group,
                component,
                scale,
            }));
        }
        Self { gains }
    }

    /// The rod with the gains `x` (each over its scale).
    pub(super) fn rod_with(&self, rod: &Rod, x: &[f64]) -> Result<Rod, IdentifyError> {
        let mut out = rod.clone();
        for (g, v) in self.gains.iter().zip(x) {
            *gain_mut(&mut out.actuators[g.actuator], g.component) = v * g.scale;
        }
        out.validate()
            .map_err(|e| IdentifyError::ForwardMap(format!("the actuator gains left the valid range: {e}")))?;
        Ok(out)
    }

    /// The group (place among the fitted actuators) of parameter `j`.
    pub(super) fn group(&self, j: usize) -> usize {
        self.gains[j].group
    }

    /// The prior rod's gains over their scales: the fit's start.
    fn start(&self, rod: &Rod) -> Vec<f64> {
        self.gains
            .iter()
            .map(|g| *gain_mut(&mut rod.actuators[g.actuator].clone(), g.component) / g.scale)
            .collect()
    }
}

/// Gain `component` of an actuator: of a tendon's `offset`, of a chamber's `curvature`.
fn gain_mut(act: &mut Actuator, component: usize) -> &mut f64 {
    match act.kind {
        ActuatorKind::Tendon => &mut act.offset.get_or_insert([0.0; 2])[component],
        ActuatorKind::Chamber => &mut act.curvature.get_or_insert([0.0; 3])[component],
    }
}

/// One actuator's fitted gains.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuatorGainFit {
    /// Index in the rod's `[[actuator]]` tables.
    pub actuator: usize,
    /// Its name.
    pub name: String,
    /// Tendon or chamber.
    pub kind: ActuatorKind,
    /// A tendon's `offset` `[y, z]` (m), a chamber's `curvature` `[twist, bend_y, bend_z]`
    /// (rad/m per unit): each identified with its standard error, or why not.
    pub gains: Vec<StiffnessEstimate>,
    /// The scale each gain was fitted over (m, or rad/m per unit).
    pub scale: f64,
    /// Column-scaled condition number of its identified gains (`None`: none identified).
    pub condition_number: Option<f64>,
}

/// The result of an actuator-gain fit.
#[derive(Clone, Debug, PartialEq)]
pub struct ActuationFit {
    /// The actuators fitted, in the rod file's order.
    pub actuators: Vec<ActuatorGainFit>,
    /// Column-scaled condition number of every identified gain together.
    pub condition_number: Option<f64>,
    /// Residuals at the solution.
    pub residuals: FitResiduals,
    /// Samples used.
    pub samples: usize,
    /// Forward-map evaluations of the sample set.
    pub evaluations: usize,
    /// Whether Levenberg-Marquardt converged.
    pub converged: bool,
}

impl ActuationFit {
    /// A rod like `prior` with the identified gains; a gain not identified keeps the
    /// prior's value, and is listed (`"t1 offset[1]"`) in the second value.
    pub fn apply_to(&self, prior: &Rod) -> Result<(Rod, Vec<String>), IdentifyError> {
        let mut rod = prior.clone();
        let mut kept = Vec::new();
        for a in &self.actuators {
            let act = &mut rod.actuators[a.actuator];
            let key = match a.kind {
                ActuatorKind::Tendon => "offset",
                ActuatorKind::Chamber => "curvature",
            };
            for (c, e) in a.gains.iter().enumerate() {
                match e.value() {
                    Some(v) => *gain_mut(act, c) = v,
                    None => kept.push(format!("{} {key}[{c}]", a.name)),
                }
            }
        }
        rod.validate()
            .map_err(|e| IdentifyError::BadModel(format!("the identified gains are rejected: {e}")))?;
        Ok((rod, kept))
    }
}

/// The rod has actuators, `fit` names some of them, and every sample has one finite value
/// per actuator.
fn check_actuation(rod: &Rod, actuation: &[Vec<f64>], fit: &[usize]) -> Result<(), IdentifyError> {
    if rod.actuators.is_empty() {
        return Err(IdentifyError::Unsupported(
            "the rod file has no [[actuator]] tables: there is no gain to fit".into(),
        ));
    }
    if fit.is_empty() {
        return Err(IdentifyError::Unsupported("no actuator to fit".into()));
    }
    if let Some(&a) = fit.iter().find(|&&a| a >= rod.actuators.len()) {
        return Err(IdentifyError::Unsupported(format!(
            "actuator {a}: the rod has {} actuators",
            rod.actuators.len()
        )));
    }
    for (i, v) in actuation.iter().enumerate() {
        if v.len() != rod.actuators.len() {
            return Err(IdentifyError::BadSample {
                sample: i,
                field: "actuation".into(),
                problem: format!(
                    "has {} values for the rod's {} actuators (one per [[actuator]] table, in file order)",
                    v.len(),
                    rod.actuators.len()
                ),
            });
        }
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err(IdentifyError::BadSample {
                sample: i,
                field: "actuation".into(),
                problem: format!("has a value {x} that is not finite"),
            });
        }
    }
    Ok(())
}

/// Fits the gains of the actuators `fit` (indices into the rod's `[[actuator]]` tables)
/// from actuated samples: `actuation[i]` the values of sample `i` (one per actuator of
/// the rod, file order), the observations as for the stiffness. The rod's stiffness,
/// weight and the other actuators' gains are held; its gains of `fit` are the start.
///
/// An actuator whose value is 0 in every sample is not fitted
/// ([`NotIdentifiable::NotActuated`]); a gain that moves the predictions by less than
/// one noise standard deviation when changed by its scale is
/// [`NotIdentifiable::InsensitiveGain`]; gains the data cannot tell apart are
/// [`NotIdentifiable::IllConditioned`]. Standard errors are cluster-robust, as for the
/// stiffness.
pub fn fit_actuation(
    rod: &Rod,
    observations: Observations,
    actuation: &[Vec<f64>],
    fit: &[usize],
    settings: &IdentifySettings,
    progress: &mut dyn FnMut(Progress),
) -> Result<ActuationFit, IdentifyError> {
    settings.validate()?;
    check_actuation(rod, actuation, fit)?;
    let data = Prepared::new(rod, observations, Some(actuation), settings)?;
    let layout = GainLayout::new(rod, fit, actuation);
    let start = layout.start(rod);
    let mut reasons = vec![None; start.len()];
    let mut candidates = Vec::new();
    for (j, g) in layout.gains.iter().enumerate() {
        if actuation.iter().all(|v| v[g.actuator] == 0.0) {
            reasons[j] = Some(NotIdentifiable::NotActuated);
        } else {
            candidates.push(j);
        }
    }
    let setup = Setup {
        start,
        reasons,
        candidates,
    };
    let subset: Vec<usize> = (0..data.len()).collect();
    let Fitted {
        solved,
        residuals,
        evaluations,
        converged,
        ..
    } = fit_from(
        rod,
        &data,
        &subset,
        Unknowns::Gains(&layout),
        setup,
        fit.len(),
        settings,
        progress,
    )?;
    let actuators = fit
        .iter()
        .enumerate()
        .map(|(group, &a)| {
            let scale = layout.gains.iter().find(|g| g.group == group).map_or(1.0, |g| g.scale);
            let gains = layout
                .gains
                .iter()
                .enumerate()
                .filter(|(_, g)| g.group == group)
                .map(|(j, g)| match solved.estimate_by(j, |x| x * g.scale, g.scale) {
                    StiffnessEstimate::NotIdentifiable(NotIdentifiable::Uninformative { information }) => {
                        StiffnessEstimate::NotIdentifiable(NotIdentifiable::InsensitiveGain {
                            information,
                            scale: g.scale,
                        })
                    }
                    e => e,
                })
                .collect();
            ActuatorGainFit {
                actuator: a,
                name: rod.actuator_name(a),
                kind: rod.actuators[a].kind,
                gains,
                scale,
                condition_number: solved.per_group[group],
            }
        })
        .collect();
    Ok(ActuationFit {
        actuators,
        condition_number: solved.overall,
        residuals,
        samples: data.len(),
        evaluations,
        converged,
    })
}
