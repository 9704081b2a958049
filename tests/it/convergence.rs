//! Measured orders of convergence of each scheme against the high-accuracy
//! reference (adaptive Dormand-Prince, computed here), on 3-D cases with
//! anisotropic stiffness, weight, intrinsic strain and taper.

use crate::common;

use rodshape::reference::reference_shape;
use rodshape::{BaseWrench, Rod, Scheme};

use common::{errors, reference, shape};

/// Segment counts over which each scheme's order is measured: fine enough to be
/// asymptotic, coarse enough that rk4's error stays far above the reference's.
fn ladder(scheme: Scheme) -> [usize; 4] {
    match scheme {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => [64, 128, 256, 512],
        Scheme::ChainMid => [32, 64, 128, 256],
        Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 => [8, 16, 32, 64],
        Scheme::Rk6 => [4, 8, 16, 32],
        // Above its round-off floor (about 1e-7 L per step): tests/it/single_precision.rs.
        Scheme::Magnus4F32 => [2, 4, 8, 16],
    }
}

/// Observed orders log2(e(n) / e(2n)) of the tip error and of the worst error along the rod.
fn orders(rod: &Rod, w: &BaseWrench, scheme: Scheme) -> Vec<(usize, f64, f64, f64)> {
    let ns = ladder(scheme);
    let errs: Vec<(f64, f64)> = ns
        .iter()
        .map(|&n| errors(&shape(rod, scheme, n, w), &reference(rod, n, w), rod.length))
        .collect();
    (1..ns.len())
        .map(|i| {
            let (t0, m0) = errs[i - 1];
            let (t1, m1) = errs[i];
            (ns[i], t1, (t0 / t1).log2(), (m0 / m1).log2())
        })
        .collect()
}

fn assert_order(case: &str, rod: &Rod, w: &BaseWrench) {
    for scheme in Scheme::DOUBLE {
        let measured = orders(rod, w, scheme);
        let expected = scheme.order() as f64;
        // The finest pair decides; it must be within 0.25 of the theoretical order.
        let (n, tip_err, tip_order, max_order) = *measured.last().unwrap();
        // Shown with `cargo test --test convergence -- --nocapture` (the table of docs/accuracy-and-time.md).
        eprintln!(
            "{case:12} {scheme:12} n {n:4}  tip error {tip_err:9.2e}  order tip {tip_order:.2} max {max_order:.2}"
        );
        assert!(
            (tip_order - expected).abs() < 0.25 && (max_order - expected).abs() < 0.25,
            "{case}, {scheme}: at n = {n} tip error {tip_err:e}, orders (n, err, tip, max) {measured:?}, expected {expected}"
        );
    }
}

#[test]
fn reference_is_far_finer_than_any_scheme() {
    // Halving the reference tolerance changes it by far less than rk4's finest error here.
    let rod = common::anisotropic_rod();
    let w = common::wrench_3d();
    let a = reference_shape(&rod, &w, 64, 1e-13).unwrap().0;
    let b = reference_shape(&rod, &w, 64, 1e-15).unwrap().0;
    let (tip, max) = errors(&a, &b, rod.length);
    assert!(
        tip < 1e-12 && max < 1e-12,
        "reference tolerance sensitivity {tip:e} {max:e}"
    );
    let (rk4_tip, _) = errors(&shape(&rod, Scheme::Rk4, 64, &w), &b, rod.length);
    assert!(
        rk4_tip > 100.0 * tip,
        "rk4 at 64 steps {rk4_tip:e} vs reference {tip:e}"
    );
}

#[test]
fn orders_on_a_3d_anisotropic_case() {
    assert_order("anisotropic", &common::anisotropic_rod(), &common::wrench_3d());
}

#[test]
fn orders_with_gravity() {
    let w = BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]);
    assert_order("gravity", &common::heavy_rod(), &w);
}

#[test]
fn orders_with_intrinsic_curvature() {
    assert_order("intrinsic", &common::curved_rod(), &common::wrench_3d());
}

#[test]
fn orders_on_a_tapered_rod() {
    assert_order("tapered", &common::tapered_rod(), &common::wrench_3d());
}

#[test]
fn chain_exact_and_chain_are_both_first_order_with_a_fixed_ratio() {
    // The exact joint balance is not more accurate than eq. 34 as an approximation
    // of the continuum; it was expected "within a few percent" of it. Measured
    // here: both first order with an error ratio fixed in n, but chain-exact's
    // error is 0.73 of chain's on the standard 3-D case and 0.52 on the anisotropic
    // one (docs/MODEL.md, chain-exact).
    let cases = [
        ("theory", Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap(), (0.70, 0.75)),
        ("anisotropic", common::anisotropic_rod(), (0.45, 0.60)),
    ];
    for (case, rod, (lo, hi)) in cases {
        let w = common::wrench_3d();
        let ratio = |n| {
            let r = reference(&rod, n, &w);
            let (chain, _) = errors(&shape(&rod, Scheme::Chain, n, &w), &r, 1.0);
            let (exact, _) = errors(&shape(&rod, Scheme::ChainExact, n, &w), &r, 1.0);
            eprintln!(
                "{case:12} n {n:5}: chain {chain:.3e}, chain-exact {exact:.3e}, ratio {:.3}",
                exact / chain
            );
            exact / chain
        };
        let (coarse, fine) = (ratio(200), ratio(2000));
        assert!((fine / coarse - 1.0).abs() < 0.05, "{case}: ratio {coarse} -> {fine}");
        assert!((lo..hi).contains(&fine), "{case}: chain-exact / chain = {fine}");
    }
}

#[test]
fn orders_with_stretch_and_shear() {
    // EA, GA_y, GA_z of 20, 10, 15 N under forces of 2 N: strains of 0.1 to 0.2.
    let rod = common::anisotropic_rod()
        .with_extension(
            Some(rodshape::Profile::Uniform(20.0)),
            Some(rodshape::Profile::Uniform(10.0)),
            Some(rodshape::Profile::Uniform(15.0)),
        )
        .unwrap();
    assert_order("cosserat", &rod, &common::wrench_3d());
}

#[test]
fn orders_with_tapered_stretch_and_shear_and_gravity() {
    use rodshape::Profile;
    let rod = common::heavy_rod()
        .with_extension(
            Some(Profile::Stations(vec![30.0, 10.0])),
            Some(Profile::Uniform(8.0)),
            None,
        )
        .unwrap();
    assert_order(
        "cosserat+g",
        &rod,
        &BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]),
    );
}
