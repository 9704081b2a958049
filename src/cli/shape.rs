//! `rodshape shape`: one wrench in, one shape out.

use std::io::Write;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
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
    /// Scheme: chain, chain-exact, chain-mid or rk4 [default: the rod file's, else rk4].
    #[arg(long)]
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
    let mut estimator = Estimator::new(&rod, scheme, segments)?;
    let mut shape = estimator.new_shape();
    estimator.estimate(&args.wrench, &mut shape)?;
    let diagnostics = estimator.diagnostics();
    if scheme == Scheme::ChainExact && !diagnostics.corrector_converged() {
        eprintln!(
            "rodshape: warning: the chain-exact corrector left a joint residual of {:.1e} (near an Euler-joint singularity?)",
            diagnostics.max_joint_residual
        );
    }
    if let Some(path) = &args.svg {
        let title = format!(
            "rodshape: {scheme}/{segments}, wrench [{}] (N, N·m); base black, tip red",
            args.wrench.to_array().map(|v| format!("{v}")).join(", ")
        );
        super::svg::write_shape_svg(path, &shape.positions, &title)?;
        eprintln!("rodshape: wrote {}", path.display());
    }
    let mut stdout = std::io::stdout().lock();
    let rows = |m: glam::DMat3| m.transpose().to_cols_array();
    match args.format {
        Format::Json => {
            let tip_rotation = shape.tip_rotation().transpose();
            let doc = json!({
                "scheme": scheme.name(),
                "segments": segments,
                "length": rod.length,
                "positions": shape.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
                "rotations": shape.rotations.iter().map(|r| rows(*r)).collect::<Vec<_>>(),
                "tip": {
                    "position": shape.tip().to_array(),
                    "rotation": [tip_rotation.x_axis.to_array(), tip_rotation.y_axis.to_array(), tip_rotation.z_axis.to_array()],
                },
            });
            writeln!(stdout, "{doc}")?;
        }
        Format::Csv => {
            writeln!(stdout, "i,s,x,y,z,r00,r01,r02,r10,r11,r12,r20,r21,r22")?;
            let l = rod.length / segments as f64;
            for (i, (p, r)) in shape.positions.iter().zip(&shape.rotations).enumerate() {
                write!(stdout, "{i},{},{},{},{}", l * i as f64, p.x, p.y, p.z)?;
                for v in rows(*r) {
                    write!(stdout, ",{v}")?;
                }
                writeln!(stdout)?;
            }
        }
    }
    Ok(())
}

/// The flag's value, else the rod file's, else the default, with where it came from.
fn pick<T>(flag: Option<T>, file: Option<T>, default: T) -> (T, &'static str) {
    match (flag, file) {
        (Some(v), _) => (v, "from the command line"),
        (None, Some(v)) => (v, "from the rod file's [discretisation]"),
        (None, None) => (default, "default"),
    }
}
