//! The smallest use of the library: a rod from TOML text, an estimator, one
//! estimate from a base wrench, the tip printed.
//!
//!     cargo run --example estimate
//!
//! Units and signs: `docs/MODEL.md` (SI; base frame with x along the base tangent;
//! the wrench is what the rod applies to its base, moment about the base point).

use rodshape::{BaseWrench, Estimator, Rod, Scheme};

/// A 1 m rod, the rod-file format of `calib/README.md`.
const ROD: &str = r#"
length = 1.0          # m
[stiffness]           # N·m²
twist  = 0.7
bend_y = 1.0
bend_z = 1.0
"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rod = Rod::from_toml_str(ROD)?;
    // Built once (it precomputes the law at its sample points); estimate() then
    // allocates nothing and can run per sample.
    let mut estimator = Estimator::new(&rod, Scheme::Rk4, 16)?;
    let mut shape = estimator.new_shape();

    // A base wrench: f = (0, 1, 0) N, m = (0, 0, 1) N·m, about what a 1 N push on
    // the tip along +y gives (for a tip at x = L it would be exactly m = L e_x x f).
    let wrench = BaseWrench::from_array([0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    estimator.estimate(&wrench, &mut shape)?;

    let tip = shape.tip();
    println!(
        "{} with {} steps: tip at ({:.6}, {:.6}, {:.6}) m, {} points",
        estimator.scheme(),
        estimator.segments(),
        tip.x,
        tip.y,
        tip.z,
        shape.positions.len()
    );
    let tangent = shape.tip_rotation().x_axis;
    println!("tip tangent ({:.6}, {:.6}, {:.6})", tangent.x, tangent.y, tangent.z);
    Ok(())
}
