//! identify(simulate(k)) gives back k: from full shapes, tip poses and markers, for
//! uniform and tapered rods, with and without 0.5% sensor noise; and data that cannot
//! identify a component say so, never inf or NaN.
//!
//! Data come from the library's forward map (`chain` or `rk4`); the recorded wrench
//! carries the noise (seeded RNG), the geometry is the true one. Run with
//! `--nocapture` to see the recovered values, standard errors and condition numbers.

use glam::DVec3;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rodshape::identify::{
    self, Component, IdentifySettings, MarkerSample, NotIdentifiable, Observations, ProfileFit, ProfileModel,
    ShapeSample, StiffnessEstimate, TipSample,
};
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

const NOISE: f64 = 0.005;

fn uniform_rod() -> Rod {
    Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap()
}

fn tapered_rod() -> Rod {
    uniform_rod()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 0.5]),
            Profile::Stations(vec![3.0, 1.0]),
        )
        .unwrap()
}

fn gaussian(rng: &mut Xoshiro256PlusPlus) -> f64 {
    // Box-Muller.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Random 3-D wrenches that bend a unit rod by up to about half its length.
fn wrenches(count: usize, scale: f64, seed: u64) -> Vec<BaseWrench> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut a = [0.0; 6];
            for (i, v) in a.iter_mut().enumerate() {
                let range = if i < 3 { 1.5 } else { 0.5 };
                *v = scale * range * (2.0 * rng.random::<f64>() - 1.0);
            }
            BaseWrench::from_array(a)
        })
        .collect()
}

/// The wrenches a sensor with `relative` noise (of the full scale, per component) reports.
fn noisy(ws: &[BaseWrench], relative: f64, seed: u64) -> Vec<BaseWrench> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let full_force = ws.iter().map(|w| w.force.abs().max_element()).fold(0.0, f64::max);
    let full_moment = ws.iter().map(|w| w.moment.abs().max_element()).fold(0.0, f64::max);
    ws.iter()
        .map(|w| {
            let mut a = w.to_array();
            for (i, v) in a.iter_mut().enumerate() {
                let full = if i < 3 { full_force } else { full_moment };
                *v += relative * full * gaussian(&mut rng);
            }
            BaseWrench::from_array(a)
        })
        .collect()
}

fn shapes(rod: &Rod, scheme: Scheme, n: usize, true_w: &[BaseWrench], recorded: &[BaseWrench]) -> Vec<ShapeSample> {
    let mut est = Estimator::new(rod, scheme, n).unwrap();
    true_w
        .iter()
        .zip(recorded)
        .map(|(w, r)| {
            let mut shape = est.new_shape();
            est.estimate(w, &mut shape).unwrap();
            ShapeSample {
                wrench: *r,
                shape,
                weight: 1.0,
            }
        })
        .collect()
}

fn tips(rod: &Rod, true_w: &[BaseWrench], recorded: &[BaseWrench], with_rotation: bool) -> Vec<TipSample> {
    shapes(rod, Scheme::Rk4, 64, true_w, recorded)
        .into_iter()
        .map(|s| TipSample {
            wrench: s.wrench,
            position: s.shape.tip(),
            rotation: with_rotation.then(|| s.shape.tip_rotation()),
            weight: 1.0,
        })
        .collect()
}

/// Markers at a quarter, half, three quarters and the tip (points of the 64-step map).
const MARKERS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];

fn markers(rod: &Rod, true_w: &[BaseWrench], recorded: &[BaseWrench]) -> Vec<MarkerSample> {
    shapes(rod, Scheme::Rk4, 64, true_w, recorded)
        .into_iter()
        .map(|s| MarkerSample {
            wrench: s.wrench,
            positions: MARKERS.iter().map(|u| s.shape.positions[(u * 64.0) as usize]).collect(),
            weight: 1.0,
        })
        .collect()
}

