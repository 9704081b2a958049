//! `rodshape calibrate stiffness`: the rod's stiffness identified from a recording, written as a rod file.

use super::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(super) enum Model {
    /// One value per component.
    Uniform,
    /// Linear from base to tip (two values per component).
    Taper,
    /// Piecewise linear on `--stations` evenly spaced stations.
    Stations,
    /// One value per joint of the recorded shapes (the chain's own springs; full shapes only).
    PerJoint,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(super) enum From {
    /// Full shapes (`positions` and `rotations`).
    Shape,
    /// Tip poses (`tip`).
    Tip,
    /// Centreline markers (`markers`, header `marker_s`): bending only.
    Markers,
}

#[derive(Args, Debug)]
pub(super) struct StiffnessArgs {
    /// Recording (JSON lines, calib/IDENTIFICATION.md): wrenches with shapes, tip poses or markers.
    #[arg(long)]
    recording: PathBuf,
    /// Stiffness profile to fit.
    #[arg(long, value_enum)]
    model: Model,
    /// Stations of `--model stations` (2 to 1000: three stiffnesses each, fitted together).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(2..=1000))]
    stations: u16,
    /// What to fit to [default: shape if every sample has one, else tip, else markers].
    #[arg(long, value_enum)]
    from: Option<From>,
    /// Model the shapes follow: `chain` (the paper's chain; linear, exact for a chain) or `rk4`
    /// (the continuous rod; Levenberg-Marquardt over the forward map) [default: rk4; chain for per-joint].
    #[arg(long, value_parser = crate::cli::scheme_parser())]
    scheme: Option<Scheme>,
    /// Rod file giving length, weight and intrinsic strain; its stiffness is the starting guess and
    /// is kept for what is not identified (e.g. twist from markers) [default: the recording's length, no weight].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Tare file (`calibrate tare`): its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
    /// Standard deviation of measured positions, m.
    #[arg(long, default_value_t = IdentifySettings::default().position_sigma)]
    position_sigma: f64,
    /// Standard deviation of measured orientations, rad.
    #[arg(long, default_value_t = IdentifySettings::default().rotation_sigma)]
    rotation_sigma: f64,
    /// Strain (rad/m) under which a component counts as not excited.
    #[arg(long, default_value_t = IdentifySettings::default().min_strain)]
    min_strain: f64,
    /// Steps of the rk4 forward map (at least).
    #[arg(long, default_value_t = IdentifySettings::default().segments)]
    segments: usize,
    /// Drop samples whose residual is more than this many scaled MADs above the median, and refit once.
    #[arg(long)]
    reject_outliers: Option<f64>,
    /// Also identify a uniform axial stiffness `stretch` = EA (N) (forward fits: needs samples
    /// under axial force; says so when the data do not identify it).
    #[arg(long)]
    stretch: bool,
    /// Write the calibrated rod file here [default: print it on stdout].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The rod the identification starts from: the rod file, or the recording's length.
fn prior_rod(rod: Option<&Path>, rec: &Recording) -> anyhow::Result<(Rod, bool)> {
    match rod {
        Some(p) => {
            let rod = crate::cli::read_rod(p)?;
            if let Some(l) = rec.header.length
                && (l - rod.length).abs() > 1e-9 * rod.length
            {
                bail!(
                    "the rod file says length = {} m, the recording's header {l} m",
                    rod.length
                );
            }
            Ok((rod, true))
        }
        None => {
            let length = rec
                .header
                .length
                .context("the rod length is unknown: give --rod FILE or a \"length\" in the recording's header line")?;
            Ok((Rod::uniform(length, [1.0; 3]).context("the recording's header")?, false))
        }
    }
}

fn with_uniform_guess(rod: &Rod, k: f64) -> anyhow::Result<Rod> {
    Ok(rod
        .clone()
        .with_stiffness(Profile::Uniform(k), Profile::Uniform(k), Profile::Uniform(k))?)
}

pub(super) fn run(args: StiffnessArgs) -> anyhow::Result<()> {
    let rec = read_recording(&args.recording)?;
    let bias = read_tare(args.tare.as_deref())?;
    let (mut prior, has_prior) = prior_rod(args.rod.as_deref(), &rec)?;
    let settings = IdentifySettings {
        position_sigma: args.position_sigma,
        rotation_sigma: args.rotation_sigma,
        min_strain: args.min_strain,
        segments: args.segments,
        outlier_threshold: args.reject_outliers,
        fit_stretch: args.stretch,
        ..IdentifySettings::default()
    };
    settings.validate()?;
    let from = match args.from {
        Some(f) => f,
        None if rec.all_have_shapes() => From::Shape,
        None if rec.all_have_tips() => From::Tip,
        None if rec.all_have_markers() => From::Markers,
        None => {
            bail!("not every sample has the same kind of data (full shape, tip or markers): choose one with --from")
        }
    };
    let model = match args.model {
        Model::Uniform => ProfileModel::Uniform,
        Model::Taper => ProfileModel::Taper,
        Model::Stations => ProfileModel::Stations(usize::from(args.stations)),
        Model::PerJoint => ProfileModel::Uniform, // not used
    };
    model.validate()?;
    let scheme = match (args.model, args.scheme) {
        (Model::PerJoint, None | Some(Scheme::Chain)) => Scheme::Chain,
        (Model::PerJoint, Some(s)) => bail!(
            "--model per-joint identifies the springs of the paper's chain (--scheme chain); for the continuous rod ({s}) use --model stations --stations N"
        ),
        (_, None) => Scheme::Rk4,
        (_, Some(s @ (Scheme::Chain | Scheme::Rk4))) => s,
        (_, Some(s)) => bail!("--scheme {s}: identification supports chain (linear) and rk4 (forward-map fit)"),
    };
    if args.stretch && scheme == Scheme::Chain {
        bail!("--stretch is identified by the forward-map fit (--scheme rk4), not by the linear chain formulas");
    }
    if scheme == Scheme::Chain && from != From::Shape {
        bail!("--scheme chain (the linear per-joint formula) needs full shapes; tip poses and markers use rk4");
    }
    let n = rec.samples.len();
    let source = args.recording.display();
    let mut report = String::new();
    let mut kept_note = String::new();
    let (rod, discretisation) = if args.model == Model::PerJoint {
        let samples = rec.shape_samples(&bias)?;
        let segments = samples[0].shape.segments();
        writeln!(
            report,
            "rodshape: {n} samples from {source}: full shapes, {segments} segments; model per-joint (chain, linear, exact for a chain of {segments} links)"
        )?;
        let joints = identify::joints(&prior, &samples, &settings)?;
        report_joints(&mut report, &joints)?;
        eprint!("{report}");
        report.clear();
        let rod = joints_rod(&prior, has_prior, &joints, &mut kept_note)?;
        (rod, (Scheme::Chain, segments))
    } else {
        let mut bar = Progress::new(None, "{spinner} fitting: {msg} [{elapsed}]");
        let mut on_progress = |p: identify::Progress| {
            bar.tick(
                p.evaluations as u64,
                format!("{} evaluations of {} samples, cost {:.3e}", p.evaluations, n, p.cost),
            );
        };
        let (fit, discretisation) = match from {
            From::Shape => {
                let samples = rec.shape_samples(&bias)?;
                let segments = samples[0].shape.segments();
                let linear = identify::profile_from_shapes(&prior, &samples, model, &settings)?;
                if scheme == Scheme::Chain {
                    writeln!(
                        report,
                        "rodshape: {n} samples from {source}: full shapes, {segments} segments; model {model}; linear fit, chain convention (exact for a chain of {segments} links)"
                    )?;
                    (linear, (Scheme::Chain, segments))
                } else {
                    writeln!(
                        report,
                        "rodshape: {n} samples from {source}: full shapes, {segments} segments; model {model}; Levenberg-Marquardt over the rk4 map, started from the linear chain fit"
                    )?;
                    if let Ok((start, _)) = linear.apply_to(&prior, true) {
                        prior = start;
                    }
                    let fit = identify::profile_by_forward_fit(
                        &prior,
                        Observations::Shapes(&samples),
                        model,
                        &settings,
                        &mut on_progress,
                    )?;
                    (fit, (Scheme::Rk4, settings.segments.div_ceil(segments) * segments))
                }
            }
            From::Tip => {
                let samples = rec.tip_samples(&bias)?;
                let obs = Observations::Tips(&samples);
                if !has_prior {
                    let guess = identify::rough_stiffness(&prior, &obs)
                        .context("the tips show no deflection: nothing to identify from")?;
                    prior = with_uniform_guess(&prior, guess)?;
                }
                let orientation = if samples.iter().all(|s| s.rotation.is_some()) {
                    "with orientation"
                } else {
                    "positions only"
                };
                writeln!(
                    report,
                    "rodshape: {n} samples from {source}: tip poses ({orientation}); model {model}; Levenberg-Marquardt over the rk4 map ({} steps)",
                    settings.segments
                )?;
                let fit = identify::profile_by_forward_fit(&prior, obs, model, &settings, &mut on_progress)?;
                (fit, (Scheme::Rk4, settings.segments))
            }
            From::Markers => {
                let (arc_lengths, samples) = rec.marker_samples(&bias)?;
                let obs = Observations::Markers {
                    arc_lengths: &arc_lengths,
                    samples: &samples,
                };
                if !has_prior {
                    let guess = identify::rough_stiffness(&prior, &obs)
                        .context("the markers show no deflection: nothing to identify from")?;
                    prior = with_uniform_guess(&prior, guess)?;
                }
                writeln!(
                    report,
                    "rodshape: {n} samples from {source}: {} markers; model {model}; Levenberg-Marquardt over the rk4 map ({} steps)",
                    arc_lengths.len(),
                    settings.segments
                )?;
                let fit = identify::profile_by_forward_fit(&prior, obs, model, &settings, &mut on_progress)?;
                (fit, (Scheme::Rk4, settings.segments))
            }
        };
        bar.finish();
        report_fit(&mut report, &fit)?;
        // The report first: if no rod can be built, it says why.
        eprint!("{report}");
        report.clear();
        // Without a rod file only twist from positions (never identifiable there) falls back
        // to the starting guess; anything else not identified is an error.
        let twist_by_design = Component::ALL.iter().all(|c| {
            fit.component(*c).profile(fit.model).is_some()
                || (*c == Component::Twist
                    && fit.component(*c).parameters.iter().all(|e| {
                        matches!(
                            e,
                            StiffnessEstimate::NotIdentifiable(identify::NotIdentifiable::NoOrientation)
                        )
                    }))
        });
        let (rod, kept) = fit
            .apply_to(&prior, has_prior || twist_by_design)
            .map_err(|e| anyhow::anyhow!("{e}; give --rod FILE to keep its value for what the data do not identify"))?;
        for c in kept {
            let source = if has_prior {
                "the --rod file"
            } else {
                "the starting guess"
            };
            writeln!(
                kept_note,
                "# {} is NOT identified from this recording: kept from {source}.",
                c.name()
            )?;
        }
        if let Some(StiffnessEstimate::NotIdentifiable(reason)) = &fit.stretch {
            let kept = if prior.stiffness.stretch.is_some() {
                "kept from the --rod file"
            } else {
                "the rod stays inextensible"
            };
            writeln!(
                kept_note,
                "# stretch is NOT identified from this recording ({reason}; load the rod along its axis): {kept}."
            )?;
        }
        (rod, discretisation)
    };
    eprint!("{report}");
    if !kept_note.is_empty() {
        eprint!("rodshape: warning:\n{}", kept_note.replace("# ", "  "));
    }
    let mut rod = rod;
    rod.discretisation = Some(Discretisation {
        scheme: Some(discretisation.0),
        segments: Some(discretisation.1),
    });
    let mut text = format!(
        "# Calibrated by `rodshape calibrate stiffness` from {source} ({n} samples, model {}).\n# Uncertainties and residuals: see the command's report.\n{}{kept_note}",
        match args.model {
            Model::PerJoint => "per-joint".to_string(),
            _ => model.to_string(),
        },
        match &rod.stiffness.covariance {
            Some(_) => format!(
                "# stiffness.covariance: the covariance of the stiffness values {:?}, (N·m²)², from the fit's\n\
                 # cluster-robust standard errors (rows of zeros: not identified, held exact).\n",
                rod.stiffness_parameter_names()
            ),
            None => String::new(),
        }
    );
    text.push_str(&rod.to_toml_string());
    write_out(args.out.as_deref(), &text, "rod file")
}

fn fmt_estimate(e: &StiffnessEstimate) -> String {
    match e {
        StiffnessEstimate::Identified { value, std_error } => match std_error {
            Some(se) => format!("{value:>12.6}  ± {se:.2e}  ({:.2}%)", 100.0 * se / value),
            None => format!("{value:>12.6}  (one sample: no std error)"),
        },
        StiffnessEstimate::NotIdentifiable(reason) => format!("{reason}"),
    }
}

fn report_fit(out: &mut String, fit: &ProfileFit) -> anyhow::Result<()> {
    writeln!(out, "stiffness (N·m²), value ± standard error:")?;
    for c in Component::ALL {
        let cf = fit.component(c);
        for (j, e) in cf.parameters.iter().enumerate() {
            let at = match fit.model {
                ProfileModel::Uniform => String::new(),
                _ => format!(" at s/L = {:.3}", fit.model.station(j)),
            };
            writeln!(out, "  {:<7}{at:<14} {}", c.name(), fmt_estimate(e))?;
        }
    }
    if let Some(e) = &fit.stretch {
        writeln!(out, "stretch (N), value ± standard error:")?;
        writeln!(out, "  {:<21} {}", "stretch", fmt_estimate(e))?;
    }
    let cond: Vec<String> = Component::ALL
        .iter()
        .map(|c| match fit.component(*c).condition_number {
            Some(k) => format!("{} {k:.3}", c.name()),
            None => format!("{} -", c.name()),
        })
        .collect();
    writeln!(
        out,
        "condition number (column-scaled): {}; all together {}",
        cond.join(", "),
        fit.condition_number.map_or("-".into(), |k| format!("{k:.3}"))
    )?;
    let r = &fit.residuals;
    let mut parts = Vec::new();
    if let Some(m) = r.rms_moment {
        parts.push(format!("joint moment RMS {m:.3e} N·m"));
    }
    if let (Some(a), Some(b)) = (r.rms_position, r.max_position) {
        parts.push(format!("position RMS {a:.3e} m, max {b:.3e} m"));
    }
    if let (Some(a), Some(b)) = (r.rms_rotation, r.max_rotation) {
        parts.push(format!("orientation RMS {a:.3e} rad, max {b:.3e} rad"));
    }
    writeln!(out, "residuals: {}", parts.join("; "))?;
    if fit.evaluations > 0 {
        writeln!(
            out,
            "fit: {} forward evaluations of the sample set, {}",
            fit.evaluations,
            if fit.converged {
                "converged"
            } else {
                "NOT converged (evaluation budget spent)"
            }
        )?;
    }
    if !fit.rejected.is_empty() {
        writeln!(out, "outliers rejected (sample indices): {:?}", fit.rejected)?;
    }
    Ok(())
}

fn report_joints(out: &mut String, joints: &[JointEstimate]) -> anyhow::Result<()> {
    writeln!(out, "per-joint stiffness k = k_d l (N·m²), value ± standard error:")?;
    writeln!(
        out,
        "  {:>5} {:>8}  {:<36} {:<36} {:<36}",
        "joint", "s (m)", "twist", "bend_y", "bend_z"
    )?;
    for j in joints {
        let cells: Vec<String> = j
            .stiffness
            .iter()
            .map(|e| match e {
                StiffnessEstimate::Identified { value, std_error } => match std_error {
                    Some(se) => format!("{value:.6} ± {se:.2e}"),
                    None => format!("{value:.6}"),
                },
                StiffnessEstimate::NotIdentifiable(_) => "not identifiable".into(),
            })
            .collect();
        writeln!(
            out,
            "  {:>5} {:>8.4}  {:<36} {:<36} {:<36}",
            j.joint, j.arc_length, cells[0], cells[1], cells[2]
        )?;
    }
    for j in joints {
        for (c, e) in Component::ALL.iter().zip(&j.stiffness) {
            if let StiffnessEstimate::NotIdentifiable(reason) = e {
                writeln!(out, "  joint {} {}: {reason}", j.joint, c.name())?;
                return Ok(()); // one example is enough; the table shows the rest
            }
        }
    }
    Ok(())
}

/// The rod of a per-joint fit: stations at the joints `s_i = i L/n` and the tip (the tip
/// station repeats the last joint; the chain never samples it), so that the chain with
/// `n` links has exactly the identified springs.
fn joints_rod(prior: &Rod, has_prior: bool, joints: &[JointEstimate], note: &mut String) -> anyhow::Result<Rod> {
    let mut profiles = Vec::new();
    for c in Component::ALL {
        let values: Option<Vec<f64>> = joints.iter().map(|j| j.stiffness[c.index()].value()).collect();
        match values {
            Some(mut v) => {
                v.push(*v.last().expect("at least one joint"));
                profiles.push(Profile::Stations(v));
            }
            None if has_prior => {
                writeln!(
                    note,
                    "# {} is NOT identified at every joint: kept from the --rod file.",
                    c.name()
                )?;
                let k = &prior.stiffness;
                profiles.push(match c {
                    Component::Twist => k.twist.clone(),
                    Component::BendY => k.bend_y.clone(),
                    Component::BendZ => k.bend_z.clone(),
                });
            }
            None => bail!(
                "{} is not identifiable at every joint from this recording (see the table); give --rod FILE to keep its value, or use --model uniform/taper",
                c.name()
            ),
        }
    }
    let [t, y, z]: [Profile; 3] = profiles.try_into().expect("three components");
    let rod = prior.clone().with_stiffness(t, y, z)?;
    // The covariance of the station values: each joint's variance (the joints are
    // separate fits), the tip station the last joint's copy (fully correlated with it);
    // zero for a component kept from the prior.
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
        if let Some(se) = b[b.len() - 1] {
            cov[last][last - 1] = se * se;
            cov[last - 1][last] = se * se;
        }
        start += b.len();
    }
    Ok(rod.with_stiffness_covariance(Some(cov))?)
}
