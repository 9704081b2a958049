//! `rodshape calibrate simulate`: a simulated recording from a rod file with a known stiffness
//! (and, for a rod with `[[actuator]]` tables, known gains: random actuation per sample).

use super::*;

#[derive(Args, Debug)]
pub(super) struct SimulateArgs {
    /// Rod file with the true stiffness.
    #[arg(long)]
    rod: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 40)]
    samples: usize,
    /// Scheme of the forward map.
    #[arg(long, default_value = "rk4", value_parser = crate::cli::scheme_parser())]
    scheme: Scheme,
    /// Segments of the recorded shapes.
    #[arg(long, default_value_t = 32)]
    segments: usize,
    /// Number of markers, evenly spaced, the last at the tip.
    #[arg(long, default_value_t = 4)]
    markers: usize,
    /// Wrench noise, relative to the full scale of each component (0.005 = 0.5%).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Constant sensor bias added to every recorded wrench, fx,fy,fz,mx,my,mz: N and N·m,
    /// base frame (the convention below).
    #[arg(long, allow_hyphen_values = true)]
    bias: Option<rodshape::BaseWrench>,
    /// Record the unloaded rod (no tip load: the true wrench is zero, or the weight's for a
    /// rod with `[gravity]`): a no-load segment for `calibrate tare`.
    #[arg(long)]
    unloaded: bool,
    /// A rod with `[[actuator]]` tables: the actuators given random values per sample, by
    /// name, comma-separated (the others are held at 0) [default: every one].
    #[arg(long, value_delimiter = ',')]
    actuate: Option<Vec<String>>,
    /// What each sample records besides its wrench (and actuation), comma-separated
    /// [default: shape,tip,markers].
    #[arg(long, value_enum, value_delimiter = ',')]
    record: Option<Vec<super::stiffness::From>>,
    /// Noise of the recorded actuation values, relative to each actuator's full scale (a
    /// recorded tension below 0 is recorded as 0).
    #[arg(long, default_value_t = 0.0)]
    actuation_noise: f64,
    /// Seed of the noise and of the wrenches.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the recording here [default: stdout].
    #[arg(long)]
    out: Option<PathBuf>,
}

pub(super) fn run(args: SimulateArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        crate::cli::refuse_input_as_output("--out", out, &[("--rod", Some(args.rod.as_path()))])?;
    }
    let rod = crate::cli::read_rod(&args.rod)?;
    check_args(&args, &rod)?;
    let mut rng = rodshape::rng::Rng::new(args.seed);

    // Full scale: forces up to 1.5 k/L^2, moments up to 0.5 k/L (bending of order L/2).
    let k = rod.stiffness_at(0.0);
    let kb = 0.5 * (k.y + k.z);
    let l = rod.length;
    let full = [1.5 * kb / (l * l), 0.5 * kb / l];
    // The unloaded rod still carries its weight: its base wrench is the weight's.
    let unloaded = if args.unloaded {
        weight_wrench(&rod, rod.default_gravity())?
    } else {
        rodshape::BaseWrench::ZERO
    };
    let true_wrenches: Vec<rodshape::BaseWrench> = (0..args.samples)
        .map(|_| {
            let a: [f64; 6] = std::array::from_fn(|i| full[i / 3] * rng.between(-1.0, 1.0));
            if args.unloaded {
                unloaded
            } else {
                rodshape::BaseWrench::from_array(a)
            }
        })
        .collect();
    let actuation_full = actuation_full_scale(&rod, args.actuate.as_deref())?;
    let true_actuation: Vec<Vec<f64>> = (0..args.samples)
        .map(|_| actuation_full.iter().map(|f| f * rng.between(0.0, 1.0)).collect())
        .collect();
    let bias = args.bias.map(|b| b.to_array()).unwrap_or([0.0; 6]);
    let mut est = Estimator::new(&rod, args.scheme, args.segments)?;
    let mut shape = est.new_shape();
    let marker_s: Vec<f64> = (1..=args.markers).map(|i| l * i as f64 / args.markers as f64).collect();
    let mut rec = Recording {
        header: recording::Header {
            rodshape_recording: recording::VERSION,
            length: Some(l),
            marker_s: Some(marker_s.clone()),
            source: Some(source(&args, &rod)),
        },
        ..Recording::default()
    };
    let mut markers = Vec::new();
    let records = |what| args.record.as_ref().is_none_or(|r| r.contains(&what));
    use super::stiffness::From;
    for (i, (w, act)) in true_wrenches.iter().zip(&true_actuation).enumerate() {
        let actuation = if rod.actuators.is_empty() {
            est.estimate(w, &mut shape)?;
            None
        } else {
            est.estimate_actuated(w, None, act, &mut shape)?;
            Some(recorded_actuation(
                &rod,
                act,
                &actuation_full,
                args.actuation_noise,
                &mut rng,
            ))
        };
        identify::interpolate_positions(&shape, l, &marker_s, &mut markers);
        let recorded: [f64; 6] =
            std::array::from_fn(|c| w.to_array()[c] + bias[c] + args.noise * full[c / 3] * rng.normal());
        rec.samples.push(recording::Sample {
            t: Some(i as f64 * 0.01),
            wrench: recorded,
            positions: records(From::Shape).then(|| shape.positions.iter().map(|p| p.to_array()).collect()),
            rotations: records(From::Shape)
                .then(|| shape.rotations.iter().map(|r| r.transpose().to_cols_array()).collect()),
            tip: records(From::Tip).then(|| recording::Tip {
                position: shape.tip().to_array(),
                rotation: Some(recording::Rotation::from_matrix(&shape.tip_rotation())),
            }),
            markers: records(From::Markers).then(|| markers.iter().map(|p| p.to_array()).collect()),
            weight: None,
            actuation,
        });
    }
    eprintln!(
        "rodshape: {} samples of {} ({}, {} segments, {} markers), wrench noise {} of full scale ({:.3} N, {:.3} N·m)",
        args.samples,
        args.rod.display(),
        args.scheme,
        args.segments,
        args.markers,
        args.noise,
        full[0],
        full[1]
    );
    write_out(args.out.as_deref(), &rec.to_jsonl(), "recording")
}

