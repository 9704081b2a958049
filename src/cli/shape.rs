//! `rodshape shape`: one wrench in, one shape out.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use glam::DVec3;
use rodshape::estimator::ErrorEstimator;
use rodshape::internal::{InternalLoad, actuated_internal_loads, internal_loads, strain_excess};
use rodshape::uncertainty::{self, CovarianceEstimator, Method, Sources};
use rodshape::{BaseWrench, Estimator, Scheme};
use serde_json::json;

/// Scheme and segments used when neither the flags nor the rod file give them.
pub const DEFAULT_SCHEME: Scheme = Scheme::Rk4;
/// See [`DEFAULT_SCHEME`].
pub const DEFAULT_SEGMENTS: usize = 32;

#[derive(Args, Debug)]
pub struct ShapeArgs {
    /// Rod file (TOML): length, stiffness, optional intrinsic strain, gravity, discretisation.
    #[arg(long)]
    rod: PathBuf,
    /// Base wrench fx,fy,fz,mx,my,mz in N and N·m (base frame, moment about p0).
    #[arg(long, allow_hyphen_values = true)]
    wrench: BaseWrench,
    /// Scheme [default: the rod file's, else rk4].
    #[arg(long, value_parser = super::scheme_parser())]
    scheme: Option<Scheme>,
    /// Number of segments (links or steps) [default: the rod file's, else 32].
    #[arg(long)]
    segments: Option<usize>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    format: Format,
    /// Also draw the shape into this SVG file: top, side and front views at one scale.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
    /// Gravity gx,gy,gz in the base frame, m/s², for this wrench (a base turned relative to the
    /// world) [default: the rod file's `[gravity] acceleration`]. Needs `[gravity] linear_density`.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vector)]
    gravity: Option<DVec3>,
    /// Also give per point the internal force and moment (N, N·m, base frame), the axial
    /// strain and, with `[section] radius`, the bending and surface strain; warns past
    /// `[section] max_strain`.
    #[arg(long)]
    internal: bool,
    /// Also give the covariance of every point's position (m², base frame) and of the tip
    /// frame's rotation (rad², tip axes), by `--uncertainty-method` through the scheme,
    /// from the sources given: `--wrench-sigma` or the `--calib` file's `[noise]`, the rod
    /// file's `stiffness.covariance`, and on an actuated rod `--actuation-sigma`.
    #[arg(long)]
    uncertainty: bool,
    /// How the covariance is propagated: `linear` (J Sigma J^T, the scheme's Jacobian by
    /// forward mode) or `sigma-point` (the unscented transform, 2 n + 1 passes; keeps the
    /// second-order part where the shape is far from linear in the noise).
    #[arg(long, default_value = "linear", value_parser = parse_method)]
    uncertainty_method: Method,
    /// Standard deviations of the base wrench's noise sfx,sfy,sfz,smx,smy,smz, N and N·m
    /// (base frame; independent components). Turns on `--uncertainty`.
    #[arg(long, value_parser = parse_sigma)]
    wrench_sigma: Option<[f64; 6]>,
    /// Calibration file whose `[noise]` (sensor axes) gives the wrench covariance, mapped to
    /// the base frame by its mounting (`--wrench-sigma` takes precedence).
    #[arg(long, value_name = "FILE")]
    calib: Option<PathBuf>,
    /// The actuators' values v1,v2,... (one per `[[actuator]]` of the rod file, in file
    /// order: a tendon's tension in N, a chamber's value in the unit its `curvature` is
    /// per); the wrench is then the external loads the sensor measures.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_values, value_name = "V1,V2,...")]
    actuation: Option<Values>,
    /// Standard deviations of the actuators' values s1,s2,... (one per `[[actuator]]`, in
    /// file order, each in its value's unit; one number for all) [default: 0]: the
    /// actuation's noise in the covariance. Turns on `--uncertainty`.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_values, value_name = "S1,S2,...")]
    actuation_sigma: Option<Values>,
    /// The tip error, as a fraction of the length, above which the estimate is called
    /// `inaccurate`: its own discretisation error, estimated by the same scheme on a second
    /// grid (docs/MODEL.md, "An estimate's own error").
    #[arg(long, default_value_t = 1e-6, value_name = "FRACTION")]
    tip_error: f64,
}

