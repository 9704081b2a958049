//! `rodshape calibrate simulate`: a simulated recording from a rod file with a known stiffness.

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
    if args.samples == 0 || args.markers == 0 {
        bail!("--samples and --markers must be 1 or more");
    }
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        bail!(
            "--noise {}: must be a finite fraction of full scale, 0 or more",
            args.noise
        );
    }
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
    let bias = args.bias.map(|b| b.to_array()).unwrap_or([0.0; 6]);
    let mut est = Estimator::new(&rod, args.scheme, args.segments)?;
    let mut shape = est.new_shape();
    let marker_s: Vec<f64> = (1..=args.markers).map(|i| l * i as f64 / args.markers as f64).collect();
    let mut rec = Recording {
        header: recording::Header {
            rodshape_recording: recording::VERSION,
            length: Some(l),
            marker_s: Some(marker_s.clone()),
            source: Some(format!(
                "rodshape calibrate simulate: {} ({}, {} segments), noise {} of full scale, seed {}",
                args.rod.display(),
                args.scheme,
                args.segments,
                args.noise,
                args.seed
            )),
        },
        ..Recording::default()
    };
    let mut markers = Vec::new();
    for (i, w) in true_wrenches.iter().enumerate() {
        est.estimate(w, &mut shape)?;
        identify::interpolate_positions(&shape, l, &marker_s, &mut markers);
        let recorded: [f64; 6] =
            std::array::from_fn(|c| w.to_array()[c] + bias[c] + args.noise * full[c / 3] * rng.normal());
        rec.samples.push(recording::Sample {
            t: Some(i as f64 * 0.01),
            wrench: recorded,
            positions: Some(shape.positions.iter().map(|p| p.to_array()).collect()),
            rotations: Some(shape.rotations.iter().map(|r| r.transpose().to_cols_array()).collect()),
            tip: Some(recording::Tip {
                position: shape.tip().to_array(),
                rotation: Some(recording::Rotation::from_matrix(&shape.tip_rotation())),
            }),
            markers: Some(markers.iter().map(|p| p.to_array()).collect()),
            weight: None,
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
