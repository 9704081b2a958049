//! Bad rod files and bad wrenches give clear errors, never a panic or a NaN shape.

use rodshape::estimator::EstimateError;
use rodshape::wrench::WrenchError;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

#[test]
fn non_finite_wrench_is_an_error_and_leaves_the_shape_untouched() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    for scheme in Scheme::ALL {
        let mut est = Estimator::new(&rod, scheme, 8).unwrap();
        let mut shape = est.new_shape();
        est.estimate(&BaseWrench::from_array([0.0, 1.0, 0.0, 0.0, 0.0, 0.5]), &mut shape)
            .unwrap();
        let before = shape.clone();
        for (i, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY].into_iter().enumerate() {
            let mut a = [0.1; 6];
            a[(2 * i + 1) % 6] = bad;
            let err = est.estimate(&BaseWrench::from_array(a), &mut shape).unwrap_err();
            assert!(
                matches!(err, EstimateError::Wrench(WrenchError::NonFinite { .. })),
                "{err}"
            );
            assert_eq!(shape, before, "{scheme}: the shape changed on a rejected wrench");
        }
    }
}

#[test]
fn wrong_buffer_and_zero_segments_are_errors() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    assert_eq!(
        Estimator::new(&rod, Scheme::Rk4, 0).unwrap_err(),
        EstimateError::ZeroSegments
    );
    let mut est = Estimator::new(&rod, Scheme::Rk4, 8).unwrap();
    let mut wrong = Estimator::new(&rod, Scheme::Rk4, 9).unwrap().new_shape();
    let err = est.estimate(&BaseWrench::ZERO, &mut wrong).unwrap_err();
    assert_eq!(err, EstimateError::ShapeSize { expected: 9, got: 10 });
}

#[test]
fn overflowing_wrench_is_reported_not_published() {
    // 1e300 N on a 1 m rod overflows the moment arm; the estimate says so.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    for scheme in Scheme::ALL {
        let mut est = Estimator::new(&rod, scheme, 8).unwrap();
        let mut shape = est.new_shape();
        match est.estimate(
            &BaseWrench::from_array([1e300, 1e300, 1e300, 1e308, 1e308, 1e308]),
            &mut shape,
        ) {
            Ok(()) => assert!(shape.is_finite(), "{scheme}: Ok with a non-finite shape"),
            Err(e) => assert!(matches!(e, EstimateError::NonFiniteShape { .. }), "{scheme}: {e}"),
        }
    }
}

#[test]
fn malformed_rod_files_give_errors_naming_the_problem() {
    let cases = [
        ("", "length"),
        ("length = 1.0\n[stiffness\ntwist = 1", "rod file"),
        (
            "length = 0\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1",
            "`length` = 0",
        ),
        (
            "length = 1\n[stiffness]\ntwist = -1\nbend_y = 1\nbend_z = 1",
            "stiffness.twist",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = [1, -2]\nbend_z = 1",
            "stiffness.bend_y",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = [[1], [2]]\nbend_z = 1",
            "a number",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\nbend_x = 1",
            "unknown field `bend_x`",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[intrinsic]\ncurl = 1",
            "unknown field `curl`",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[intrinsic]\ntwist = inf",
            "intrinsic.twist",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[gravity]\nlinear_density = -1",
            "gravity.linear_density",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[gravity]\nlinear_density = 1\nacceleration = [0, 0, nan]",
            "gravity.acceleration",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[discretisation]\nsegments = -3",
            "segments",
        ),
        (
            "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[discretisation]\nscheme = 4",
            "scheme",
        ),
        (
            "length = \"long\"\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1",
            "length",
        ),
    ];
    for (text, needle) in cases {
        let err = Rod::from_toml_str(text).expect_err(text).to_string();
        assert!(
            err.contains(needle),
            "{text:?}: error {err:?} does not mention {needle:?}"
        );
    }
}

#[test]
fn unresolved_steps_are_flagged_not_passed_off_as_a_shape() {
    // One rk4 step for 8 radians of bending: finite, but its tip lands beyond the rod.
    let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
    let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.0, 0.0, 8.0]);
    let mut est = Estimator::new(&rod, Scheme::Rk4, 1).unwrap();
    let mut shape = est.new_shape();
    est.estimate(&w, &mut shape).unwrap();
    assert!(shape.tip().length() > 1.0, "{}", shape.tip());
    assert!(est.diagnostics().unresolved);
    // Resolved, the same load is a closed-form circle and is not flagged.
    let mut est = Estimator::new(&rod, Scheme::Rk4, 64).unwrap();
    let mut shape = est.new_shape();
    est.estimate(&w, &mut shape).unwrap();
    assert!(!est.diagnostics().unresolved);
}
