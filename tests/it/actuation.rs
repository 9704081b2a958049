//! Tendons and chambers (docs/MODEL.md, "Tendons and chambers") against their closed
//! forms and against an independent reference written here: the total wrench split at
//! every arc length by Newton's method on the strain (a finite-difference Jacobian, not
//! the estimator's fixed point), integrated by an adaptive Dormand-Prince 5(4) with the
//! frame as a quaternion (not any scheme of the estimator).

#![allow(clippy::needless_range_loop)] // the reference's linear algebra reads best by index

use glam::{DMat3, DQuat, DVec3};
use rodshape::rod::Actuator;
use rodshape::{BaseWrench, EstimateError, Estimator, Profile, Rod, RodShape, Scheme};

use crate::watched_alloc::allocations;

/// A tendon robot's backbone: 0.2 m, a 1 cm radius, anisotropic.
fn backbone() -> Rod {
    Rod::uniform(0.2, [0.05, 0.1, 0.14])
        .unwrap()
        .with_section(Some(0.01), None)
        .unwrap()
}

/// The backbone with a tendon `t1` at 5 mm towards +y and a chamber `c1` bending about y
/// by `bend_y` rad/m per unit.
fn tendon_and_chamber(bend_y: f64) -> Rod {
    backbone()
        .with_actuator(Actuator::tendon("t1", [0.005, 0.0]))
        .unwrap()
        .with_actuator(Actuator::chamber("c1", [0.0, bend_y, 0.0]))
        .unwrap()
}

fn estimate(rod: &Rod, scheme: Scheme, n: usize, w: &BaseWrench, values: &[f64]) -> RodShape {
    let mut est = Estimator::new(rod, scheme, n).unwrap();
    let mut shape = est.new_shape();
    est.estimate_actuated(w, None, values, &mut shape).unwrap();
    shape
}

/// The arc of constant body strain `u = (0, uy, uz)` from the base: its tip.
fn arc_tip(u: DVec3, length: f64) -> DVec3 {
    // F' = F [u x], p' = F e_x: p(L) = int_0^L exp(s [u x]) e_x ds.
    let k = u.length();
    let axis = u / k;
    let a = k * length;
    let e = DVec3::X;
    // Rodrigues' formula integrated: the component along the axis grows linearly.
    let along = axis * axis.dot(e) * length;
    let perp = e - axis * axis.dot(e);
    along + perp * (a.sin() / k) + axis.cross(perp) * ((1.0 - a.cos()) / k)
}

/// The scheme's observed order log2(e(n) / e(2n)) of the tip error against `exact`, and
/// the finer error; `None` when both errors are at round-off (the scheme is exact here).
fn observed_order(scheme: Scheme, n: usize, err: impl Fn(usize) -> f64) -> (Option<f64>, f64) {
    let (e0, e1) = (err(n), err(2 * n));
    let floor = 1e-13 * if scheme == Scheme::Magnus4F32 { 1e7 } else { 1.0 };
    if e0 < floor && e1 < floor {
        (None, e1)
    } else {
        (Some((e0 / e1).log2()), e1)
    }
}

/// The segment counts each scheme's order is read at on these cases.
fn ladder(scheme: Scheme) -> usize {
    match scheme {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 128,
        Scheme::ChainMid => 64,
        Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 => 8,
        Scheme::Rk6 => 4,
        Scheme::Magnus4F32 => 4,
    }
}

fn assert_at_order(case: &str, scheme: Scheme, err: impl Fn(usize) -> f64) {
    let (order, finest) = observed_order(scheme, ladder(scheme), err);
    let expected = scheme.order() as f64;
    eprintln!("{case:24} {scheme:12} order {order:?} finest tip error {finest:.2e} L");
    if let Some(order) = order {
        assert!(
            order > expected - 0.3,
            "{case}, {scheme}: order {order:.2}, expected {expected} (finest error {finest:e} L)"
        );
    }
}