/// Comma-separated numbers (`--actuation`).
#[derive(Clone, Debug)]
pub(crate) struct Values(pub Vec<f64>);

/// Comma-separated numbers (each checked by the estimator against its actuator).
pub(crate) fn parse_values(text: &str) -> Result<Values, String> {
    text.split(',')
        .map(str::trim)
        .map(|part| {
            part.parse::<f64>()
                .map_err(|_| format!("{text:?}: {part:?} is not a number"))
        })
        .collect::<Result<_, _>>()
        .map(Values)
}

/// `--actuation-sigma`, checked against the rod: one number per actuator (one number: the
/// same for all), each finite and not negative, on a rod with `[[actuator]]` tables.
pub(crate) fn actuation_sigma(rod: &rodshape::Rod, given: Option<&Values>) -> anyhow::Result<Option<Vec<f64>>> {
    let Some(Values(given)) = given else {
        return Ok(None);
    };
    let sigma = match given.as_slice() {
        [one] if !rod.actuators.is_empty() => vec![*one; rod.actuators.len()],
        _ => given.clone(),
    };
    let sources = Sources::default().with_actuation_sigma(Some(sigma));
    sources
        .actuation_steps(rod)
        .with_context(|| format!("--actuation-sigma {}", join(given)))?;
    Ok(sources.actuation)
}

/// An uncertainty method by name (`linear`, `sigma-point`).
pub(crate) fn parse_method(text: &str) -> Result<Method, String> {
    text.parse().map_err(|e: uncertainty::UnknownMethod| e.to_string())
}

/// Six comma-separated finite standard deviations, 0 or more.
pub(crate) fn parse_sigma(text: &str) -> Result<[f64; 6], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 6 {
        return Err(format!(
            "{text:?}: expected six comma-separated standard deviations sfx,sfy,sfz,smx,smy,smz (N, N·m)"
        ));
    }
    let mut v = [0.0; 6];
    for (slot, part) in v.iter_mut().zip(&parts) {
        *slot = part
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| format!("{text:?}: {part:?} is not a finite standard deviation, 0 or more"))?;
    }
    Ok(v)
}

/// The wrench covariance of a calibration file's `[noise]`, in the base frame (`None`
/// without the table).
pub(crate) fn calibration_noise(path: &std::path::Path) -> anyhow::Result<Option<rodshape::covariance::Matrix6>> {
    use anyhow::Context;
    use rodshape::sensor::mounting::{Calibration, Mounting};
    let c = Calibration::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
    let m = Mounting::from_calibration(&c).with_context(|| format!("calibration {}", path.display()))?;
    Ok(c.noise.and_then(|n| n.matrix()).map(|cov| m.base_covariance(&cov)))
}

/// Three comma-separated finite numbers.
fn parse_vector(text: &str) -> Result<DVec3, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "{text:?}: expected three comma-separated numbers gx,gy,gz (m/s²)"
        ));
    }
    let mut v = [0.0; 3];
    for (slot, part) in v.iter_mut().zip(&parts) {
        *slot = part
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{text:?}: {part:?} is not a finite number"))?;
    }
    Ok(DVec3::from_array(v))
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Format {
    /// One JSON object: scheme, segments, length, positions, rotations (row-major), tip.
    Json,
    /// One row per point: i, s (m), x, y, z (m), r00..r22 (row-major frame).
    Csv,
}

