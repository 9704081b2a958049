//! Internal loads along the rod (`rodshape::internal`): checked against the
//! constitutive law read off the shape itself (curvature from the frames by finite
//! differences, stretch from the point spacing), and against closed forms.

use crate::common;

use glam::{DMat3, DVec3};
use rodshape::internal::{InternalLoad, StrainExcess, internal_loads, strain_excess};
use rodshape::{BaseWrench, Estimator, Profile, Rod, RodShape, Scheme};

fn loads(rod: &Rod, w: &BaseWrench, s: &RodShape) -> Vec<InternalLoad> {
    let mut out = vec![InternalLoad::default(); s.positions.len()];
    internal_loads(rod, w, rod.default_gravity(), s, &mut out).unwrap();
    out
}

/// The strain `theta` at interior point i from central differences of the frames:
/// `[theta x] = F^T F'`.
fn strain_from_frames(s: &RodShape, h: f64, i: usize) -> DVec3 {
    let d = (s.rotations[i + 1] - s.rotations[i - 1]) * (0.5 / h);
    let w: DMat3 = s.rotations[i].transpose() * d;
    DVec3::new(
        w.y_axis.z - w.z_axis.y,
        w.z_axis.x - w.x_axis.z,
        w.x_axis.y - w.y_axis.x,
    ) * 0.5
}

#[test]
fn internal_moment_satisfies_the_constitutive_law_along_the_rod() {
    // F^T m(s) = diag(k) (theta - theta_hat) at every point, theta read from the
    // shape's frames; with weight the moment comes from the integral of the positions.
    let cases = [
        ("anisotropic", common::anisotropic_rod(), common::wrench_3d()),
        (
            "heavy",
            common::heavy_rod(),
            BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]),
        ),
        ("tapered", common::tapered_rod(), common::wrench_3d()),
    ];
    for (case, rod, w) in cases {
        // The mismatch is the finite differences' O(h^2) truncation: it falls 4x per halving.
        let mismatch = |n: usize| {
            let h = rod.length / n as f64;
            let s = common::shape(&rod, Scheme::Rk4, n, &w);
            let l = loads(&rod, &w, &s);
            let mut worst: f64 = 0.0;
            for (i, load) in l.iter().enumerate().take(n).skip(1) {
                let sa = i as f64 * h;
                let theta = strain_from_frames(&s, h, i) - rod.intrinsic_at(sa);
                let want = rod.stiffness_at(sa) * theta;
                let got = s.rotations[i].transpose() * load.moment;
                worst = worst.max((got - want).length() / (w.moment.length() + w.force.length()));
            }
            // The force: f_b - q s exactly; the moment at the base is m_b.
            let q = rod.active_gravity().unwrap_or(DVec3::ZERO);
            for x in &l {
                assert!((x.force - (w.force - q * x.arc_length)).length() < 1e-14);
            }
            assert_eq!(l[0].moment, w.moment);
            worst
        };
        let (coarse, fine) = (mismatch(512), mismatch(1024));
        eprintln!(
            "{case:12}: worst |F^T m - k theta| / |w| = {coarse:.1e} (h = L/512), {fine:.1e} (L/1024), ratio {:.2}",
            coarse / fine
        );
        assert!(fine < 1e-5, "{case}: {fine:e}");
        assert!((3.6..4.4).contains(&(coarse / fine)), "{case}: {coarse:e} -> {fine:e}");
    }
}

#[test]
fn the_tip_moment_of_a_weightless_rod_is_the_applied_tip_moment() {
    let rod = common::anisotropic_rod();
    let (f_t, m_t) = (DVec3::new(0.2, -1.0, 0.5), DVec3::new(0.3, 0.1, -0.4));
    // Find the base wrench of this tip load by a fixed point on the tip position.
    let mut est = Estimator::new(&rod, Scheme::Rk4, 64).unwrap();
    let mut s = est.new_shape();
    let mut tip = DVec3::X;
    for _ in 0..200 {
        est.estimate(&BaseWrench::from_tip_load(f_t, m_t, tip), &mut s).unwrap();
        tip = s.tip();
    }
    let w = BaseWrench::from_tip_load(f_t, m_t, tip);
    est.estimate(&w, &mut s).unwrap();
    let l = loads(&rod, &w, &s);
    let last = l.last().unwrap();
    assert!((last.moment - m_t).length() < 1e-12, "{}", last.moment);
    assert!((last.force - f_t).length() < 1e-15);
}