#[test]
fn one_tendon_curls_the_rod_into_its_arc_with_a_zero_base_wrench() {
    // tau r / EI_z = 10 N * 5 mm / 0.14 = 0.357 1/m about z: bending towards +y.
    let rod = backbone().with_actuator(Actuator::tendon("t1", [0.005, 0.0])).unwrap();
    let u = DVec3::new(0.0, 0.0, 10.0 * 0.005 / 0.14);
    let exact = arc_tip(u, rod.length);
    assert!(exact.y > 0.0, "the arc bends towards the tendon");
    for scheme in Scheme::ALL {
        let err =
            |n: usize| (estimate(&rod, scheme, n, &BaseWrench::ZERO, &[10.0]).tip() - exact).length() / rod.length;
        assert_at_order("tendon arc", scheme, err);
        let tol = match scheme.order() {
            1 => 1e-3,
            _ if scheme == Scheme::Magnus4F32 => 1e-6,
            _ => 1e-4,
        };
        assert!(err(ladder(scheme)) < tol, "{scheme}: {:e}", err(ladder(scheme)));
    }
    // A tendon at -z bends about +y towards -z (tau r / EI_y).
    let rod = backbone().with_actuator(Actuator::tendon("t2", [0.0, -0.004])).unwrap();
    let tip = estimate(&rod, Scheme::Magnus4, 8, &BaseWrench::ZERO, &[6.0]).tip();
    let exact = arc_tip(DVec3::new(0.0, 6.0 * 0.004 / 0.1, 0.0), rod.length);
    assert!(exact.z < 0.0);
    assert!((tip - exact).length() < 1e-12 * rod.length, "{tip} vs {exact}");
}

#[test]
fn a_chamber_adds_its_curvature_and_a_tendon_beside_it_adds_its_own() {
    let rod = backbone()
        .with_actuator(Actuator::chamber("c1", [0.0, 0.2, 0.0]))
        .unwrap()
        .with_actuator(Actuator::tendon("t1", [0.006, 0.0]))
        .unwrap();
    // Chamber alone: c p = 0.2 * 4 = 0.8 1/m about y.
    let chamber = arc_tip(DVec3::new(0.0, 0.8, 0.0), rod.length);
    // With the tendon at +y: u x r is along e_x, so the tendon stays along the backbone
    // and the strain is (0, c p, tau r / EI_z), constant: still an exact arc.
    let both = arc_tip(DVec3::new(0.0, 0.8, 8.0 * 0.006 / 0.14), rod.length);
    for scheme in Scheme::ALL {
        let err = |n: usize| {
            (estimate(&rod, scheme, n, &BaseWrench::ZERO, &[4.0, 0.0]).tip() - chamber).length() / rod.length
        };
        assert_at_order("chamber arc", scheme, err);
        let err =
            |n: usize| (estimate(&rod, scheme, n, &BaseWrench::ZERO, &[4.0, 8.0]).tip() - both).length() / rod.length;
        assert_at_order("chamber and tendon arc", scheme, err);
    }
}

/// The reference's law: the rod, its tendons (offset, tension) and its chambers' added
/// intrinsic strain per length at arc length s.
struct Law<'a> {
    rod: &'a Rod,
    tendons: Vec<(DVec3, f64)>,
    values: &'a [f64],
}