pub fn run(args: ShapeArgs) -> anyhow::Result<()> {
    let rod = super::read_rod(&args.rod)?;
    let file = rod.discretisation.unwrap_or_default();
    let (scheme, scheme_from) = pick(args.scheme, file.scheme, DEFAULT_SCHEME);
    let (segments, segments_from) = pick(args.segments, file.segments, DEFAULT_SEGMENTS);
    eprintln!("rodshape: scheme {scheme} ({scheme_from}), {segments} segments ({segments_from})");
    say_bending_frequency(&rod);
    let mut estimator = Estimator::new(&rod, scheme, segments)?;
    let mut shape = estimator.new_shape();
    if args.gravity.is_some() && rod.linear_density().is_none() {
        bail!(
            "--gravity {}: the rod has no mass; add a [gravity] table with linear_density (kg/m) to the rod file",
            args.gravity.unwrap_or_default()
        )
    }
    let gravity = args.gravity.unwrap_or_else(|| rod.default_gravity());
    estimate(&args, &rod, &mut estimator, &mut shape).map_err(|e| overflow(e, scheme, segments))?;
    let diagnostics = estimator.diagnostics();
    let actuation = args
        .actuation
        .as_ref()
        .map(|v| v.0.clone())
        .or_else(|| (!rod.actuators.is_empty()).then(|| vec![0.0; rod.actuators.len()]));
    let uncertainty = if args.uncertainty || args.wrench_sigma.is_some() || args.actuation_sigma.is_some() {
        Some(shape_uncertainty(&args, &rod, scheme, segments, actuation.as_deref())?)
    } else {
        None
    };
    let error = estimated_error(&args, &rod, scheme, segments, actuation.as_deref(), &shape)?;
    let (internal, tendons) = if args.internal {
        let (loads, tendons) = shape_internal_loads(&args, &rod, gravity, actuation.as_deref(), &shape)?;
        (Some(loads), tendons)
    } else {
        (None, None)
    };
    warn_corrector(scheme, &diagnostics);
    if let Some(path) = &args.svg {
        super::refuse_input_as_output(
            "--svg",
            path,
            &[("--rod", Some(args.rod.as_path())), ("--calib", args.calib.as_deref())],
        )?;
        let title = format!(
            "rodshape: {scheme}/{segments}, wrench [{}] (N, N·m); base black, tip red",
            args.wrench.to_array().map(|v| format!("{v}")).join(", ")
        );
        super::svg::write_shape_svg(path, &shape.positions, &title)?;
        eprintln!("rodshape: wrote {}", path.display());
    }
    let result = ShapeResult {
        scheme,
        segments,
        length: rod.length,
        shape,
        error,
        uncertainty,
        internal,
        tendons: tendons.map(|forces| TendonForces {
            names: rodshape::internal::tendon_names(&rod),
            row: rod.actuators.len(),
            forces,
        }),
    };
    let mut stdout = std::io::stdout().lock();
    match args.format {
        Format::Json => writeln!(stdout, "{}", result.json())?,
        Format::Csv => result.write_csv(&mut stdout)?,
    }
    Ok(())
}

/// The estimate's own tip error (m; [`ErrorEstimator`]), said on stderr, and whether it
/// is above `--tip-error` (then with a warning saying what resolves it).
fn estimated_error(
    args: &ShapeArgs,
    rod: &rodshape::Rod,
    scheme: Scheme,
    segments: usize,
    actuation: Option<&[f64]>,
    shape: &rodshape::RodShape,
) -> anyhow::Result<(f64, bool)> {
    let target = args.tip_error;
    if !(target.is_finite() && target > 0.0) {
        bail!("--tip-error {target}: must be a positive fraction of the rod's length");
    }
    let mut errors = ErrorEstimator::new(rod, scheme, segments)?;
    let e = errors.tip_error(&args.wrench, args.gravity, actuation.unwrap_or(&[]), shape)?;
    let other = errors.other().segments();
    eprintln!(
        "rodshape: estimated tip error {e:.1e} m ({:.1e} L; {scheme}/{segments} against {scheme}/{other})",
        e / rod.length
    );
    let inaccurate = e > target * rod.length;
    if inaccurate {
        eprintln!(
            "rodshape: warning: inaccurate: above --tip-error {target:e} (L); more --segments, or a higher-order --scheme (rk4, rk6), bring it down"
        );
    }
    Ok((e, inaccurate))
}

