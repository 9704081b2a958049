//! Stiffness from shapes, the inverse problem (`calib/IDENTIFICATION.md`): tip poses
//! of a rod of unknown stiffness under known base wrenches, fitted by
//! Levenberg-Marquardt over the `rk4` forward map, starting from a wrong guess.
//!
//!     cargo run --release --example identify
//!
//! The "measurements" here are made with the high-accuracy reference integrator on
//! a rod whose stiffness the fit is not told; a real calibration reads them from a
//! recording (`rodshape calibrate stiffness`).

use rodshape::identify::{
    Component, IdentifySettings, Observations, ProfileModel, StiffnessEstimate, TipSample, profile_by_forward_fit,
};
use rodshape::reference::{DEFAULT_TOLERANCE, reference_shape};
use rodshape::{BaseWrench, Rod};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let truth = Rod::uniform(1.0, [0.7, 1.0, 1.5])?;
    // Loads that bend both ways and twist (twist needs the tip's frame).
    let wrenches = [
        [0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 1.0, 0.0, -1.0, 0.0],
        [0.0, 0.5, 0.5, 0.3, -0.5, 0.5],
        [0.2, -0.5, 0.3, -0.4, 0.2, 0.6],
    ];
    let mut samples = Vec::new();
    for w in wrenches {
        let wrench = BaseWrench::from_array(w);
        let (shape, _) = reference_shape(&truth, &wrench, 8, DEFAULT_TOLERANCE)?;
        samples.push(TipSample {
            wrench,
            position: shape.tip(),
            rotation: Some(shape.tip_rotation()),
            weight: 1.0,
        });
    }

    // The fit starts from the prior's stiffness: 1 N·m² everywhere.
    let prior = Rod::uniform(1.0, [1.0, 1.0, 1.0])?;
    let settings = IdentifySettings::default();
    let fit = profile_by_forward_fit(
        &prior,
        Observations::Tips(&samples),
        ProfileModel::Uniform,
        &settings,
        &mut |_| {},
    )?;

    println!(
        "{} samples, {} forward-map evaluations, converged: {}",
        fit.samples, fit.evaluations, fit.converged
    );
    for c in Component::ALL {
        match &fit.component(c).parameters[0] {
            StiffnessEstimate::Identified { value, std_error } => {
                let se = std_error.map_or("none".to_owned(), |e| format!("{e:.1e}"));
                println!("{:7} {value:.6} N·m² (standard error {se})", c.name())
            }
            StiffnessEstimate::NotIdentifiable(why) => println!("{:7} not identifiable: {why}", c.name()),
        }
    }
    println!("(true: twist 0.7, bend_y 1.0, bend_z 1.5)");
    Ok(())
}
