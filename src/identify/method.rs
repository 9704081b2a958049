//! What to fit, decided once for every caller (the CLI's `calibrate stiffness`, a library
//! user, bindings): from the kind of data and the model asked for, the method that is
//! exact for it, the starting point, the forward map's discretisation, and the rod file
//! that results, with what the data did not identify kept from the prior and said so.
//!
//! | data | model | method | rod file scheme |
//! |---|---|---|---|
//! | full shapes | per-joint | per-joint linear least squares ([`joints`]) | `chain`, the shape's links |
//! | full shapes | uniform, taper, stations; scheme `chain` | linear least squares ([`profile_from_shapes`]) | `chain`, the shape's links |
//! | full shapes | uniform, taper, stations; scheme `rk4` (default) | Levenberg-Marquardt over the rk4 map ([`profile_by_forward_fit`]) started from the linear fit | `rk4`, steps a multiple of the shape's links |
//! | tip poses or markers | uniform, taper, stations | Levenberg-Marquardt over the rk4 map, started from the prior or from [`rough_stiffness`] | `rk4`, [`IdentifySettings::segments`] |

use super::{
    Component, IdentifyError, IdentifySettings, JointEstimate, NotIdentifiable, Observations, ProfileFit, ProfileModel,
    Progress, ShapeSample, StiffnessEstimate, joints, profile_by_forward_fit, profile_from_shapes, rough_stiffness,
};
use crate::rod::{Discretisation, Profile, Rod};
use crate::scheme::Scheme;

/// The stiffness model asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StiffnessModel {
    /// A profile along the rod ([`ProfileModel`]), by the forward fit over `rk4` (or, from
    /// full shapes with [`StiffnessRequest::scheme`] `chain`, the linear chain formula).
    Profile(ProfileModel),
    /// One spring per joint of the paper's chain (full shapes only; linear, exact for a chain).
    PerJoint,
}

/// Everything [`fit_stiffness`] needs besides the data.
#[derive(Clone, Copy, Debug)]
pub struct StiffnessRequest<'a> {
    /// The rod the fit starts from: its length, weight and stretch/shear; its stiffness
    /// is the starting guess when `has_prior`.
    pub prior: &'a Rod,
    /// True when `prior` is a real rod file (its values are kept for what the data do not
    /// identify); false when it only carries the length (a starting guess is then made).
    pub has_prior: bool,
    /// The model.
    pub model: StiffnessModel,
    /// `chain` or `rk4` [default: rk4, chain for per-joint].
    pub scheme: Option<Scheme>,
    /// Noise, thresholds, the forward map's steps.
    pub settings: &'a IdentifySettings,
}

/// What was fitted.
#[derive(Clone, Debug)]
pub enum FitResult {
    /// A profile fit (values, standard errors, residuals, condition numbers).
    Profile(Box<ProfileFit>),
    /// Per-joint springs.
    Joints(Vec<JointEstimate>),
}

/// A finished identification: the fit, how it was made, and the discretisation a rod
/// file built from it should use.
#[derive(Clone, Debug)]
pub struct StiffnessFit {
    /// The fit.
    pub result: FitResult,
    /// How it was made, for a report: e.g. "full shapes, 16 segments; model uniform;
    /// Levenberg-Marquardt over the rk4 map, started from the linear chain fit".
    pub how: String,
    /// The scheme and segments that reproduce the data (the rod file's `[discretisation]`).
    pub discretisation: (Scheme, usize),
    /// The rod the fit started from (the prior, or the prior with a rough guess).
    start: Rod,
    has_prior: bool,
}

/// The rod file of an identification and what in it was not identified.
#[derive(Clone, Debug)]
pub struct IdentifiedRod {
    /// The rod: the prior's length, weight and other keys, the identified stiffness, the
    /// fit's discretisation.
    pub rod: Rod,
    /// One line per quantity kept from the prior (or the starting guess) because the data
    /// do not identify it.
    pub kept: Vec<String>,
}

/// Picks the method for the data and the request, runs it, and says how.
pub fn fit_stiffness(
    request: &StiffnessRequest<'_>,
    data: Observations<'_>,
    on_progress: &mut dyn FnMut(Progress),
) -> Result<StiffnessFit, IdentifyError> {
    request.settings.validate()?;
    let scheme = choose_scheme(request, data)?;
    match data {
        Observations::Shapes(samples) => fit_from_shapes(request, scheme, samples, on_progress),
        _ => fit_from_tips_or_markers(request, data, on_progress),
    }
}

