//! `rodshape calibrate check`: how well a rod file explains a recording.

use super::*;

#[derive(Args, Debug)]
pub(super) struct CheckArgs {
    /// Rod file to check.
    #[arg(long)]
    rod: PathBuf,
    /// Recording (JSON lines) with shapes, tip poses or markers (and, for a rod with
    /// `[[actuator]]` tables, each sample's `actuation`).
    #[arg(long)]
    recording: PathBuf,
    /// Scheme [default: the rod file's, else rk4].
    #[arg(long, value_parser = crate::cli::scheme_parser())]
    scheme: Option<Scheme>,
    /// Segments [default: the rod file's, else the recorded shapes', else 32].
    #[arg(long)]
    segments: Option<usize>,
    /// Tare file: its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
}

pub(super) fn run(args: CheckArgs) -> anyhow::Result<()> {
    let rod = crate::cli::read_rod(&args.rod)?;
    let rec = read_recording(&args.recording)?;
    let bias = read_tare(args.tare.as_deref())?;
    let file = rod.discretisation.unwrap_or_default();
    let recorded_segments = rec.shape(0)?.map(|s| s.segments());
    let scheme = args.scheme.or(file.scheme).unwrap_or(Scheme::Rk4);
    let segments = args.segments.or(file.segments).or(recorded_segments).unwrap_or(32);
    let residuals = predicted_residuals(&rod, &rec, &bias, scheme, segments)?;
    let n = rec.samples.len();
    println!(
        "rodshape: {} explains {} ({n} samples) with {scheme}, {segments} segments:",
        args.rod.display(),
        args.recording.display()
    );
    print_residuals(&residuals, rod.length);
    Ok(())
}

/// Each sample's residual: the shape the rod predicts from its wrench (less the tare's
/// `bias`) against what was measured (shape, tip pose, markers), with a progress bar.
fn predicted_residuals(
    rod: &Rod,
    rec: &Recording,
    bias: &[f64; 6],
    scheme: Scheme,
    segments: usize,
) -> anyhow::Result<Vec<identify::SampleResidual>> {
    let marker_s = rec.header.marker_s.clone();
    let mut est = Estimator::new(rod, scheme, segments)?;
    let mut predicted = est.new_shape();
    let n = rec.samples.len();
    let mut bar = Progress::new(Some(n as u64), "{bar:40} {pos}/{len} samples [{elapsed}]");
    let mut residuals = Vec::with_capacity(n);
    // A rod with actuators is predicted with each sample's actuation values (which it needs).
    let actuation = if rod.actuators.is_empty() {
        None
    } else {
        Some(rec.actuation(rod.actuators.len())?)
    };
    for i in 0..n {
        let wrench = rec.wrench(i, bias);
        match &actuation {
            Some(a) => est.estimate_actuated(&wrench, None, &a[i], &mut predicted),
            None => est.estimate(&wrench, &mut predicted),
        }
        .with_context(|| format!("line {}", rec.lines[i]))?;
        let shape = rec.shape(i)?;
        let sample = &rec.samples[i];
        let markers = sample_markers(rec, i, marker_s.as_deref())?;
        let measured = Measured {
            shape: shape.as_ref(),
            tip_position: sample.tip.as_ref().map(|t| glam::DVec3::from_array(t.position)),
            tip_rotation: sample
                .tip
                .as_ref()
                .and_then(|t| t.rotation.as_ref().map(|r| r.matrix())),
            markers: markers.as_deref().zip(marker_s.as_deref()).map(|(m, s)| (s, m)),
        };
        residuals.push(identify::sample_residual(&predicted, rod.length, &measured));
        bar.tick(i as u64 + 1, String::new());
    }
    bar.finish();
    Ok(residuals)
}

/// Sample `i`'s markers, as many as the header's arc lengths `marker_s` (which they need).
fn sample_markers(rec: &Recording, i: usize, marker_s: Option<&[f64]>) -> anyhow::Result<Option<Vec<glam::DVec3>>> {
    let markers: Option<Vec<glam::DVec3>> = rec.samples[i]
        .markers
        .as_ref()
        .map(|m| m.iter().map(|p| glam::DVec3::from_array(*p)).collect());
    if let Some(m) = &markers {
        let s = marker_s.context("markers need the header's \"marker_s\"")?;
        if s.len() != m.len() {
            bail!(
                "line {}: {} markers, the header's marker_s has {}",
                rec.lines[i],
                m.len(),
                s.len()
            );
        }
    }
    Ok(markers)
}

/// The table of the residuals on stdout: per kind, its RMS, max and worst sample (and the
/// RMS as a fraction of the length `l` for a position); a kind no sample has is left out.
fn print_residuals(residuals: &[identify::SampleResidual], l: f64) {
    let rows: [(&str, &str, Vec<Option<f64>>, f64); 7] = [
        (
            "tip position",
            "m",
            residuals.iter().map(|r| r.tip_position).collect(),
            l,
        ),
        (
            "tip orientation",
            "rad",
            residuals.iter().map(|r| r.tip_rotation).collect(),
            0.0,
        ),
        (
            "shape position RMS",
            "m",
            residuals.iter().map(|r| r.shape_rms).collect(),
            l,
        ),
        (
            "shape position max",
            "m",
            residuals.iter().map(|r| r.shape_max).collect(),
            l,
        ),
        (
            "shape frame max",
            "rad",
            residuals.iter().map(|r| r.shape_rotation_max).collect(),
            0.0,
        ),
        (
            "marker position RMS",
            "m",
            residuals.iter().map(|r| r.markers_rms).collect(),
            l,
        ),
        (
            "marker position max",
            "m",
            residuals.iter().map(|r| r.markers_max).collect(),
            l,
        ),
    ];
    println!(
        "  {:<20} {:>11} {:>11} {:>12}",
        "residual", "RMS", "max", "worst sample"
    );
    for (name, unit, values, length) in rows {
        if let Some(s) = identify::summarise(values) {
            let rel = if length > 0.0 {
                format!("  (RMS {:.2e} L)", s.rms / length)
            } else {
                String::new()
            };
            println!(
                "  {:<20} {:>9.3e} {unit:<3} {:>9.3e} {unit:<3} {:>6}{rel}",
                name, s.rms, s.max, s.worst_sample
            );
        }
    }
}