/// Every identified parameter within `sigmas` standard errors (plus `floor` relative, for
/// noise-free data whose standard errors are round-off) of the true profile.
fn assert_recovers(fit: &ProfileFit, truth: &Rod, components: &[Component], sigmas: f64, floor: f64, label: &str) {
    let k = &truth.stiffness;
    for &c in components {
        let profile = match c {
            Component::Twist => &k.twist,
            Component::BendY => &k.bend_y,
            Component::BendZ => &k.bend_z,
        };
        let want = fit.model.sample(profile);
        let got = &fit.component(c).parameters;
        for (j, (e, w)) in got.iter().zip(&want).enumerate() {
            let (Some(v), Some(se)) = (e.value(), e.std_error()) else {
                panic!("{label}: {}[{j}] not identified: {e:?}", c.name());
            };
            assert!(v.is_finite() && se.is_finite(), "{label}: {v} {se}");
            eprintln!(
                "{label}: {}[{j}] = {v:.6} (true {w}), std error {se:.2e}, error {:+.2e} = {:.2} sigma; cond {:.2}",
                c.name(),
                v - w,
                (v - w) / se,
                fit.component(c).condition_number.unwrap_or(f64::NAN)
            );
            assert!(
                (v - w).abs() <= sigmas * se + floor * w,
                "{label}: {}[{j}] = {v} vs {w}, std error {se:e}",
                c.name()
            );
        }
    }
}

fn not_identifiable(e: &StiffnessEstimate) -> bool {
    matches!(e, StiffnessEstimate::NotIdentifiable(_))
}

fn no_progress() -> impl FnMut(identify::Progress) {
    |_| {}
}

// ---------------------------------------------------------------- full shapes, linear

#[test]
fn chain_shapes_give_back_the_chains_stiffness_exactly() {
    let settings = IdentifySettings::default();
    for (rod, model, label) in [
        (uniform_rod(), ProfileModel::Uniform, "chain uniform"),
        (tapered_rod(), ProfileModel::Taper, "chain taper"),
    ] {
        let w = wrenches(12, 1.0, 1);
        let samples = shapes(&rod, Scheme::Chain, 16, &w, &w);
        let fit = identify::profile_from_shapes(&rod, &samples, model, &settings).unwrap();
        assert_recovers(&fit, &rod, &Component::ALL, 4.0, 1e-11, label);
        assert!(fit.residuals.rms_moment.unwrap() < 1e-12);
        // Per joint: k(s_i) at every joint.
        let joints = identify::joints(&rod, &samples, &settings).unwrap();
        for j in &joints {
            let want = rod.stiffness_at(j.arc_length);
            for c in Component::ALL {
                let v = j.stiffness[c.index()].value().unwrap();
                assert!(
                    (v - want[c.index()]).abs() < 1e-11 * want[c.index()],
                    "{label} joint {}",
                    j.joint
                );
            }
        }
    }
}

#[test]
fn chain_with_weight_and_intrinsic_curvature_exact() {
    let rod = uniform_rod()
        .with_gravity(0.3, DVec3::new(0.0, -2.0, -9.81))
        .unwrap()
        .with_intrinsic(Profile::Uniform(0.2), Profile::Uniform(0.5), Profile::Uniform(-0.4))
        .unwrap();
    let w = wrenches(10, 1.0, 2);
    let samples = shapes(&rod, Scheme::Chain, 20, &w, &w);
    let fit =
        identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &IdentifySettings::default()).unwrap();
    assert_recovers(&fit, &rod, &Component::ALL, 4.0, 1e-11, "chain weight+intrinsic");
}

#[test]
fn one_chain_shape_gives_each_joint() {
    let rod = tapered_rod();
    let w = BaseWrench::from_array([0.3, 1.0, -0.7, 0.2, 0.1, -0.3]);
    let sample = &shapes(&rod, Scheme::Chain, 10, &[w], &[w])[0];
    let joints = identify::joints_from_shape(&rod, sample, &IdentifySettings::default()).unwrap();
    assert_eq!(joints.len(), 10);
    for j in &joints {
        for c in Component::ALL {
            let e = &j.stiffness[c.index()];
            let want = rod.stiffness_at(j.arc_length)[c.index()];
            assert!((e.value().unwrap() - want).abs() < 1e-11 * want);
            assert_eq!(e.std_error(), None, "one shape gives no standard error");
        }
    }
}

#[test]
fn chain_shapes_with_noise_within_reported_error() {
    let settings = IdentifySettings::default();
    for (rod, model, label) in [
        (uniform_rod(), ProfileModel::Uniform, "chain uniform 0.5%"),
        (tapered_rod(), ProfileModel::Taper, "chain taper 0.5%"),
    ] {
        let w = wrenches(40, 1.0, 3);
        let samples = shapes(&rod, Scheme::Chain, 16, &w, &noisy(&w, NOISE, 4));
        let fit = identify::profile_from_shapes(&rod, &samples, model, &settings).unwrap();
        assert_recovers(&fit, &rod, &Component::ALL, 4.0, 0.0, label);
        eprintln!("{label}: condition number {:.2}", fit.condition_number.unwrap());
    }
}