impl Law<'_> {
    fn new<'a>(rod: &'a Rod, values: &'a [f64]) -> Law<'a> {
        let tendons = rod
            .actuators
            .iter()
            .zip(values)
            .filter(|(a, _)| a.offset.is_some())
            .map(|(a, v)| (a.offset_vector(), *v))
            .collect();
        Law { rod, tendons, values }
    }

    fn intrinsic(&self, s: f64) -> DVec3 {
        let mut hat = self.rod.intrinsic_at(s);
        for (a, v) in self.rod.actuators.iter().zip(self.values) {
            if let Some(c) = a.curvature {
                let (from, to) = a.span(self.rod.length);
                if (from..=to).contains(&s) {
                    hat += DVec3::from_array(c) * *v;
                }
            }
        }
        hat
    }

    /// The split's residual for the body strain `u` and rate `v` at `s`, frame `r`,
    /// total world force `n` and moment `m`.
    fn residual(&self, s: f64, r: DMat3, n: DVec3, m: DVec3, u: DVec3, v: DVec3) -> (DVec3, DVec3) {
        let (mut nb, mut mb) = (n, m);
        for (off, tau) in &self.tendons {
            let t = r * (v + u.cross(*off)).normalize();
            nb -= t * *tau;
            mb -= (r * *off).cross(t * *tau);
        }
        let k = self.rod.stiffness_at(s);
        let gu = u - self.intrinsic(s) - (r.transpose() * mb) / k;
        let c = self.rod.extension_compliance_at(s);
        let gv = v - DVec3::X - c * (r.transpose() * nb);
        (gu, gv)
    }

    /// Newton's method on the six strains with a central-difference Jacobian.
    fn solve(&self, s: f64, r: DMat3, n: DVec3, m: DVec3) -> (DVec3, DVec3) {
        let mut x = [0.0; 6];
        let pack = |x: &[f64; 6]| (DVec3::new(x[0], x[1], x[2]), DVec3::new(x[3], x[4], x[5]));
        let g = |x: &[f64; 6]| {
            let (u, v) = pack(x);
            let (a, b) = self.residual(s, r, n, m, u, v);
            [a.x, a.y, a.z, b.x, b.y, b.z]
        };
        x[3] = 1.0;
        for _ in 0..30 {
            let g0 = g(&x);
            if g0.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-15 {
                break;
            }
            let mut jac = [[0.0; 6]; 6];
            for col in 0..6 {
                let h = 1e-7;
                let (mut a, mut b) = (x, x);
                a[col] += h;
                b[col] -= h;
                let (ga, gb) = (g(&a), g(&b));
                for row in 0..6 {
                    jac[row][col] = (ga[row] - gb[row]) / (2.0 * h);
                }
            }
            let dx = gauss(jac, g0);
            for i in 0..6 {
                x[i] -= dx[i];
            }
        }
        pack(&x)
    }
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting.
fn gauss(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    for col in 0..6 {
        let p = (col..6)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap();
        a.swap(col, p);
        b.swap(col, p);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for k in col..6 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let sum: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - sum) / a[row][row];
    }
    x
}

/// State: position, quaternion, total moment (world); the total force is `f - q s`.
type State = [f64; 10];

fn rate(law: &Law, w: &BaseWrench, weight: DVec3, s: f64, y: &State) -> State {
    let p = DVec3::new(y[0], y[1], y[2]);
    let q = DQuat::from_xyzw(y[3], y[4], y[5], y[6]).normalize();
    let m = DVec3::new(y[7], y[8], y[9]);
    let n = w.force - weight * s;
    let r = DMat3::from_quat(q);
    let (u, v) = law.solve(s, r, n, m);
    let dp = r * v;
    let dq = q * DQuat::from_xyzw(u.x, u.y, u.z, 0.0) * 0.5;
    let dm = n.cross(dp);
    let _ = p;
    [dp.x, dp.y, dp.z, dq.x, dq.y, dq.z, dq.w, dm.x, dm.y, dm.z]
}

/// The tip by Dormand-Prince 5(4), adaptive to `tol`, stopping at the chambers' ends.
fn reference_tip(rod: &Rod, w: &BaseWrench, values: &[f64], tol: f64) -> DVec3 {
    const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const A: [[f64; 6]; 7] = [
        [0.0; 6],
        [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ];
    const B5: [f64; 7] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ];
    const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    let law = Law::new(rod, values);
    let weight = rod.gravity.map_or(DVec3::ZERO, |g| g.load_per_length());
    let mut stops: Vec<f64> = rod
        .actuators
        .iter()
        .filter(|a| a.curvature.is_some())
        .flat_map(|a| {
            let (f, t) = a.span(rod.length);
            [f, t]
        })
        .filter(|s| *s > 0.0 && *s < rod.length)
        .collect();
    stops.push(rod.length);
    stops.sort_by(f64::total_cmp);
    let mut y: State = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, w.moment.x, w.moment.y, w.moment.z];
    let (mut s, mut h) = (0.0, rod.length / 64.0);
    for stop in stops {
        // Just inside each piece, so that a chamber's span is read on its own side.
        let end = stop;
        while s < end - 1e-15 {
            let h_try = h.min(end - s);
            let mut k = [[0.0; 10]; 7];
            for st in 0..7 {
                let mut ys = y;
                for (j, kj) in k.iter().enumerate().take(st) {
                    for i in 0..10 {
                        ys[i] += h_try * A[st][j] * kj[i];
                    }
                }
                // Stages on a piece's end read the piece's own side.
                let at = (s + C[st] * h_try).clamp(s + 1e-14 * h_try, end - 1e-14 * h_try);
                k[st] = rate(&law, w, weight, at, &ys);
            }
            let (mut y5, mut errn) = (y, 0.0f64);
            for i in 0..10 {
                let (mut a, mut b) = (0.0, 0.0);
                for st in 0..7 {
                    a += B5[st] * k[st][i];
                    b += B4[st] * k[st][i];
                }
                y5[i] += h_try * a;
                errn = errn.max((h_try * (a - b)).abs());
            }
            if errn <= tol {
                y = y5;
                let q = DQuat::from_xyzw(y[3], y[4], y[5], y[6]).normalize();
                (y[3], y[4], y[5], y[6]) = (q.x, q.y, q.z, q.w);
                s += h_try;
            }
            h = h_try * (0.9 * (tol / errn.max(1e-300)).powf(0.2)).clamp(0.2, 5.0);
        }
    }
    DVec3::new(y[0], y[1], y[2])
}

