//! Hard cases, long-chain family: n = 100 000 joints (and 10^6 for `chain`).
//! Frames stay orthonormal (the drift is measured and bounded), the accuracy is
//! the scheme's own order plus round-off accumulation, and nothing but the output
//! buffer grows with n (the pass is one loop: no recursion, no per-joint allocation;
//! tests/it/no_allocation.rs counts allocations).

use crate::common;

use common::{anisotropic_rod, reference, wrench_3d};
use rodshape::{Estimator, RodShape, Scheme};

fn run(scheme: Scheme, n: usize) -> (RodShape, f64) {
    let rod = anisotropic_rod();
    let mut est = Estimator::new(&rod, scheme, n).unwrap();
    let mut s = est.new_shape();
    est.estimate(&wrench_3d(), &mut s).unwrap();
    assert!(s.is_finite(), "{scheme} n = {n}");
    let want = reference(&rod, 16, &wrench_3d());
    let tip = (s.tip() - want.tip()).length() / rod.length;
    (s, tip)
}

#[test]
fn hundred_thousand_joints_stay_orthonormal_and_accurate() {
    // Measured (the standard 3-D case of docs/MODEL.md, anisotropic bending):
    //   scheme       n=1e3 tip err   n=1e5 tip err   orthonormality drift at 1e5
    //   chain        1.82e-4 L       1.82e-6 L       2.1e-12 (no re-orthonormalisation)
    //   chain-exact  9.43e-5 L       9.44e-7 L       2.1e-12
    //   chain-mid    1.15e-7 L       1.15e-11 L      1.9e-13
    //   rk4          4.7e-15 L       6.6e-15 L       1.1e-15 (re-orthonormalised each step)
    //   rk4-quat     7.3e-15 L       6.4e-15 L       4.4e-16
    // So at 1e5 every scheme is still on its order (1 or 2) or at round-off; the
    // products of 1e5 unnormalised rotations drift by 2e-12, far below the error.
    for scheme in Scheme::DOUBLE {
        let (_, coarse) = run(scheme, 1_000);
        let (s, fine) = run(scheme, 100_000);
        let drift = s.max_orthonormality_error();
        eprintln!("{scheme}: tip error n=1e3 {coarse:.2e} L, n=1e5 {fine:.2e} L; orthonormality drift {drift:.1e}");
        match scheme {
            // First order: 100 times the joints, 1/100 of the error (within 10%).
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => {
                let ratio = coarse / fine;
                assert!((90.0..110.0).contains(&ratio), "{scheme}: ratio {ratio}");
                // Explicit products of 1e5 rotations: drift like sqrt(n) to n times 1e-16.
                assert!(drift < 1e-10, "{scheme}: drift {drift:e}");
            }
            // Second order: 1e4 times smaller (within 10%), not yet at round-off.
            Scheme::ChainMid => {
                let ratio = coarse / fine;
                assert!((9e3..1.1e4).contains(&ratio), "{scheme}: ratio {ratio}");
                assert!(drift < 1e-10, "{scheme}: drift {drift:e}");
            }
            Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Rk6 => {
                assert!(fine < 1e-11, "{scheme}: {fine:e}");
                assert!(drift < 1e-14, "{scheme}: drift {drift:e}");
            }
            Scheme::Magnus4F32 => unreachable!("not a double-precision scheme"),
        }
    }
}

#[test]
fn a_million_links_of_chain_do_not_blow_up() {
    // 10^6 links: 96 MB of shape buffer is the only thing that grows. Measured:
    // tip error 1.82e-7 L (still first order: 1/10 of n = 1e5's), drift 4.1e-12.
    let (_, at_1e5) = run(Scheme::Chain, 100_000);
    let (s, tip) = run(Scheme::Chain, 1_000_000);
    let drift = s.max_orthonormality_error();
    eprintln!("chain n=1e6: tip error {tip:.2e} L, orthonormality drift {drift:.1e}");
    let ratio = at_1e5 / tip;
    assert!((9.0..11.0).contains(&ratio), "ratio {ratio}");
    assert!(drift < 1e-10, "{drift:e}");
}
