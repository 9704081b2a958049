//! The moving rod ([`rodshape::dynamics::CosseratRod`], the simulator's truth for moving
//! scenes): at rest it is the estimator's rod (its base wrench gives the estimator its
//! shape, to second order in the element length), and in motion it is PyElastica's
//! (an independent dynamic Cosserat simulator, in the test venv beside Cyclone DDS).

use glam::DVec3;
use rodshape::dynamics::{CosseratRod, Loads};
use rodshape::estimator::Estimator;
use rodshape::rod::Rod;
use rodshape::scheme::Scheme;

use crate::interop;

/// The rod: L = 1 m, EI = 1 N·m², rho A = 0.1 kg/m (f1 = 1.7696 Hz), a solid
/// section of radius 2 cm (E, rho and the shear stiffness from it, Poisson 1/2), damped at
/// 1.1 /s (5% in mode 1). `stretch` and `shear` as that section has them, so the
/// estimator's Cosserat rod is the same rod.
fn rod(damping: f64) -> Rod {
    let r: f64 = 0.02;
    let area = std::f64::consts::PI * r * r;
    let young = 1.0 / (area * r * r / 4.0);
    let shear = 27.0 / 28.0 * young / 3.0 * area;
    Rod::from_toml_str(&format!(
        "length = 1.0\n[stiffness]\ntwist = 0.6666666666666666\nbend_y = 1.0\nbend_z = 1.0\n\
         stretch = {}\nshear_y = {shear}\nshear_z = {shear}\n\
         [gravity]\nlinear_density = 0.1\nacceleration = [0.0, 0.0, -9.81]\n\
         [section]\nradius = {r}\n[dynamics]\ndamping = {damping}\n",
        young * area
    ))
    .unwrap()
}

/// Mode 1's circular frequency, rad/s.
const OMEGA_1: f64 = 1.875_104_07 * 1.875_104_07 * 3.162_277_660_168_379_5;

/// The rod at rest under `loads`: settled with mode 1 critically damped for 40 / omega_1.
fn settled(n: usize, loads: &Loads) -> CosseratRod {
    let mut r = CosseratRod::new(&rod(1.1), n).unwrap();
    r.settle(loads, 2.0 * OMEGA_1, 40.0 / OMEGA_1);
    r
}

#[test]
fn at_rest_its_base_wrench_gives_the_estimator_its_shape_to_second_order() {
    let loads = Loads {
        tip_force: DVec3::new(-0.3, 0.4, 1.2),
        tip_moment: DVec3::new(0.05, 0.0, 0.0),
        gravity: DVec3::new(0.0, 0.0, -9.81),
    };
    let gap = |n: usize| {
        let mut r = settled(n, &loads);
        assert!(r.is_finite());
        let wrench = r.base_wrench(&loads);
        let mut estimator = Estimator::new(&rod(1.1), Scheme::Rk4, 256).unwrap();
        let mut shape = estimator.new_shape();
        estimator.estimate(&wrench, &mut shape).unwrap();
        (shape.tip() - r.tip()).length()
    };
    let (coarse, fine) = (gap(16), gap(32));
    let order = (coarse / fine).log2();
    eprintln!("tip gap {coarse:.3e} m (16 elements), {fine:.3e} m (32): order {order:.2}");
    assert!(fine < 2e-3, "tip {fine:e} m from the estimator's");
    assert!(order > 1.8, "order {order}");
}

/// A tip trajectory: (t, tip) every `every` steps.
type Trajectory = Vec<(f64, DVec3)>;

/// The program of `pyelastica_rod.py` run here, with the same steps.
fn rodshape_run(program: &str, n: usize, dt: f64, steps: usize, every: usize) -> Trajectory {
    let mut r = CosseratRod::new(&rod(1.1), n).unwrap();
    assert!(dt <= r.max_step(), "{dt} s above {} s", r.max_step());
    let parts: Vec<f64> = program.split(':').skip(1).map(|p| p.parse().unwrap()).collect();
    let force = |f: f64| Loads {
        tip_force: DVec3::new(0.0, 0.0, f),
        ..Loads::default()
    };
    let sine = program.starts_with("sine");
    if !sine {
        r.settle(&force(parts[0]), parts[2], parts[1]);
    }
    let mut out = vec![(0.0, r.tip())];
    for k in 0..steps {
        let t = (k as f64 + 0.5) * dt;
        let f = if sine {
            parts[0] * (2.0 * std::f64::consts::PI * parts[1] * t).sin()
        } else {
            0.0
        };
        r.step(dt, &force(f));
        if (k + 1) % every == 0 {
            out.push(((k + 1) as f64 * dt, r.tip()));
        }
        assert!(r.is_finite());
    }
    out
}