/// Two tendons, a chamber and a 3-D base wrench, on a Kirchhoff and a Cosserat backbone.
fn mixed_cases() -> Vec<(&'static str, Rod, BaseWrench, Vec<f64>)> {
    let actuated = |rod: Rod| {
        rod.with_actuator(Actuator::tendon("t1", [0.006, 0.002]))
            .unwrap()
            .with_actuator(Actuator::tendon("t2", [-0.003, -0.005]))
            .unwrap()
            .with_actuator(Actuator::chamber("c1", [0.05, -0.1, 0.3]))
            .unwrap()
    };
    let kirchhoff = actuated(backbone());
    let cosserat = actuated(
        backbone()
            .with_extension(
                Some(Profile::Uniform(400.0)),
                Some(Profile::Uniform(150.0)),
                Some(Profile::Uniform(200.0)),
            )
            .unwrap(),
    );
    let w = BaseWrench::from_array([0.3, 0.4, -0.2, 0.02, -0.03, 0.05]);
    let values = vec![12.0, 7.0, 2.0];
    vec![
        ("tendons+chamber", kirchhoff, w, values.clone()),
        ("tendons+chamber cosserat", cosserat, w, values),
    ]
}

#[test]
fn mixed_3d_cases_meet_the_independent_reference() {
    for (case, rod, w, values) in mixed_cases() {
        let exact = reference_tip(&rod, &w, &values, 1e-13);
        let coarse = reference_tip(&rod, &w, &values, 1e-11);
        assert!(
            (exact - coarse).length() < 1e-9 * rod.length,
            "{case}: the reference itself is converged"
        );
        let tip = estimate(&rod, Scheme::Rk4, 64, &w, &values).tip();
        let err = (tip - exact).length() / rod.length;
        eprintln!("{case}: rk4/64 tip error {err:.2e} L, tip {tip}");
        assert!(
            err < 1e-6,
            "{case}: rk4/64 tip {tip} vs the reference {exact}: {err:e} L"
        );
        // The tendons matter here: the passive rod's tip is far off.
        let passive = estimate(&rod, Scheme::Rk4, 64, &w, &[0.0, 0.0, 0.0]).tip();
        assert!((passive - exact).length() > 1e-2 * rod.length);
    }
}

#[test]
fn convergence_orders_hold_with_actuation_on() {
    for (case, rod, w, values) in mixed_cases() {
        let exact = reference_tip(&rod, &w, &values, 1e-13);
        for scheme in Scheme::ALL {
            let err = |n: usize| (estimate(&rod, scheme, n, &w, &values).tip() - exact).length() / rod.length;
            let (order, finest) = observed_order(scheme, ladder(scheme), err);
            let expected = scheme.order() as f64;
            eprintln!("{case:26} {scheme:12} order {order:?} finest {finest:.2e} L");
            if scheme == Scheme::Magnus4F32 {
                // Single precision: at its round-off floor (tests/it/single_precision.rs).
                assert!(finest < 1e-5);
                continue;
            }
            let order = order.expect("no scheme is exact here");
            assert!(
                (order - expected).abs() < 0.35 || (order > expected && finest < 1e-11),
                "{case}, {scheme}: order {order:.2}, expected {expected} (finest {finest:e} L)"
            );
        }
    }
}