/// The per-joint formula (docs/MODEL.md, identification) is first order on the continuous rod: a few
/// percent at n = 32, falling as 1/n. The forward fit removes it.
#[test]
fn continuous_rod_shapes_linear_first_order_forward_fit_exact() {
    let rod = uniform_rod();
    let settings = IdentifySettings::default();
    let w = wrenches(10, 1.0, 5);
    let mut previous = f64::INFINITY;
    for n in [16, 32, 64] {
        let samples = shapes(&rod, Scheme::Rk4, n, &w, &w);
        let fit = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &settings).unwrap();
        let worst = Component::ALL
            .iter()
            .map(|c| {
                let v = fit.component(*c).parameters[0].value().unwrap();
                let want = rod.stiffness_at(0.0)[c.index()];
                (v - want).abs() / want
            })
            .fold(0.0, f64::max);
        eprintln!("linear fit of rk4 shapes, n = {n}: worst relative error {worst:.2e}");
        assert!(
            worst < 0.1 && worst < previous * 0.7,
            "first order: {worst} after {previous}"
        );
        previous = worst;
    }
    let samples = shapes(&rod, Scheme::Rk4, 32, &w, &w);
    let start = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &settings).unwrap();
    let (prior, _) = start.apply_to(&rod, false).unwrap();
    let fit = identify::profile_by_forward_fit(
        &prior,
        Observations::Shapes(&samples),
        ProfileModel::Uniform,
        &settings,
        &mut no_progress(),
    )
    .unwrap();
    assert!(fit.converged);
    assert_recovers(&fit, &rod, &Component::ALL, 4.0, 1e-7, "forward fit of rk4 shapes");
}

// ---------------------------------------------------------------- tip poses

#[test]
fn tip_poses_give_back_uniform_and_tapered_stiffness() {
    let settings = IdentifySettings::default();
    for (rod, model, noise, label) in [
        (uniform_rod(), ProfileModel::Uniform, 0.0, "tip uniform"),
        (tapered_rod(), ProfileModel::Taper, 0.0, "tip taper"),
        (uniform_rod(), ProfileModel::Uniform, NOISE, "tip uniform 0.5%"),
        (tapered_rod(), ProfileModel::Taper, NOISE, "tip taper 0.5%"),
    ] {
        let w = wrenches(40, 1.0, 6);
        let recorded = if noise > 0.0 { noisy(&w, noise, 7) } else { w.clone() };
        let samples = tips(&rod, &w, &recorded, true);
        // Start from the rough small-deflection guess, far from the truth.
        let guess = identify::rough_stiffness(&rod, &Observations::Tips(&samples)).unwrap();
        eprintln!("{label}: rough guess {guess:.3}");
        let prior = Rod::uniform(1.0, [guess; 3]).unwrap();
        let fit = identify::profile_by_forward_fit(
            &prior,
            Observations::Tips(&samples),
            model,
            &settings,
            &mut no_progress(),
        )
        .unwrap();
        eprintln!(
            "{label}: {} evaluations, rms tip error {:.2e} m, {:.2e} rad, condition {:.1}",
            fit.evaluations,
            fit.residuals.rms_position.unwrap(),
            fit.residuals.rms_rotation.unwrap(),
            fit.condition_number.unwrap()
        );
        let floor = if noise > 0.0 { 0.0 } else { 1e-6 };
        assert_recovers(&fit, &rod, &Component::ALL, 4.0, floor, label);
    }
}

#[test]
fn tip_positions_without_orientation_fit_bending_not_twist() {
    let rod = uniform_rod();
    let w = wrenches(30, 1.0, 8);
    let samples = tips(&rod, &w, &w, false);
    // Twist is held at the prior's value (here the true one); bending starts off.
    let prior = rod
        .clone()
        .with_stiffness(
            rod.stiffness.twist.clone(),
            Profile::Uniform(2.0),
            Profile::Uniform(2.0),
        )
        .unwrap();
    let fit = identify::profile_by_forward_fit(
        &prior,
        Observations::Tips(&samples),
        ProfileModel::Uniform,
        &IdentifySettings::default(),
        &mut no_progress(),
    )
    .unwrap();
    assert_eq!(
        fit.component(Component::Twist).parameters[0],
        StiffnessEstimate::NotIdentifiable(NotIdentifiable::NoOrientation)
    );
    assert_recovers(
        &fit,
        &rod,
        &[Component::BendY, Component::BendZ],
        4.0,
        1e-6,
        "tip positions only",
    );
}