fn pyelastica_run(
    python: &std::path::Path,
    program: &str,
    n: usize,
    dt: f64,
    duration: f64,
    every: usize,
) -> Trajectory {
    interop::pyelastica_rod(python, program, [n, every], [dt, duration], false)
        .into_iter()
        .map(|v| (v[0], DVec3::new(v[1], v[2], v[3])))
        .collect()
}

fn against_pyelastica(test: &str, program: &str) {
    let Some(python) = interop::pyelastica(test) else {
        return;
    };
    let (n, dt, duration, every) = (50, 2e-5, 2.0, 500);
    let theirs = pyelastica_run(&python, program, n, dt, duration, every);
    let ours = rodshape_run(program, n, dt, (duration / dt).round() as usize, every);
    assert_eq!(theirs.len(), ours.len());
    let (mut worst, mut amplitude) = (0.0f64, 0.0f64);
    for ((t1, a), (t2, b)) in theirs.iter().zip(&ours) {
        assert!((t1 - t2).abs() < 1e-9);
        worst = worst.max((*a - *b).length());
        amplitude = amplitude.max(a.z.abs());
    }
    eprintln!("{program}: tip amplitude {amplitude:.3} L, largest gap to PyElastica {worst:.3e} L over {duration} s");
    assert!(amplitude > 0.1, "the program hardly moved the rod: {amplitude}");
    assert!(worst < 1e-3, "tip {worst:e} m from PyElastica's");
}

#[test]
fn a_sine_at_the_first_frequency_moves_it_as_pyelastica_does() {
    against_pyelastica(
        "dynamics::sine",
        &format!("sine:0.1:{}", OMEGA_1 / (2.0 * std::f64::consts::PI)),
    );
}

#[test]
fn released_it_swings_as_pyelastica_s() {
    // Settled 1.5 s at the damping rate 2 w1: every mode's amplitude falls as exp(-w1 t) (mode
    // 1 critically damped, times 1 + w1 t), to 1e-6 of the deflection; settled 3 s instead, the
    // trajectory moved by 4e-8 L, and PyElastica's run took 9 s of CPU instead of 14.
    against_pyelastica("dynamics::release", &format!("release:0.8:1.5:{}", 2.0 * OMEGA_1));
}

/// A scene file's path in calib/scenes.
fn scene_file(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("calib/scenes")
        .join(name)
}

#[test]
fn a_moving_scene_streams_the_swinging_rod_and_a_still_one_costs_nothing_more() {
    use rodshape::scene::{Scene, TrueRod};
    let scene = Scene::from_file(&scene_file("moving-release.toml")).unwrap();
    let mut truth = TrueRod::new(&scene).unwrap();
    assert!(truth.velocities().is_some(), "a scene with [dynamics] moves");
    let period = scene.sensor.sample_period();
    // Held: the quasi-static rod's wrench (f_b = f_t, m_b = p_tip x f_t to the
    // discretisation), at rest.
    let (f_t, m_t) = scene.load.at(0.5);
    let held = truth.wrench_at(&scene, 0.5, (f_t, m_t), scene.gravity_at(0.5)).unwrap();
    let tip = truth.shape().tip();
    assert!((held.force - f_t).length() < 1e-7, "{:?}", held.force);
    assert!(
        (held.moment - tip.cross(f_t)).length() < 2e-3,
        "{:?} against {:?}",
        held.moment,
        tip.cross(f_t)
    );
    assert!(tip.z > 0.25, "held at {tip:?}");
    assert!(truth.velocities().unwrap().iter().all(|v| v.length() < 1e-6));
    // Let go at 1 s: it swings through the straight line at about f1 (1.77 Hz: seven
    // crossings in two seconds) while the sensor sees the swinging rod's wrench.
    let (mut crossings, mut last) = (0, tip.z);
    let mut largest_force: f64 = 0.0;
    let mut t = 1.0;
    while t < 3.0 {
        t += period;
        let w = truth
            .wrench_at(&scene, t, scene.load.at(t), scene.gravity_at(t))
            .unwrap();
        let z = truth.shape().tip().z;
        if z.signum() != last.signum() {
            crossings += 1;
        }
        last = z;
        largest_force = largest_force.max(w.force.length());
        assert!(w.force.is_finite() && w.moment.is_finite());
    }
    assert_eq!(crossings, 7, "{crossings} crossings in 2 s");
    // No tip load, yet a base force: the rod's own inertia.
    assert!(largest_force > 0.1, "{largest_force}");

    let still = Scene::from_file(&scene_file("bota-sine.toml")).unwrap();
    assert!(TrueRod::new(&still).unwrap().velocities().is_none());
}

