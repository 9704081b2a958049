//! The constants of the body-frame schemes' discrete maps: the Runge-Kutta tableaux
//! (`rk6`), the Magnus step's points and Hermite weights (`magnus4`, `magnus4-f32`), and
//! the series of its exponential. What the body-frame passes (`passes::body`) step by, in
//! every number.

/// An explicit Runge-Kutta tableau whose nodes are multiples of `h / POINTS`.
pub(crate) trait Tableau {
    /// Stages per step (at most [`MAX_STAGES`]).
    const STAGES: usize;
    /// Law sample points per step: stage i evaluates the law at `s + NODE[i] h / POINTS`.
    const POINTS: usize;
    /// `a_ij`, row i holding the coefficients of stages j < i.
    const A: &'static [&'static [f64]];
    /// The weights `b_i`.
    const B: &'static [f64];
    /// The nodes `c_i` times `POINTS`.
    const NODE: &'static [usize];
}

/// The most stages a tableau has.
pub(crate) const MAX_STAGES: usize = 7;

/// Butcher's seven-stage sixth-order method (Butcher 1964; Hairer, Norsett and
/// Wanner, Solving ODEs I, II.5): nodes 0, 1/3, 2/3, 1/3, 1/2, 1/2, 1.
pub(crate) struct Butcher6;

impl Tableau for Butcher6 {
    const STAGES: usize = 7;
    const POINTS: usize = 6;
    const A: &'static [&'static [f64]] = &[
        &[],
        &[1.0 / 3.0],
        &[0.0, 2.0 / 3.0],
        &[1.0 / 12.0, 1.0 / 3.0, -1.0 / 12.0],
        &[-1.0 / 16.0, 9.0 / 8.0, -3.0 / 16.0, -3.0 / 8.0],
        &[0.0, 9.0 / 8.0, -3.0 / 8.0, -3.0 / 4.0, 1.0 / 2.0],
        &[9.0 / 44.0, -9.0 / 11.0, 63.0 / 44.0, 18.0 / 11.0, 0.0, -16.0 / 11.0],
    ];
    const B: &'static [f64] = &[
        11.0 / 120.0,
        0.0,
        27.0 / 40.0,
        27.0 / 40.0,
        -4.0 / 15.0,
        -4.0 / 15.0,
        11.0 / 120.0,
    ];
    const NODE: &'static [usize] = &[0, 2, 4, 2, 3, 3, 6];
}

/// The Magnus step's points per step, as fractions of the step: the step's start,
/// the Gauss points of its first half, of the whole step, and its middle. Sample
/// point `MAGNUS_POINTS.len() * i + m` of a `magnus4` estimator is at `s_i + MAGNUS_POINTS[m] h`.
pub(crate) const MAGNUS_POINTS: [f64; 6] = [
    0.0,
    0.25 - SQRT3_12,
    0.25 + SQRT3_12,
    0.5 - 2.0 * SQRT3_12,
    0.5,
    0.5 + 2.0 * SQRT3_12,
];

/// sqrt(3) / 12: half the distance of a Gauss point from the middle of a unit interval, halved.
pub(crate) const SQRT3_12: f64 = 0.144_337_567_297_406_43;

/// The Hermite cubic through (0, y0, y0') and (1, y1, y1') at c: the weights of
/// `y0`, `h y0'`, `y1`, `h y1'`.
pub(crate) const fn hermite(c: f64) -> [f64; 4] {
    let (c2, c3) = (c * c, c * c * c);
    [
        2.0 * c3 - 3.0 * c2 + 1.0,
        c3 - 2.0 * c2 + c,
        -2.0 * c3 + 3.0 * c2,
        c3 - c2,
    ]
}

/// cos y as a polynomial in y^2 (Taylor to y^14), highest term first.
pub(crate) const COS_SERIES: [f64; 8] = [
    -1.0 / 87_178_291_200.0,
    1.0 / 479_001_600.0,
    -1.0 / 3_628_800.0,
    1.0 / 40_320.0,
    -1.0 / 720.0,
    1.0 / 24.0,
    -0.5,
    1.0,
];

/// sin(y) / y as a polynomial in y^2 (Taylor to y^14), highest term first.
pub(crate) const SINC_SERIES: [f64; 8] = [
    -1.0 / 1_307_674_368_000.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 39_916_800.0,
    1.0 / 362_880.0,
    -1.0 / 5040.0,
    1.0 / 120.0,
    -1.0 / 6.0,
    1.0,
];