// ---------------------------------------------------------------- markers

#[test]
fn markers_give_back_bending_and_report_twist_not_identified() {
    let settings = IdentifySettings::default();
    for (rod, model, noise, label) in [
        (uniform_rod(), ProfileModel::Uniform, 0.0, "markers uniform"),
        (tapered_rod(), ProfileModel::Taper, 0.0, "markers taper"),
        (uniform_rod(), ProfileModel::Uniform, NOISE, "markers uniform 0.5%"),
        (tapered_rod(), ProfileModel::Taper, NOISE, "markers taper 0.5%"),
    ] {
        let w = wrenches(40, 1.0, 9);
        let recorded = if noise > 0.0 { noisy(&w, noise, 10) } else { w.clone() };
        let samples = markers(&rod, &w, &recorded);
        let obs = Observations::Markers {
            arc_lengths: &MARKERS,
            samples: &samples,
        };
        // Twist cannot come from markers: it is held at the prior's (here the true
        // value, as from a datasheet or another calibration); bending starts far off.
        let guess = identify::rough_stiffness(&rod, &obs).unwrap();
        let prior = rod
            .clone()
            .with_stiffness(
                rod.stiffness.twist.clone(),
                Profile::Uniform(guess),
                Profile::Uniform(guess),
            )
            .unwrap();
        let fit = identify::profile_by_forward_fit(&prior, obs, model, &settings, &mut no_progress()).unwrap();
        for e in &fit.component(Component::Twist).parameters {
            assert_eq!(*e, StiffnessEstimate::NotIdentifiable(NotIdentifiable::NoOrientation));
        }
        assert!(fit.residuals.rms_rotation.is_none());
        let floor = if noise > 0.0 { 0.0 } else { 1e-6 };
        assert_recovers(&fit, &rod, &[Component::BendY, Component::BendZ], 4.0, floor, label);
        let (calibrated, kept) = fit.apply_to(&prior, true).unwrap();
        assert_eq!(kept, vec![Component::Twist]);
        assert_eq!(calibrated.stiffness.twist, rod.stiffness.twist);
        assert!(fit.apply_to(&prior, false).is_err());
    }
}

// ---------------------------------------------------------------- not identifiable

#[test]
fn near_straight_data_are_not_identifiable_never_nan() {
    let rod = uniform_rod();
    let settings = IdentifySettings::default();
    let w = wrenches(10, 1e-9, 11);
    let samples = shapes(&rod, Scheme::Chain, 16, &w, &w);
    let fit = identify::profile_from_shapes(&rod, &samples, ProfileModel::Taper, &settings).unwrap();
    for c in Component::ALL {
        for e in &fit.component(c).parameters {
            assert!(
                matches!(e, StiffnessEstimate::NotIdentifiable(NotIdentifiable::SmallStrain { rms_strain, .. }) if rms_strain.is_finite()),
                "{e:?}"
            );
        }
    }
    assert!(fit.apply_to(&rod, false).is_err());
    for j in identify::joints(&rod, &samples, &settings).unwrap() {
        assert!(j.stiffness.iter().all(not_identifiable));
    }
    // The exactly straight rod too.
    let zero = shapes(&rod, Scheme::Chain, 16, &[BaseWrench::ZERO], &[BaseWrench::ZERO]);
    for j in identify::joints_from_shape(&rod, &zero[0], &settings).unwrap() {
        assert!(j.stiffness.iter().all(not_identifiable));
    }
    // Tip poses of a near-straight rod: doubling k moves the tip by far less than the noise.
    let samples = tips(&rod, &w, &w, true);
    let fit = identify::profile_by_forward_fit(
        &rod,
        Observations::Tips(&samples),
        ProfileModel::Uniform,
        &settings,
        &mut no_progress(),
    )
    .unwrap();
    for c in Component::ALL {
        let e = &fit.component(c).parameters[0];
        assert!(
            matches!(e, StiffnessEstimate::NotIdentifiable(NotIdentifiable::Uninformative { information }) if *information < 1.0),
            "{e:?}"
        );
    }
}