/// The scheme the fit uses: the request's, or the default for the model; refuses the
/// combinations no method supports, in a fixed order so the same request always gets
/// the same error.
fn choose_scheme(request: &StiffnessRequest<'_>, data: Observations<'_>) -> Result<Scheme, IdentifyError> {
    let unsupported = |why: String| IdentifyError::Unsupported(why);
    let scheme = match (request.model, request.scheme) {
        (StiffnessModel::PerJoint, None | Some(Scheme::Chain)) => Scheme::Chain,
        (StiffnessModel::PerJoint, Some(s)) => {
            return Err(unsupported(format!(
                "the per-joint model identifies the springs of the paper's chain (scheme chain); for the continuous rod ({s}) use the stations model"
            )));
        }
        (StiffnessModel::Profile(model), s) => {
            model.validate()?;
            match s {
                None => Scheme::Rk4,
                Some(s @ (Scheme::Chain | Scheme::Rk4)) => s,
                Some(s) => {
                    return Err(unsupported(format!(
                        "scheme {s}: identification supports chain (linear) and rk4 (forward-map fit)"
                    )));
                }
            }
        }
    };
    if request.settings.fit_stretch && scheme == Scheme::Chain {
        return Err(unsupported(
            "stretch is identified by the forward-map fit (scheme rk4), not by the linear chain formulas".into(),
        ));
    }
    if scheme == Scheme::Chain && !matches!(data, Observations::Shapes(_)) {
        return Err(unsupported(
            "the linear chain formulas (scheme chain, per-joint model) need full shapes; tip poses and markers use rk4"
                .into(),
        ));
    }
    Ok(scheme)
}

/// Fits full shapes: per-joint or a profile by the linear chain formulas, and for rk4 a
/// forward-map fit started from that linear fit (it is close, so the fit converges fast).
fn fit_from_shapes(
    request: &StiffnessRequest<'_>,
    scheme: Scheme,
    samples: &[ShapeSample],
    on_progress: &mut dyn FnMut(Progress),
) -> Result<StiffnessFit, IdentifyError> {
    let settings = request.settings;
    let mut start = request.prior.clone();
    let segments = samples.first().map_or(0, |s| s.shape.segments());
    let StiffnessModel::Profile(model) = request.model else {
        let joints = joints(request.prior, samples, settings)?;
        return Ok(StiffnessFit {
            result: FitResult::Joints(joints),
            how: format!(
                "full shapes, {segments} segments; model per-joint (chain, linear, exact for a chain of {segments} links)"
            ),
            discretisation: (Scheme::Chain, segments),
            start,
            has_prior: request.has_prior,
        });
    };
    let linear = profile_from_shapes(request.prior, samples, model, settings)?;
    if scheme == Scheme::Chain {
        return Ok(StiffnessFit {
            result: FitResult::Profile(Box::new(linear)),
            how: format!(
                "full shapes, {segments} segments; model {model}; linear fit, chain convention (exact for a chain of {segments} links)"
            ),
            discretisation: (Scheme::Chain, segments),
            start,
            has_prior: request.has_prior,
        });
    }
    if let Ok((from_linear, _)) = linear.apply_to(request.prior, true) {
        start = from_linear;
    }
    let fit = profile_by_forward_fit(&start, Observations::Shapes(samples), model, settings, on_progress)?;
    Ok(StiffnessFit {
        result: FitResult::Profile(Box::new(fit)),
        how: format!(
            "full shapes, {segments} segments; model {model}; Levenberg-Marquardt over the rk4 map, started from the linear chain fit"
        ),
        discretisation: (
            Scheme::Rk4,
            settings.segments.div_ceil(segments.max(1)) * segments.max(1),
        ),
        start,
        has_prior: request.has_prior,
    })
}

/// Fits tip poses or markers by the forward map, started from the prior or, without one,
/// from a rough uniform guess (without a prior, the prior's stiffness is only a placeholder).
fn fit_from_tips_or_markers(
    request: &StiffnessRequest<'_>,
    data: Observations<'_>,
    on_progress: &mut dyn FnMut(Progress),
) -> Result<StiffnessFit, IdentifyError> {
    let settings = request.settings;
    let StiffnessModel::Profile(model) = request.model else {
        unreachable!("per-joint without shapes was refused above")
    };
    let what = match data {
        Observations::Tips(samples) if samples.iter().all(|s| s.rotation.is_some()) => {
            "tip poses (with orientation)".into()
        }
        Observations::Tips(_) => "tip poses (positions only)".into(),
        Observations::Markers { arc_lengths, .. } => format!("{} markers", arc_lengths.len()),
        Observations::Shapes(_) => unreachable!("handled above"),
    };
    let mut start = request.prior.clone();
    if !request.has_prior {
        let guess = rough_stiffness(request.prior, &data).ok_or_else(|| IdentifyError::NoSamples {
            what: format!("{what} show no deflection: nothing to identify from"),
        })?;
        start = request
            .prior
            .clone()
            .with_stiffness(
                Profile::Uniform(guess),
                Profile::Uniform(guess),
                Profile::Uniform(guess),
            )
            .map_err(|e| IdentifyError::ForwardMap(e.to_string()))?;
    }
    let fit = profile_by_forward_fit(&start, data, model, settings, on_progress)?;
    Ok(StiffnessFit {
        result: FitResult::Profile(Box::new(fit)),
        how: format!(
            "{what}; model {model}; Levenberg-Marquardt over the rk4 map ({} steps)",
            settings.segments
        ),
        discretisation: (Scheme::Rk4, settings.segments),
        start,
        has_prior: request.has_prior,
    })
}