/// The shape of the command line's sample: its actuation (the values given, or zeros on an
/// actuated rod), its gravity.
fn estimate(
    args: &ShapeArgs,
    rod: &rodshape::Rod,
    estimator: &mut Estimator,
    shape: &mut rodshape::RodShape,
) -> anyhow::Result<()> {
    match (&args.actuation, args.gravity) {
        (Some(Values(values)), _) => {
            estimator
                .estimate_actuated(&args.wrench, args.gravity, values, shape)
                .with_context(|| format!("--actuation {}", join(values)))?;
            say_actuation(rod, values);
        }
        (None, _) if !rod.actuators.is_empty() => {
            eprintln!(
                "rodshape: the rod has {} actuators and no --actuation was given: every value taken as 0",
                rod.actuators.len()
            );
            let zeros = vec![0.0; rod.actuators.len()];
            estimator.estimate_actuated(&args.wrench, args.gravity, &zeros, shape)?;
        }
        (None, Some(g)) => estimator.estimate_with_gravity(&args.wrench, g, shape)?,
        (None, None) => estimator.estimate(&args.wrench, shape)?,
    }
    Ok(())
}

/// The estimate's error, with what to do when the pass overflowed: a load far beyond what
/// the discretisation resolves.
fn overflow(e: anyhow::Error, scheme: Scheme, segments: usize) -> anyhow::Error {
    let overflowed = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<rodshape::EstimateError>(),
            Some(rodshape::EstimateError::NonFiniteShape { .. })
        )
    });
    if !overflowed {
        return e;
    }
    e.context(format!(
        "{scheme}/{segments} does not resolve this load: more --segments (each step must turn \
         the rod by well under a radian), or a smaller load"
    ))
}

/// Warns when `chain-exact`'s corrector did not converge.
fn warn_corrector(scheme: Scheme, diagnostics: &rodshape::Diagnostics) {
    if scheme == Scheme::ChainExact && !diagnostics.corrector_converged() {
        eprintln!(
            "rodshape: warning: the chain-exact corrector left a joint residual of {:.1e} (near an Euler-joint singularity?)",
            diagnostics.max_joint_residual
        );
    }
}

/// `v1,v2,...`.
fn join(values: &[f64]) -> String {
    values.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
}

/// Says on stderr the actuators' values by name.
fn say_actuation(rod: &rodshape::Rod, values: &[f64]) {
    let named: Vec<String> = values
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let unit = match rod.actuators[i].kind {
                rodshape::rod::ActuatorKind::Tendon => " N",
                rodshape::rod::ActuatorKind::Chamber => "",
            };
            format!("{} {v}{unit}", rod.actuator_name(i))
        })
        .collect();
    eprintln!("rodshape: actuation {}", named.join(", "));
}

/// Says on stderr the rod's first bending frequency, which the loads must vary well below
/// for the quasi-static shape to hold.
fn say_bending_frequency(rod: &rodshape::Rod) {
    match rodshape::modal::first_bending_frequency(rod) {
        Some(f) => eprintln!(
            "rodshape: first bending frequency {f:.3} Hz (quasi-static: loads must vary well below it, under {:.3} Hz for a dynamic error under 1%)",
            f / 10.0
        ),
        None => {
            eprintln!("rodshape: first bending frequency unknown: the rod file has no mass ([gravity] linear_density)")
        }
    }
}

/// The shape's covariance and how it was had (`--uncertainty`).
struct ShapeUncertainty {
    sources: Vec<&'static str>,
    passes: usize,
    directions: usize,
    cov: uncertainty::ShapeCovariance,
    method: Method,
}