/// All wrenches in the x-y plane: the rod bends about z only; twist and bend_y are
/// not excited (unexcited components; not the paper's W0 of eq. 19, the straight
/// untwisted set).
#[test]
fn single_plane_data_identify_only_the_bending_in_that_plane() {
    let rod = uniform_rod();
    let settings = IdentifySettings::default();
    let planar: Vec<BaseWrench> = wrenches(15, 1.0, 12)
        .into_iter()
        .map(|w| BaseWrench::new(DVec3::new(w.force.x, w.force.y, 0.0), DVec3::new(0.0, 0.0, w.moment.z)))
        .collect();
    let check = |fit: &ProfileFit, label: &str| {
        for c in [Component::Twist, Component::BendY] {
            for e in &fit.component(c).parameters {
                assert!(not_identifiable(e), "{label}: {} {e:?}", c.name());
                eprintln!(
                    "{label}: {}: {}",
                    c.name(),
                    match e {
                        StiffnessEstimate::NotIdentifiable(r) => r.to_string(),
                        _ => unreachable!(),
                    }
                );
            }
        }
        let bz = &fit.component(Component::BendZ).parameters;
        assert!(bz.iter().all(|e| e.value().is_some()), "{label}: bend_z {bz:?}");
    };
    let samples = shapes(&rod, Scheme::Chain, 16, &planar, &planar);
    let fit = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &settings).unwrap();
    check(&fit, "plane, shapes");
    assert_recovers(&fit, &rod, &[Component::BendZ], 4.0, 1e-11, "plane, shapes");
    let t = tips(&rod, &planar, &planar, true);
    let fit = identify::profile_by_forward_fit(
        &rod.clone()
            .with_stiffness(Profile::Uniform(1.0), Profile::Uniform(1.0), Profile::Uniform(1.0))
            .unwrap(),
        Observations::Tips(&t),
        ProfileModel::Uniform,
        &settings,
        &mut no_progress(),
    )
    .unwrap();
    check(&fit, "plane, tips");
    assert_recovers(&fit, &rod, &[Component::BendZ], 4.0, 1e-6, "plane, tips");
}

// ---------------------------------------------------------------- weights, outliers, bad input

#[test]
fn a_gross_outlier_is_rejected_when_asked() {
    let rod = uniform_rod();
    let w = wrenches(20, 1.0, 13);
    let mut recorded = noisy(&w, NOISE, 14);
    recorded[7] = BaseWrench::from_array([1.0, -1.0, 0.5, 0.3, 0.3, 0.3]);
    let samples = tips(&rod, &w, &recorded, true);
    let settings = IdentifySettings {
        outlier_threshold: Some(5.0),
        ..IdentifySettings::default()
    };
    let fit = identify::profile_by_forward_fit(
        &rod,
        Observations::Tips(&samples),
        ProfileModel::Uniform,
        &settings,
        &mut no_progress(),
    )
    .unwrap();
    assert_eq!(fit.rejected, vec![7]);
    assert_eq!(fit.samples, 19);
    assert_recovers(&fit, &rod, &Component::ALL, 4.0, 0.0, "outlier rejected");
}

#[test]
fn bad_input_is_an_error_naming_the_problem() {
    let rod = uniform_rod();
    let settings = IdentifySettings::default();
    let w = wrenches(3, 1.0, 15);
    let mut samples = shapes(&rod, Scheme::Chain, 8, &w, &w);
    samples[1].wrench.force.y = f64::NAN;
    let e = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &settings).unwrap_err();
    assert!(
        e.to_string().contains("sample 1") && e.to_string().contains("fy"),
        "{e}"
    );
    let e = identify::profile_from_shapes(&rod, &[], ProfileModel::Uniform, &settings).unwrap_err();
    assert!(e.to_string().contains("no samples"), "{e}");
    let mut samples = shapes(&rod, Scheme::Chain, 8, &w, &w);
    samples[2].shape.positions[3].x += 0.5;
    let e = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &settings).unwrap_err();
    assert!(e.to_string().contains("evenly spaced"), "{e}");
    let e = identify::profile_from_shapes(&rod, &samples, ProfileModel::Stations(1), &settings).unwrap_err();
    assert!(e.to_string().contains("at least 2"), "{e}");
    let m = markers(&rod, &w, &w);
    let e = identify::profile_by_forward_fit(
        &rod,
        Observations::Markers {
            arc_lengths: &[0.5, 0.25, 0.75, 1.0],
            samples: &m,
        },
        ProfileModel::Uniform,
        &settings,
        &mut no_progress(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("increase"), "{e}");
    let bad = IdentifySettings {
        position_sigma: 0.0,
        ..IdentifySettings::default()
    };
    let e = identify::profile_from_shapes(&rod, &samples, ProfileModel::Uniform, &bad).unwrap_err();
    assert!(e.to_string().contains("position_sigma"), "{e}");
}