impl StiffnessFit {
    /// The rod file of this fit. A component the data do not identify keeps the prior's
    /// value when there is a prior (said in [`IdentifiedRod::kept`]) and is an error
    /// otherwise, except twist from positions only (never identifiable there), which keeps
    /// the starting guess.
    pub fn rod(&self) -> Result<IdentifiedRod, IdentifyError> {
        let kept_from = if self.has_prior {
            "the prior rod file"
        } else {
            "the starting guess"
        };
        let mut kept = Vec::new();
        let mut rod = match &self.result {
            FitResult::Joints(joints) => {
                let mut profiles = Vec::new();
                for c in Component::ALL {
                    let values: Option<Vec<f64>> = joints.iter().map(|j| j.stiffness[c.index()].value()).collect();
                    match values {
                        // The tip station repeats the last joint (the chain never samples it),
                        // so the chain with n links has exactly the identified springs.
                        Some(mut v) if !v.is_empty() => {
                            v.push(*v.last().expect("not empty"));
                            profiles.push(Profile::Stations(v));
                        }
                        _ if self.has_prior => {
                            kept.push(format!(
                                "{} is NOT identified at every joint: kept from {kept_from}",
                                c.name()
                            ));
                            let k = &self.start.stiffness;
                            profiles.push(match c {
                                Component::Twist => k.twist.clone(),
                                Component::BendY => k.bend_y.clone(),
                                Component::BendZ => k.bend_z.clone(),
                            });
                        }
                        _ => return Err(IdentifyError::NotIdentified { component: c.name() }),
                    }
                }
                let [t, y, z]: [Profile; 3] = profiles.try_into().expect("three components");
                let rod = self
                    .start
                    .clone()
                    .with_stiffness(t, y, z)
                    .map_err(|e| IdentifyError::ForwardMap(e.to_string()))?;
                joints_covariance(rod, joints)?
            }
            FitResult::Profile(fit) => {
                let twist_by_design = Component::ALL.iter().all(|c| {
                    fit.component(*c).profile(fit.model).is_some()
                        || (*c == Component::Twist
                            && fit.component(*c).parameters.iter().all(|e| {
                                matches!(e, StiffnessEstimate::NotIdentifiable(NotIdentifiable::NoOrientation))
                            }))
                });
                let (rod, kept_components) = fit.apply_to(&self.start, self.has_prior || twist_by_design)?;
                for c in kept_components {
                    kept.push(format!(
                        "{} is NOT identified from this recording: kept from {kept_from}",
                        c.name()
                    ));
                }
                if let Some(StiffnessEstimate::NotIdentifiable(reason)) = &fit.stretch {
                    let what = if self.start.stiffness.stretch.is_some() {
                        "kept from the prior rod file"
                    } else {
                        "the rod stays inextensible"
                    };
                    kept.push(format!(
                        "stretch is NOT identified from this recording ({reason}; load the rod along its axis): {what}"
                    ));
                }
                rod
            }
        };
        rod.discretisation = Some(Discretisation {
            scheme: Some(self.discretisation.0),
            segments: Some(self.discretisation.1),
        });
        Ok(IdentifiedRod { rod, kept })
    }
}

/// The rod of a per-joint fit with the covariance of its station values: each joint's
/// variance (the joints are separate fits), the tip station the last joint's copy (fully
/// correlated with it); zero for a component kept from the prior. Unchanged when no
/// joint has a standard error (one sample).
fn joints_covariance(rod: Rod, joints: &[JointEstimate]) -> Result<Rod, IdentifyError> {
    let mut blocks: Vec<Vec<Option<f64>>> = Vec::new();
    for (c, p) in Component::ALL
        .iter()
        .zip([&rod.stiffness.twist, &rod.stiffness.bend_y, &rod.stiffness.bend_z])
    {
        let count = p.at_stations().len();
        let se: Option<Vec<f64>> = joints.iter().map(|j| j.stiffness[c.index()].std_error()).collect();
        blocks.push(match se {
            Some(mut v) if v.len() + 1 == count => {
                v.push(*v.last().expect("at least one joint"));
                v.into_iter().map(Some).collect()
            }
            _ => vec![None; count],
        });
    }
    if blocks.iter().flatten().all(Option::is_none) {
        return Ok(rod);
    }
    let n: usize = blocks.iter().map(Vec::len).sum();
    let mut cov = vec![vec![0.0; n]; n];
    let mut start = 0;
    for b in &blocks {
        for (i, se) in b.iter().enumerate() {
            if let Some(se) = se {
                cov[start + i][start + i] = se * se;
            }
        }
        let last = start + b.len() - 1;
        if let Some(se) = b[b.len() - 1]
            && b.len() > 1
        {
            cov[last][last - 1] = se * se;
            cov[last - 1][last] = se * se;
        }
        start += b.len();
    }
    rod.with_stiffness_covariance(Some(cov))
        .map_err(|e| IdentifyError::BadModel(format!("the stiffness covariance is rejected: {e}")))
}