/// The counts and noise levels of the command line, checked against the rod.
fn check_args(args: &SimulateArgs, rod: &rodshape::Rod) -> anyhow::Result<()> {
    if args.samples == 0 || args.markers == 0 {
        bail!("--samples and --markers must be 1 or more");
    }
    for (flag, v) in [("--noise", args.noise), ("--actuation-noise", args.actuation_noise)] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{flag} {v}: must be a finite fraction of full scale, 0 or more");
        }
    }
    if rod.actuators.is_empty() && (args.actuate.is_some() || args.actuation_noise > 0.0) {
        bail!(
            "--actuate and --actuation-noise need a rod with [[actuator]] tables; {} has none",
            args.rod.display()
        );
    }
    Ok(())
}

/// The recording header's `source`: what simulated it, with which noise and seed.
fn source(args: &SimulateArgs, rod: &rodshape::Rod) -> String {
    format!(
        "rodshape calibrate simulate: {} ({}, {} segments), noise {} of full scale{}, seed {}",
        args.rod.display(),
        args.scheme,
        args.segments,
        args.noise,
        if rod.actuators.is_empty() {
            String::new()
        } else {
            format!(", actuation noise {} of full scale", args.actuation_noise)
        },
        args.seed
    )
}

/// Each actuator's full scale: a tendon's tension, a chamber's value, that bends the rod
/// by about half a radian over its length (`tau |r| / k = 0.5 / L`, `|c| v = 0.5 / L`);
/// 0 for an actuator `--actuate` leaves out.
fn actuation_full_scale(rod: &Rod, actuate: Option<&[String]>) -> anyhow::Result<Vec<f64>> {
    let names: Vec<String> = (0..rod.actuators.len()).map(|i| rod.actuator_name(i)).collect();
    if let Some(unknown) = actuate.and_then(|a| a.iter().find(|n| !names.contains(n))) {
        bail!(
            "--actuate: the rod has no actuator {unknown:?} (its actuators: {})",
            names.join(", ")
        );
    }
    let k = rod.stiffness_at(0.0);
    let kb = 0.5 * (k.y + k.z);
    let bend = 0.5 / rod.length;
    Ok(rod
        .actuators
        .iter()
        .zip(&names)
        .map(|(a, name)| {
            if actuate.is_some_and(|list| !list.contains(name)) {
                return 0.0;
            }
            let gain = match a.kind {
                rodshape::rod::ActuatorKind::Tendon => a.offset_vector().length() / kb,
                rodshape::rod::ActuatorKind::Chamber => a
                    .curvature
                    .unwrap_or([0.0; 3])
                    .iter()
                    .map(|c| c * c)
                    .sum::<f64>()
                    .sqrt(),
            };
            if gain > 0.0 { bend / gain } else { 1.0 }
        })
        .collect())
}

/// The actuation values as recorded: the true ones with noise (`noise` of each full
/// scale), a tension never below 0.
fn recorded_actuation(rod: &Rod, truth: &[f64], full: &[f64], noise: f64, rng: &mut rodshape::rng::Rng) -> Vec<f64> {
    truth
        .iter()
        .zip(full)
        .zip(&rod.actuators)
        .map(|((v, f), a)| {
            let recorded = v + noise * f * rng.normal();
            match a.kind {
                rodshape::rod::ActuatorKind::Tendon => recorded.max(0.0),
                rodshape::rod::ActuatorKind::Chamber => recorded,
            }
        })
        .collect()
}