#[test]
fn a_moving_scene_s_mistakes_are_named() {
    use rodshape::scene::Scene;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let with = |rod: &str, dynamics: &str| {
        Scene::from_toml_str(
            &format!("rod = \"{rod}\"\n[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\n{dynamics}"),
            &dir,
        )
        .map(|_| ())
        .unwrap_err()
        .to_string()
    };
    // The example rod has neither [dynamics] nor mass nor section.
    let e = with("../example-rod.toml", "[dynamics]\nelements = 20\n");
    assert!(
        e.contains("dynamics.damping") && e.contains("no [dynamics] table"),
        "{e}"
    );
    let e = with("../example-rod.toml", "[dynamics]\ndamping = 1.0\n");
    assert!(
        e.contains("dynamics.linear_density") && e.contains("needs its mass"),
        "{e}"
    );
    let e = with("../moving-rod.toml", "[dynamics]\nelements = 2\n");
    assert!(e.contains("dynamics.elements") && e.contains("must be 4 to 400"), "{e}");
    let e = with("../moving-rod.toml", "[dynamics]\ndamping = -1.0\n");
    assert!(e.contains("dynamics.damping") && e.contains("0 or more"), "{e}");
    let e = with("../moving-rod.toml", "[dynamics]\ndampning = 1.0\n");
    assert!(e.contains("dampning"), "{e}");
}

/// The accelerating base's scene (calib/scenes/accelerating-base.toml, its base point shaken
/// sideways by 0.1 m at 1 Hz) played by the simulator's moving rod, against PyElastica's rod
/// under the same weight and the uniform body force `-rho A a(t)` of the translating base
/// (exactly the apparent gravity `g - a` in the base's frame): the tips within 1e-3 L over
/// a second. 20 elements (the scene's 50 cost PyElastica 2.5 times the steps of CPU).
#[test]
fn the_accelerating_base_moves_the_scene_s_rod_as_pyelastica_s() {
    use rodshape::scene::{Scene, SceneDynamics, TrueRod};
    let Some(python) = interop::pyelastica("dynamics::accelerating_base") else {
        return;
    };
    let scene = Scene::from_file(&scene_file("accelerating-base.toml")).unwrap();
    let motion = scene.base_motion.expect("the scene's base moves");
    let elements = 20;
    let fewer = SceneDynamics {
        elements,
        ..scene.dynamics.unwrap()
    };
    let scene = scene.with_dynamics(fewer).unwrap();
    let mut truth = TrueRod::new(&scene).unwrap();
    let (dt, duration, every) = (5e-5, 1.0, 1000);
    // Settled 1 s at the damping rate 2 w1 under the weight (the base is unaccelerated at
    // t = 0): mode 1 at 1e-4 of its sag of 0.12 m, as the scene's rod settles it (40 / w1).
    let program = format!(
        "base:{}:{}:1.0:{}",
        motion.amplitude_m,
        motion.frequency_hz,
        2.0 * OMEGA_1
    );
    assert_eq!(motion.axis, [0.0, 1.0, 0.0], "the script shakes along y");
    let theirs = pyelastica_run(&python, &program, elements, dt, duration, every);
    let (mut worst, mut sideways) = (0.0f64, 0.0f64);
    for (t, tip) in &theirs {
        let ours = if *t == 0.0 {
            truth.shape().tip()
        } else {
            truth
                .wrench_at(&scene, *t, scene.load.at(*t), scene.gravity_at(*t))
                .unwrap();
            truth.shape().tip()
        };
        worst = worst.max((ours - *tip).length());
        sideways = sideways.max(tip.y.abs());
    }
    eprintln!(
        "accelerating base: tip {sideways:.3} L sideways at most, largest gap to PyElastica {worst:.3e} L over {duration} s"
    );
    assert_eq!(theirs.len(), 1 + (duration / (dt * every as f64)).round() as usize);
    assert!(sideways > 0.02, "the base's motion hardly moved the rod: {sideways}");
    assert!(worst < 1e-3, "tip {worst:e} m from PyElastica's");
}