/// The covariance of the wrench's shape from the sources given (`--wrench-sigma`, the
/// calibration's `[noise]`, the rod's stiffness covariance), its tip sigma said on stderr.
fn shape_uncertainty(
    args: &ShapeArgs,
    rod: &rodshape::Rod,
    scheme: Scheme,
    segments: usize,
    actuation: Option<&[f64]>,
) -> anyhow::Result<ShapeUncertainty> {
    let noise = match &args.calib {
        Some(path) => calibration_noise(path)?,
        None => None,
    };
    if args.calib.is_some() && noise.is_none() && args.wrench_sigma.is_none() {
        eprintln!("rodshape: the calibration file has no [noise] table: the wrench is taken as exact");
    }
    let sources = Sources::gather(args.wrench_sigma, noise, rod)
        .with_actuation_sigma(actuation_sigma(rod, args.actuation_sigma.as_ref())?);
    if sources.is_empty() {
        bail!(
            "--uncertainty: nothing is uncertain: give --wrench-sigma sfx,sfy,sfz,smx,smy,smz, a --calib file with [noise], \
             a rod file with stiffness.covariance (rodshape calibrate stiffness writes it), or on an actuated rod --actuation-sigma"
        );
    }
    let mut est = CovarianceEstimator::new(rod, scheme, segments, &sources, args.uncertainty_method)?;
    let mut cov = est.new_covariance();
    let mut nominal = est.new_shape();
    match (actuation, args.gravity) {
        (Some(values), g) => est.estimate_actuated(&args.wrench, g, values, &mut nominal, &mut cov)?,
        (None, Some(g)) => est.estimate_with_gravity(&args.wrench, g, &mut nominal, &mut cov)?,
        (None, None) => est.estimate(&args.wrench, &mut nominal, &mut cov)?,
    }
    if !cov.is_finite() {
        bail!(match est.method() {
            Method::SigmaPoint =>
                "a sigma point of this wrench overflowed the integration: no covariance \
                                   (the noise is too large for this wrench)",
            Method::Linear => "the tangents of this wrench overflowed the integration: no covariance",
        });
    }
    eprintln!(
        "rodshape: uncertainty by {} ({} passes of {scheme}; sources {}): tip sigma {:.3e} m ({:.2e} L)",
        match est.method() {
            Method::SigmaPoint => "sigma points",
            Method::Linear => "linearisation",
        },
        est.passes(),
        est.sources().join(", "),
        cov.tip_sigma(),
        cov.tip_sigma() / rod.length
    );
    Ok(ShapeUncertainty {
        sources: est.sources().to_vec(),
        passes: est.passes(),
        directions: est.directions(),
        cov,
        method: est.method(),
    })
}

/// The internal loads along the shape (`--internal`), warning on stderr without a radius
/// and past the rod's max_strain.
/// On an actuated rod also each tendon's force per point (`actuation` its values),
/// `rod.actuators.len()` a row.
fn shape_internal_loads(
    args: &ShapeArgs,
    rod: &rodshape::Rod,
    gravity: DVec3,
    actuation: Option<&[f64]>,
    shape: &rodshape::RodShape,
) -> anyhow::Result<(Vec<InternalLoad>, Option<Vec<DVec3>>)> {
    let mut loads = vec![InternalLoad::default(); shape.positions.len()];
    let tendons = match actuation {
        Some(values) => {
            let mut tendons = vec![DVec3::ZERO; loads.len() * rod.actuators.len()];
            actuated_internal_loads(rod, &args.wrench, gravity, values, shape, &mut loads, &mut tendons)?;
            Some(tendons)
        }
        None => {
            internal_loads(rod, &args.wrench, gravity, shape, &mut loads)?;
            None
        }
    };
    if rod.section.and_then(|s| s.radius).is_none() {
        eprintln!("rodshape: no [section] radius in the rod file: internal loads without the surface strain");
    }
    if let Some(e) = strain_excess(rod, &loads) {
        eprintln!(
            "rodshape: warning: surface strain {:.4} at s = {:.4} m exceeds the rod's max_strain {}",
            e.strain, e.arc_length, e.limit
        );
    }
    Ok((loads, tendons))
}

/// What `rodshape shape` writes on stdout: the shape, with its covariance and internal
/// loads when asked for.
struct ShapeResult {
    scheme: Scheme,
    segments: usize,
    /// The rod's length, m.
    length: f64,
    shape: rodshape::RodShape,
    /// The estimate's own tip error (m), and whether it is above `--tip-error`.
    error: (f64, bool),
    uncertainty: Option<ShapeUncertainty>,
    internal: Option<Vec<InternalLoad>>,
    /// With `--internal` on an actuated rod: each tendon's force per point.
    tendons: Option<TendonForces>,
}

/// Each tendon's force along the rod (`shape --internal --actuation`).
struct TendonForces {
    /// The tendons: index among the actuators, name.
    names: Vec<(usize, String)>,
    /// Actuators per row of `forces`.
    row: usize,
    /// Each actuator's force per point, N, base frame.
    forces: Vec<DVec3>,
}

