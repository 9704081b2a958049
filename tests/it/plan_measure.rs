//! The planner measured on this machine (`Plan::measure`): every configuration timed, and
//! the errors it reports the real ones, against the adaptive reference. No timing
//! threshold: machines are noisy. (A unit test of `plan` once: there it built the adaptive
//! reference and every scheme's passes a second time, for the unit-test harness.)

use rodshape::plan::{Plan, TimingOptions, design_wrenches, shape_errors};
use rodshape::reference::{DEFAULT_TOLERANCE, reference_shape};
use rodshape::{Estimator, Rod, Scheme};

#[test]
fn measuring_on_this_machine_gives_real_errors_and_times() {
    // No timing thresholds (machines are noisy): only that it measured, and
    // that the errors it reports are the real ones.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let wrenches = design_wrenches(&rod);
    let plan = Plan::measure(&rod, &wrenches, 20_000.0, 0.0, &TimingOptions::QUICK).unwrap();
    assert!(
        plan.measurements()
            .iter()
            .all(|m| m.ns_median > 0.0 && m.ns_p99 >= m.ns_median)
    );
    let rk4_16 = plan
        .measurements()
        .iter()
        .find(|m| m.scheme == Scheme::Rk4 && m.segments == 16)
        .unwrap();
    let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
    let mut shape = est.new_shape();
    est.estimate(&wrenches[0], &mut shape).unwrap();
    let (reference, _) = reference_shape(&rod, &wrenches[0], 16, DEFAULT_TOLERANCE).unwrap();
    let (tip, _) = shape_errors(&shape, &reference, 1.0);
    assert!(rk4_16.tip_error >= tip && tip > 0.0);
    // A plan answers both questions.
    let best = plan.best_within(1e9, 1.0).unwrap();
    assert!(best.tip_error <= rk4_16.tip_error);
    assert!(plan.cheapest_reaching(1e-3).is_ok());
}