#[test]
fn axial_and_bending_strain_at_the_surface() {
    let (ea, r) = (40.0, 0.02);
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5])
        .unwrap()
        .with_extension(Some(Profile::Uniform(ea)), None, None)
        .unwrap()
        .with_section(Some(r), Some(0.05))
        .unwrap();
    // Tension P and a pure moment M about z: uniform strain P/EA, curvature M/EI_z.
    let (p, m) = (2.0, 3.0);
    let w = BaseWrench::from_array([p, 0.0, 0.0, 0.0, 0.0, m]);
    for scheme in Scheme::ALL {
        let s = common::shape(&rod, scheme, 16, &w);
        let l = loads(&rod, &w, &s);
        for x in &l {
            // The force stays along the rod's axis only at the base (the rod curls): its
            // component along the local tangent gives the axial strain.
            let rot_index = (x.arc_length / (1.0 / 16.0)).round() as usize;
            let local = s.rotations[rot_index].transpose() * x.force;
            assert!((x.axial_strain - local.x / ea).abs() < 1e-15, "{scheme}");
            // Pure moment M about z, and the force's moment: the local bending moment.
            let lm = s.rotations[rot_index].transpose() * x.moment;
            let want = r * (lm.y / 1.0).hypot(lm.z / 1.5);
            assert!((x.bending_strain.unwrap() - want).abs() < 1e-15, "{scheme}");
        }
        // At the base: P/EA and r M / EI_z exactly.
        assert!((l[0].axial_strain - p / ea).abs() < 1e-15);
        assert!((l[0].bending_strain.unwrap() - r * m / 1.5).abs() < 1e-15);
        assert!((l[0].surface_strain.unwrap() - (p / ea + r * m / 1.5)).abs() < 1e-15);
        // 0.05 + 0.04 > max_strain 0.05: flagged, at the worst point.
        let e: StrainExcess = strain_excess(&rod, &l).unwrap();
        assert!(e.strain > 0.05 && e.limit == 0.05, "{e:?}");
        let worst = l.iter().map(|x| x.surface_strain.unwrap()).fold(0.0, f64::max);
        assert_eq!(e.strain, worst);
    }
    // Under the limit: nothing flagged; no limit or no radius: nothing either.
    let gentle = BaseWrench::from_array([0.1, 0.0, 0.0, 0.0, 0.0, 0.1]);
    let s = common::shape(&rod, Scheme::Rk4, 16, &gentle);
    assert_eq!(strain_excess(&rod, &loads(&rod, &gentle, &s)), None);
    let bare = common::anisotropic_rod();
    let s = common::shape(&bare, Scheme::Rk4, 16, &w);
    let l = loads(&bare, &w, &s);
    assert!(l[3].bending_strain.is_none() && l[3].surface_strain.is_none());
    assert_eq!(strain_excess(&bare, &l), None);
}

#[test]
fn bad_sizes_and_values_are_errors() {
    let rod = common::anisotropic_rod();
    let s = common::shape(&rod, Scheme::Rk4, 8, &common::wrench_3d());
    let mut short = vec![InternalLoad::default(); 3];
    let e = internal_loads(&rod, &common::wrench_3d(), DVec3::ZERO, &s, &mut short).unwrap_err();
    assert!(e.to_string().contains("9 points"), "{e}");
    let mut out = vec![InternalLoad::default(); 9];
    let nan = BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(internal_loads(&rod, &nan, DVec3::ZERO, &s, &mut out).is_err());
    let e = internal_loads(&rod, &common::wrench_3d(), DVec3::splat(f64::INFINITY), &s, &mut out).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}