/// A frame's rows, row-major.
fn rows(m: glam::DMat3) -> [f64; 9] {
    m.transpose().to_cols_array()
}

impl ShapeResult {
    /// The one JSON object of `--format json`.
    fn json(&self) -> serde_json::Value {
        let shape = &self.shape;
        let tip_rotation = shape.tip_rotation().transpose();
        let mut doc = json!({
            "scheme": self.scheme.name(),
            "segments": self.segments,
            "length": self.length,
            "positions": shape.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
            "rotations": shape.rotations.iter().map(|r| rows(*r)).collect::<Vec<_>>(),
            "tip": {
                "position": shape.tip().to_array(),
                "rotation": [tip_rotation.x_axis.to_array(), tip_rotation.y_axis.to_array(), tip_rotation.z_axis.to_array()],
            },
            // null when infinite (the second grid's pass overflowed).
            "error_estimate": self.error.0,
            "inaccurate": self.error.1,
        });
        if let Some(u) = &self.uncertainty {
            let m3 = |m: &glam::DMat3| {
                let r = m.transpose();
                [r.x_axis.to_array(), r.y_axis.to_array(), r.z_axis.to_array()]
            };
            let cov = &u.cov;
            doc["tip"]["position_covariance"] = json!(m3(&cov.tip_position()));
            doc["tip"]["rotation_covariance"] = json!(m3(&cov.tip_rotation));
            doc["tip"]["sigma"] = json!(cov.tip_sigma());
            doc["position_covariances"] = cov.positions.iter().map(|c| json!(uncertainty::rows(c))).collect();
            doc["uncertainty"] = json!({
                "method": u.method.name(),
                "sources": u.sources,
                "passes": u.passes,
                "directions": u.directions,
            });
        }
        if let Some(loads) = &self.internal {
            // The daemon's own form (`output::push_internal`), read back as JSON.
            let tendons = self.tendons.as_ref().map(|t| rodshape::output::TendonForces {
                names: &t.names,
                row: t.row,
                forces: &t.forces,
            });
            let mut text = String::new();
            rodshape::output::push_internal(&mut text, loads, tendons);
            doc["internal"] = serde_json::from_str(&text).expect("push_internal writes JSON");
        }
        doc
    }

    /// `--format csv`: a header, then one row per point.
    fn write_csv(&self, stdout: &mut impl Write) -> std::io::Result<()> {
        write!(stdout, "i,s,x,y,z,r00,r01,r02,r10,r11,r12,r20,r21,r22")?;
        if self.internal.is_some() {
            write!(stdout, ",nx,ny,nz,mx,my,mz,axial_strain,bending_strain,surface_strain")?;
        }
        if self.uncertainty.is_some() {
            write!(stdout, ",c00,c01,c02,c10,c11,c12,c20,c21,c22")?;
        }
        writeln!(stdout)?;
        let shape = &self.shape;
        let l = self.length / self.segments as f64;
        for (i, (p, r)) in shape.positions.iter().zip(&shape.rotations).enumerate() {
            write!(stdout, "{i},{},{},{},{}", l * i as f64, p.x, p.y, p.z)?;
            for v in rows(*r) {
                write!(stdout, ",{v}")?;
            }
            if let Some(loads) = &self.internal {
                let x = &loads[i];
                for v in x.force.to_array().into_iter().chain(x.moment.to_array()) {
                    write!(stdout, ",{v}")?;
                }
                let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
                write!(
                    stdout,
                    ",{},{},{}",
                    x.axial_strain,
                    opt(x.bending_strain),
                    opt(x.surface_strain)
                )?;
            }
            if let Some(u) = &self.uncertainty {
                for v in uncertainty::rows(&u.cov.positions[i]) {
                    write!(stdout, ",{v}")?;
                }
            }
            writeln!(stdout)?;
        }
        Ok(())
    }
}

/// The flag's value, else the rod file's, else the default, with where it came from.
fn pick<T>(flag: Option<T>, file: Option<T>, default: T) -> (T, &'static str) {
    match (flag, file) {
        (Some(v), _) => (v, "from the command line"),
        (None, Some(v)) => (v, "from the rod file's [discretisation]"),
        (None, None) => (default, "default"),
    }
}
