//! The constitutive law per sample point, monomorphised so that effects a rod
//! does not have cost nothing: a uniform rod stores no per-point arrays, a
//! rod without intrinsic strain never adds it, and an inextensible, unshearable
//! rod never computes a stretch or shear strain.

use glam::DVec3;

/// Compliance (inverse stiffness, already scaled to the scheme's segment or step)
/// at the scheme's sample point `j`.
pub(crate) trait Compliance {
    /// `diag(k)^-1` as a vector, at sample point `j`.
    fn at(&self, j: usize) -> DVec3;
}

/// Intrinsic strain (already scaled like the compliance) at sample point `j`.
pub(crate) trait Intrinsic {
    /// False for [`NoIntrinsic`]: the kernels then skip the addition at compile time.
    const PRESENT: bool;
    /// The intrinsic strain at sample point `j`.
    fn at(&self, j: usize) -> DVec3;
}

/// Stretch and shear compliance `[1/EA, 1/GA_y, 1/GA_z]` (1/N) at sample point `j`
/// (Cosserat rod: the centreline rate `p' = F v`, `v = e_x + diag(EA, GA_y, GA_z)^-1 F^T n`).
pub(crate) trait Extension {
    /// False for [`NoExtension`]: the kernels then take `p' = F e_x` at compile time.
    const PRESENT: bool;
    /// The compliance at sample point `j`.
    fn at(&self, j: usize) -> DVec3;
    /// The largest compliance over the rod, 1/N (0 when absent).
    fn max_compliance(&self) -> f64;
}

/// An inextensible, unshearable (Kirchhoff) rod.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NoExtension;

/// The same stretch and shear compliance everywhere.
#[derive(Clone, Debug)]
pub(crate) struct UniformExtension(pub DVec3);

/// Stretch and shear compliance per sample point, and its largest component.
#[derive(Clone, Debug)]
pub(crate) struct TableExtension(pub Vec<DVec3>, pub f64);

impl Extension for NoExtension {
    const PRESENT: bool = false;
    #[inline(always)]
    fn at(&self, _j: usize) -> DVec3 {
        DVec3::ZERO
    }
    #[inline(always)]
    fn max_compliance(&self) -> f64 {
        0.0
    }
}

impl Extension for UniformExtension {
    const PRESENT: bool = true;
    #[inline(always)]
    fn at(&self, _j: usize) -> DVec3 {
        self.0
    }
    #[inline(always)]
    fn max_compliance(&self) -> f64 {
        self.0.max_element()
    }
}

impl Extension for TableExtension {
    const PRESENT: bool = true;
    #[inline(always)]
    fn at(&self, j: usize) -> DVec3 {
        self.0[j]
    }
    #[inline(always)]
    fn max_compliance(&self) -> f64 {
        self.1
    }
}

/// The same compliance everywhere.
#[derive(Clone, Debug)]
pub(crate) struct UniformCompliance(pub DVec3);

/// Compliance per sample point (tapered rods).
#[derive(Clone, Debug)]
pub(crate) struct TableCompliance(pub Vec<DVec3>);

/// A naturally straight rod.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NoIntrinsic;

/// The same intrinsic strain everywhere.
#[derive(Clone, Debug)]
pub(crate) struct UniformIntrinsic(pub DVec3);

/// Intrinsic strain per sample point.
#[derive(Clone, Debug)]
pub(crate) struct TableIntrinsic(pub Vec<DVec3>);

impl Compliance for UniformCompliance {
    #[inline(always)]
    fn at(&self, _j: usize) -> DVec3 {
        self.0
    }
}

impl Compliance for TableCompliance {
    #[inline(always)]
    fn at(&self, j: usize) -> DVec3 {
        self.0[j]
    }
}

impl Intrinsic for NoIntrinsic {
    const PRESENT: bool = false;
    #[inline(always)]
    fn at(&self, _j: usize) -> DVec3 {
        DVec3::ZERO
    }
}

impl Intrinsic for UniformIntrinsic {
    const PRESENT: bool = true;
    #[inline(always)]
    fn at(&self, _j: usize) -> DVec3 {
        self.0
    }
}

impl Intrinsic for TableIntrinsic {
    const PRESENT: bool = true;
    #[inline(always)]
    fn at(&self, j: usize) -> DVec3 {
        self.0[j]
    }
}

/// Strain from the local moment: `theta = theta_hat + diag(k)^-1 (F^T tau)`
/// (docs/MODEL.md, the rod: eq. 15 solved for theta).
#[inline(always)]
pub(crate) fn strain<K: Compliance, H: Intrinsic>(k: &K, h: &H, j: usize, local_moment: DVec3) -> DVec3 {
    if H::PRESENT {
        h.at(j) + k.at(j) * local_moment
    } else {
        k.at(j) * local_moment
    }
}

/// The compliance data of an estimator, chosen once when it is built.
#[derive(Clone, Debug)]
pub(crate) enum ComplianceData {
    Uniform(UniformCompliance),
    Table(TableCompliance),
}

/// The intrinsic-strain data of an estimator, chosen once when it is built.
#[derive(Clone, Debug)]
pub(crate) enum IntrinsicData {
    None,
    Uniform(UniformIntrinsic),
    Table(TableIntrinsic),
}

impl ComplianceData {
    /// `scale / k(s_j)` at the given sample points, stored only when the rod is tapered.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64], scale: f64) -> Self {
        if rod.has_uniform_stiffness() {
            Self::Uniform(UniformCompliance(scale / rod.stiffness_at(0.0)))
        } else {
            Self::Table(TableCompliance(
                points.iter().map(|s| scale / rod.stiffness_at(*s)).collect(),
            ))
        }
    }
}

impl IntrinsicData {
    /// `scale * theta_hat(s_j)` at the given sample points; nothing when the rod has none.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64], scale: f64) -> Self {
        if rod.active_intrinsic().is_none() {
            Self::None
        } else if rod.has_uniform_intrinsic() {
            Self::Uniform(UniformIntrinsic(rod.intrinsic_at(0.0) * scale))
        } else {
            Self::Table(TableIntrinsic(
                points.iter().map(|s| rod.intrinsic_at(*s) * scale).collect(),
            ))
        }
    }
}

/// The stretch and shear data of an estimator, chosen once when it is built.
#[derive(Clone, Debug)]
pub(crate) enum ExtensionData {
    None,
    Uniform(UniformExtension),
    Table(TableExtension),
}

impl ExtensionData {
    /// `[1/EA, 1/GA_y, 1/GA_z](s_j)` at the given sample points (0 for an absent
    /// strain); nothing when the rod neither stretches nor shears.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64]) -> Self {
        if !rod.has_extension() {
            Self::None
        } else if rod.has_uniform_extension() {
            Self::Uniform(UniformExtension(rod.extension_compliance_at(0.0)))
        } else {
            let table: Vec<DVec3> = points.iter().map(|s| rod.extension_compliance_at(*s)).collect();
            let max = table.iter().map(|c| c.max_element()).fold(0.0, f64::max);
            Self::Table(TableExtension(table, max))
        }
    }

    /// The largest compliance over the rod, 1/N (0 when absent): bounds the stretch.
    pub(crate) fn max_compliance(&self) -> f64 {
        match self {
            Self::None => 0.0,
            Self::Uniform(e) => e.max_compliance(),
            Self::Table(e) => e.max_compliance(),
        }
    }
}
