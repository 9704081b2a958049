//! What tests/it/uncertainty.rs, tests/it/uncertainty_linear.rs and tests/it/tangents.rs compare
//! with: the rods of every kind, Gaussian draws, a correlated covariance and its Cholesky
//! factor, Frobenius distances, sample covariances, `J S J^T`, and the tip of a reference
//! shape.
#![allow(dead_code)]

use glam::{DMat3, DVec3};
use rodshape::covariance::Matrix6;
use rodshape::reference::reference_shape;
use rodshape::rng::Rng;
use rodshape::uncertainty::rotation_vector;
use rodshape::{BaseWrench, Profile, Rod};

/// A rod of every kind the sensitivity passes are tested on: plain, heavy, curved, tapered
/// (stations) and stretchable.
pub fn rods() -> Vec<(&'static str, Rod)> {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    vec![
        ("plain", plain.clone()),
        (
            "heavy",
            plain.clone().with_gravity(0.5, DVec3::new(0.0, -3.0, -9.81)).unwrap(),
        ),
        (
            "curved",
            plain
                .clone()
                .with_intrinsic(Profile::Uniform(0.5), Profile::Uniform(1.0), Profile::Uniform(-0.8))
                .unwrap(),
        ),
        (
            "tapered",
            plain
                .clone()
                .with_stiffness(
                    Profile::Stations(vec![1.4, 0.7]),
                    Profile::Stations(vec![2.0, 1.0, 0.5]),
                    Profile::Uniform(1.5),
                )
                .unwrap(),
        ),
        (
            "cosserat",
            plain
                .with_extension(Some(Profile::Uniform(50.0)), Some(Profile::Uniform(30.0)), None)
                .unwrap(),
        ),
    ]
}

/// The gravities a rod's estimate is taken under: the rod file's (`None`) and, when the
/// rod has a mass, a sample's own.
pub fn gravities(rod: &Rod) -> Vec<Option<DVec3>> {
    let mut g = vec![None];
    if rod.linear_density().is_some() {
        g.push(Some(DVec3::new(2.0, -9.0, 1.0)));
    }
    g
}

pub fn gaussian(rng: &mut Rng) -> f64 {
    rng.normal()
}

/// A correlated 6 x 6 covariance `A A^T` with these scales per axis.
pub fn correlated(scale: [f64; 6], rng: &mut Rng) -> Matrix6 {
    let a: [[f64; 6]; 6] =
        std::array::from_fn(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.3 * gaussian(rng) }));
    std::array::from_fn(|i| {
        std::array::from_fn(|j| scale[i] * scale[j] * (0..6).map(|k| a[i][k] * a[j][k]).sum::<f64>())
    })
}

/// Lower Cholesky factor of a 6 x 6 SPD matrix (to draw correlated samples).
pub fn cholesky(m: &Matrix6) -> Matrix6 {
    let mut l = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            l[i][j] = if i == j {
                (m[i][i] - s).sqrt()
            } else {
                (m[i][j] - s) / l[j][j]
            };
        }
    }
    l
}

pub fn frobenius(m: &DMat3) -> f64 {
    m.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt()
}

pub fn relative(got: &DMat3, want: &DMat3) -> f64 {
    frobenius(&(*got - *want)) / frobenius(want)
}

/// Sample covariance of 3-vectors.
pub fn sample_covariance(v: &[DVec3]) -> DMat3 {
    let n = v.len() as f64;
    let mean = v.iter().copied().sum::<DVec3>() / n;
    let mut c = DMat3::ZERO;
    for x in v {
        let d = *x - mean;
        c += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    c * (1.0 / (n - 1.0))
}

/// `J S J^T` for a 3 x 6 Jacobian (rows) and a 6 x 6 covariance.
pub fn sandwich(j: &[[f64; 6]; 3], s: &Matrix6) -> DMat3 {
    let e = |a: usize, b: usize| -> f64 {
        (0..6)
            .map(|k| (0..6).map(|l| j[a][k] * s[k][l] * j[b][l]).sum::<f64>())
            .sum()
    };
    DMat3::from_cols(
        DVec3::new(e(0, 0), e(1, 0), e(2, 0)),
        DVec3::new(e(0, 1), e(1, 1), e(2, 1)),
        DVec3::new(e(0, 2), e(1, 2), e(2, 2)),
    )
}

/// Tip position and rotation vector (in the nominal tip frame) of a reference shape.
pub fn reference_tip(rod: &Rod, w: &BaseWrench, nominal_tip: &DMat3) -> (DVec3, DVec3) {
    let (shape, _) = reference_shape(rod, w, 4, 1e-11).unwrap();
    (
        shape.tip(),
        rotation_vector(&(nominal_tip.transpose() * shape.tip_rotation())),
    )
}