#[test]
fn a_chamber_over_part_of_the_rod_meets_the_reference() {
    let rod = backbone().with_actuator(Actuator {
        from: Some(0.05),
        to: Some(0.15),
        ..Actuator::chamber("mid", [0.0, 0.0, 1.0])
    });
    let rod = rod.unwrap();
    let w = BaseWrench::from_array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]);
    let exact = reference_tip(&rod, &w, &[2.0], 1e-13);
    // The strain jumps at the span's ends: the schemes' error there is first order in
    // the step (docs/MODEL.md), so this is read at a tolerance, not an order.
    for (scheme, n, tol) in [
        (Scheme::Rk4, 256, 1e-3),
        (Scheme::Magnus4, 256, 1e-3),
        (Scheme::ChainMid, 512, 1e-3),
    ] {
        let tip = estimate(&rod, scheme, n, &w, &[2.0]).tip();
        let err = (tip - exact).length() / rod.length;
        eprintln!("partial chamber {scheme}/{n}: {err:.2e} L");
        assert!(err < tol, "{scheme}/{n}: {err:e} L");
    }
}

#[test]
fn bad_actuation_is_refused_and_the_shape_untouched() {
    let rod = tendon_and_chamber(1.0);
    let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
    let mut shape = est.new_shape();
    est.estimate_actuated(&BaseWrench::ZERO, None, &[1.0, 1.0], &mut shape)
        .unwrap();
    let good = shape.clone();
    for (values, says) in [
        (vec![f64::NAN, 0.0], "t1: value NaN is not finite"),
        (vec![0.0, f64::INFINITY], "c1: value inf is not finite"),
        (vec![-1.0, 0.0], "tendon t1: tension -1 N is negative"),
        (vec![1.0], "1 values given for 2 actuators"),
        (vec![1e6, 0.0], "contraction factor"),
    ] {
        let e = est
            .estimate_actuated(&BaseWrench::ZERO, None, &values, &mut shape)
            .unwrap_err();
        assert!(matches!(e, EstimateError::Actuation(_)), "{e}");
        assert!(e.to_string().contains(says), "{values:?}: {e}");
        assert_eq!(shape, good, "the shape is untouched");
    }
    // A rod without actuators refuses values.
    let mut plain = Estimator::new(&backbone(), Scheme::Rk4, 16).unwrap();
    let e = plain
        .estimate_actuated(&BaseWrench::ZERO, None, &[1.0], &mut shape)
        .unwrap_err();
    assert!(e.to_string().contains("no [[actuator]] tables"), "{e}");
    // A chamber with a negative value is a valid sample (a vacuum, or the opposite side).
    est.estimate_actuated(&BaseWrench::ZERO, None, &[0.0, -1.0], &mut shape)
        .unwrap();
    assert!(shape.tip().z > 0.0, "bend_y -1 bends towards +z");
}

#[test]
fn the_rod_file_is_strict_about_actuators() {
    let base = "length = 0.2\n[stiffness]\ntwist = 0.05\nbend_y = 0.1\nbend_z = 0.1\n[section]\nradius = 0.01\n";
    let ok = Rod::from_toml_str(&format!(
        "{base}[[actuator]]\nkind = \"tendon\"\noffset = [0.005, 0.0]\n[[actuator]]\nname = \"c\"\nkind = \"chamber\"\ncurvature = [0.0, 0.1, 0.0]\nfrom = 0.05\n"
    ))
    .unwrap();
    assert_eq!(ok.actuator_name(0), "a0");
    assert_eq!(ok.actuator_name(1), "c");
    // The file round-trips.
    assert_eq!(Rod::from_toml_str(&ok.to_toml_string()).unwrap(), ok);
    for (table, says) in [
        ("kind = \"tendon\"\noffset = [0.02, 0.0]", "actuator[0].offset"),
        ("kind = \"tendon\"\noffset = [0.02, 0.0]", "outside `section.radius`"),
        ("kind = \"tendon\"", "a tendon needs `offset"),
        (
            "kind = \"tendon\"\noffset = [0.001, 0.0]\ncurvature = [0.0, 1.0, 0.0]",
            "actuator[0].curvature",
        ),
        ("kind = \"chamber\"", "a chamber needs `curvature"),
        (
            "kind = \"chamber\"\ncurvature = [0.0, 1.0, 0.0]\noffset = [0.0, 0.0]",
            "a chamber has no offset",
        ),
        (
            "kind = \"chamber\"\ncurvature = [0.0, 1.0, 0.0]\nfrom = 0.15\nto = 0.1",
            "0 <= from < to <= length",
        ),
        (
            "kind = \"chamber\"\ncurvature = [0.0, 1.0, 0.0]\nto = 0.3",
            "0 <= from < to <= length",
        ),
        (
            "kind = \"tendon\"\noffset = [0.001, 0.0]\ntension = 3.0",
            "unknown field `tension`",
        ),
        ("kind = \"spring\"", "unknown variant `spring`"),
        (
            "kind = \"tendon\"\nname = \"\"\noffset = [0.001, 0.0]",
            "actuator[0].name",
        ),
    ] {
        let e = Rod::from_toml_str(&format!("{base}[[actuator]]\n{table}\n")).unwrap_err();
        assert!(e.to_string().contains(says), "{table}: {e}");
    }
    let twice = format!(
        "{base}[[actuator]]\nname = \"t\"\nkind = \"tendon\"\noffset = [0.001, 0.0]\n[[actuator]]\nname = \"t\"\nkind = \"tendon\"\noffset = [0.0, 0.001]\n"
    );
    let e = Rod::from_toml_str(&twice).unwrap_err();
    assert!(e.to_string().contains("already actuator[0]'s name"), "{e}");
}

#[test]
fn estimating_with_actuation_allocates_nothing() {
    for (_, rod, w, values) in mixed_cases() {
        let heavy = rod.clone().with_gravity(0.3, DVec3::new(0.0, 0.0, -9.81)).unwrap();
        for rod in [&rod, &heavy] {
            for scheme in Scheme::ALL {
                let mut est = Estimator::new(rod, scheme, 32).unwrap();
                let mut shape = est.new_shape();
                let bad = [f64::NAN, 0.0, 0.0];
                let before = allocations();
                for i in 0..200 {
                    let v = if i % 5 == 4 { &bad[..] } else { &values[..] };
                    let _ = est.estimate_actuated(&w, None, v, &mut shape);
                }
                assert_eq!(allocations() - before, 0, "{scheme}");
            }
        }
    }
}

#[test]
fn shape_cli_takes_actuation_and_says_what_is_wrong() {
    let path = crate::common::ScratchFile::new("actuation", "tendon.toml");
    std::fs::write(
        &path,
        "length = 0.2\n[stiffness]\ntwist = 0.05\nbend_y = 0.1\nbend_z = 0.14\n[[actuator]]\nname = \"t1\"\nkind = \"tendon\"\noffset = [0.005, 0.0]\n",
    )
    .unwrap();
    let run = |extra: &[&str]| {
        crate::common::rodshape()
            .args(["shape", "--rod"])
            .arg(&*path)
            .args(["--wrench", "0,0,0,0,0,0", "--scheme", "magnus4", "--segments", "8"])
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&["--actuation", "10"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("actuation t1 10 N"));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tip: Vec<f64> = crate::common::json_f64s(&doc["positions"][8]);
    let exact = arc_tip(DVec3::new(0.0, 0.0, 10.0 * 0.005 / 0.14), 0.2);
    assert!((DVec3::from_slice(&tip) - exact).length() < 1e-12);
    for (args, says) in [
        (&["--actuation", "-2"][..], "tension -2 N is negative"),
        (&["--actuation", "1,2"][..], "2 values given for 1 actuators"),
        (&["--actuation", "x"][..], "\"x\" is not a number"),
    ] {
        let out = run(args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn the_example_tendon_rod_does_what_the_readme_says() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/tendon-rod.toml");
    let rod = Rod::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(rod.actuators.len(), 3);
    let tip = estimate(&rod, Scheme::Rk4, 32, &BaseWrench::ZERO, &[10.0, 0.0, 0.0]).tip();
    // README: "the arc of curvature tau r / EI = 0.357 1/m towards the tendon".
    let kappa = 10.0 * 0.005 / 0.14;
    assert!((kappa - 0.357f64).abs() < 1e-3);
    assert!((tip - arc_tip(DVec3::new(0.0, 0.0, kappa), rod.length)).length() < 1e-12);
    // The chamber over the distal half bends about -y there (towards +z), the base half
    // straight (point 15 is the last whose steps end before the chamber's start).
    let shape = estimate(&rod, Scheme::Rk4, 32, &BaseWrench::ZERO, &[0.0, 0.0, 1.0]);
    assert!(shape.positions[15].length() > 0.0 && shape.positions[15].z.abs() < 1e-15);
    assert!(shape.tip().z > 0.0);
}

#[test]
fn internal_loads_split_into_the_backbone_and_each_tendon() {
    use rodshape::internal::{InternalLoad, actuated_internal_loads};
    // One tendon, nothing else: the total is zero everywhere; the backbone is compressed
    // by the tension and bent by tau r; the tendon carries tau along the backbone's tangent.
    let rod = tendon_and_chamber(0.3);
    let values = [10.0, 0.0];
    let shape = estimate(&rod, Scheme::Rk4, 16, &BaseWrench::ZERO, &values);
    let mut loads = vec![InternalLoad::default(); 17];
    let mut tendons = vec![DVec3::ZERO; 17 * 2];
    actuated_internal_loads(
        &rod,
        &BaseWrench::ZERO,
        DVec3::ZERO,
        &values,
        &shape,
        &mut loads,
        &mut tendons,
    )
    .unwrap();
    for (i, l) in loads.iter().enumerate() {
        let rot = shape.rotations[i];
        let b = l.backbone.unwrap();
        assert!(
            l.force.length() < 1e-12 && l.moment.length() < 1e-12,
            "the total is zero"
        );
        assert!(
            (tendons[2 * i] - rot.x_axis * 10.0).length() < 1e-9,
            "{i}: {}",
            tendons[2 * i]
        );
        assert_eq!(tendons[2 * i + 1], DVec3::ZERO, "a chamber pulls nothing");
        assert!((b.force + rot.x_axis * 10.0).length() < 1e-9);
        assert!((b.moment - rot.z_axis * (10.0 * 0.005)).length() < 1e-12);
        let bending = l.bending_strain.unwrap();
        assert!((bending - 0.01 * 10.0 * 0.005 / 0.14).abs() < 1e-12, "{bending}");
    }
    // Values are checked as the estimator checks them.
    let e = actuated_internal_loads(
        &rod,
        &BaseWrench::ZERO,
        DVec3::ZERO,
        &[-1.0, 0.0],
        &shape,
        &mut loads,
        &mut tendons,
    );
    assert!(e.unwrap_err().to_string().contains("negative"));
    // The CLI prints both.
    let path = crate::common::ScratchFile::new("actuation", "internal.toml");
    std::fs::write(&path, rod.to_toml_string()).unwrap();
    let out = crate::common::rodshape()
        .args(["shape", "--rod"])
        .arg(&*path)
        .args([
            "--wrench",
            "0,0,0,0,0,0",
            "--segments",
            "16",
            "--internal",
            "--actuation",
            "10,0",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let tip = &doc["internal"][16];
    assert!((tip["backbone"]["moment"][2].as_f64().unwrap() - 0.05 * shape.rotations[16].z_axis.z).abs() < 1e-9);
    assert!((tip["tendons"]["t1"][0].as_f64().unwrap() - 10.0 * shape.rotations[16].x_axis.x).abs() < 1e-9);
}

#[test]
fn the_estimated_error_of_an_actuated_estimate_is_within_a_factor_of_3() {
    // The second grid of `ErrorEstimator` takes the same tensions and chamber values
    // (tests/it/error_estimate.rs: the passive rods).
    let mut cases = 0;
    for (case, rod, w, values) in mixed_cases() {
        let exact = reference_tip(&rod, &w, &values, 1e-13);
        for scheme in Scheme::DOUBLE {
            for n in [4, 8, 16, 32, 64, 128, 256] {
                let shape = estimate(&rod, scheme, n, &w, &values);
                let truth = (shape.tip() - exact).length() / rod.length;
                if !(1e-9..=1e-3).contains(&truth) {
                    continue;
                }
                let estimated = rodshape::estimator::ErrorEstimator::new(&rod, scheme, n)
                    .unwrap()
                    .tip_error(&w, None, &values, &shape)
                    .unwrap()
                    / rod.length;
                assert!(
                    (truth / 3.0..=truth * 3.0).contains(&estimated),
                    "{case}, {scheme} n = {n}: estimated {estimated:.3e} L, true {truth:.3e} L"
                );
                cases += 1;
            }
        }
    }
    assert!(cases > 20, "only {cases} cases in range");
}
