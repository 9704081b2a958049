//! The constitutive law per sample point, monomorphised so that effects a rod
//! does not have cost nothing: a rod without intrinsic strain never adds it, and an
//! inextensible, unshearable rod never computes a stretch or shear strain. Every part
//! present is a table at the scheme's sample points (a uniform rod's value repeated).

use glam::DVec3;

use crate::number::Vector;

/// The law at a scheme's sample points, as a pass reads it in its number `V`: the
/// compliance (in `V`: a jet pass carries its derivative along the stiffness), the
/// intrinsic strain and the stretch and shear compliance (constants), and the weight.
/// [`Parts`] is the estimator's, resolved at compile time so that an effect the rod does
/// not have costs nothing; `uncertainty` has one decided at run time (one pass per scheme).
pub(crate) trait Law<V: Vector> {
    /// `diag(k)^-1` at sample point `j`, in the scheme's unit.
    fn compliance(&self, j: usize) -> V;
    /// The intrinsic strain at `j` (scheme's unit); `None` for a straight rod.
    fn intrinsic(&self, j: usize) -> Option<DVec3>;
    /// The stretch and shear compliance `[1/EA, 1/GA_y, 1/GA_z]` at `j`, 1/N; `None` for
    /// a Kirchhoff rod (`p' = F e_x`).
    fn extension(&self, j: usize) -> Option<DVec3>;
    /// The largest stretch or shear compliance over the rod, 1/N (0 when absent).
    fn max_extension(&self) -> f64;
    /// The weight per link (chains) or per length (integrators); `None` without.
    fn weight(&self) -> Option<DVec3>;
    /// The tendons' offsets and this sample's tensions; `None` for a rod without tendons
    /// (or with every tension zero).
    fn tendons(&self) -> Option<Tendons<'_>>;
    /// The derivative part of the intrinsic strain at `j` (a number whose value is zero):
    /// a sensitivity pass's change of the chambers' values (`uncertainty::sensitivity`);
    /// `None` (every law but that pass's) adds nothing.
    #[inline(always)]
    fn intrinsic_change(&self, _j: usize) -> Option<V> {
        None
    }
    /// The derivative part of tendon `i`'s tension (`i` indexes [`Tendons::list`]; a
    /// number whose value is zero), as [`Law::intrinsic_change`].
    #[inline(always)]
    fn tension_change(&self, _i: usize) -> Option<V::R> {
        None
    }
}

/// One tendon this sample: its offset in the cross-section (body frame, `[0, y, z]`, m)
/// and its tension, N (> 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tendon {
    /// Offset from the centreline, body frame, m.
    pub offset: DVec3,
    /// Tension, N.
    pub tension: f64,
}

/// The tendons a pass takes (docs/MODEL.md, "Tendons and chambers").
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tendons<'a> {
    /// The tendons with a tension this sample.
    pub list: &'a [Tendon],
    /// `1 / scale`: a strain in the scheme's unit times this is the strain per length
    /// (the chains' unit is per link: `1 / l`; the integrators' `1`).
    pub per_length: f64,
}

/// Compliance (inverse stiffness, already scaled to the scheme's segment or step)
/// at the scheme's sample point `j`.
pub(crate) trait Compliance {
    /// `diag(k)^-1` as a vector, at sample point `j`.
    fn at(&self, j: usize) -> DVec3;
}

/// Intrinsic strain (already scaled like the compliance) at sample point `j`.
pub(crate) trait Intrinsic {
    /// The intrinsic strain at sample point `j`; `None` ([`NoIntrinsic`]) skips its
    /// addition at compile time.
    fn at(&self, j: usize) -> Option<DVec3>;
}

/// Stretch and shear compliance `[1/EA, 1/GA_y, 1/GA_z]` (1/N) at sample point `j`
/// (Cosserat rod: the centreline rate `p' = F v`, `v = e_x + diag(EA, GA_y, GA_z)^-1 F^T n`).
pub(crate) trait Extension {
    /// The compliance at sample point `j`; `None` ([`NoExtension`]) takes `p' = F e_x`
    /// at compile time.
    fn at(&self, j: usize) -> Option<DVec3>;
    /// The largest compliance over the rod, 1/N (0 when absent).
    fn max_compliance(&self) -> f64;
}

/// The weight a pass takes: [`NoWeight`] or [`Weighted`] (compile time), or an
/// `Option<DVec3>` (run time).
pub(crate) trait Weight {
    /// The weight per link or per length, base frame; `None` without.
    fn get(&self) -> Option<DVec3>;
}

/// A weightless rod (or zero gravity).
#[derive(Clone, Copy, Debug)]
pub(crate) struct NoWeight;

/// A rod with this weight per link (chains) or per length (integrators).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Weighted(pub DVec3);

impl Weight for NoWeight {
    #[inline(always)]
    fn get(&self) -> Option<DVec3> {
        None
    }
}

impl Weight for Weighted {
    #[inline(always)]
    fn get(&self) -> Option<DVec3> {
        Some(self.0)
    }
}

impl Weight for Option<DVec3> {
    #[inline(always)]
    fn get(&self) -> Option<DVec3> {
        *self
    }
}

/// The estimator's law: each part its own type, so that each combination is its own
/// monomorphised pass.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Parts<'a, K, H, E, W> {
    /// The compliance.
    pub k: &'a K,
    /// The intrinsic strain.
    pub hat: &'a H,
    /// The stretch and shear compliance.
    pub ext: &'a E,
    /// The weight.
    pub weight: W,
}

/// The estimator's law for a sample whose tendons pull: `law` with `tendons`. Its own
/// build of each pass (over the tables alone: `estimator`), so that the passes of a rod
/// without tendons hold no trace of them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WithTendons<'a, L> {
    /// The rest of the law.
    pub law: L,
    /// This sample's tendons.
    pub tendons: Tendons<'a>,
}

impl<V: Vector, L: Law<V>> Law<V> for WithTendons<'_, L> {
    #[inline(always)]
    fn compliance(&self, j: usize) -> V {
        self.law.compliance(j)
    }
    #[inline(always)]
    fn intrinsic(&self, j: usize) -> Option<DVec3> {
        self.law.intrinsic(j)
    }
    #[inline(always)]
    fn extension(&self, j: usize) -> Option<DVec3> {
        self.law.extension(j)
    }
    #[inline(always)]
    fn max_extension(&self) -> f64 {
        self.law.max_extension()
    }
    #[inline(always)]
    fn weight(&self) -> Option<DVec3> {
        self.law.weight()
    }
    #[inline(always)]
    fn tendons(&self) -> Option<Tendons<'_>> {
        Some(self.tendons)
    }
}

impl<V: Vector, K: Compliance, H: Intrinsic, E: Extension, W: Weight> Law<V> for Parts<'_, K, H, E, W> {
    #[inline(always)]
    fn compliance(&self, j: usize) -> V {
        V::cst(self.k.at(j))
    }
    #[inline(always)]
    fn intrinsic(&self, j: usize) -> Option<DVec3> {
        self.hat.at(j)
    }
    #[inline(always)]
    fn extension(&self, j: usize) -> Option<DVec3> {
        self.ext.at(j)
    }
    #[inline(always)]
    fn max_extension(&self) -> f64 {
        self.ext.max_compliance()
    }
    #[inline(always)]
    fn weight(&self) -> Option<DVec3> {
        self.weight.get()
    }
    #[inline(always)]
    fn tendons(&self) -> Option<Tendons<'_>> {
        None
    }
}

/// The entry of a per-point table at `j`: none (empty), uniform (one) or `v[j]`.
#[inline(always)]
pub(crate) fn pick<X: Copy>(v: &[X], j: usize) -> Option<X> {
    match v.len() {
        0 => None,
        1 => Some(v[0]),
        _ => Some(v[j]),
    }
}

/// A law decided at run time: each part a table that is empty (absent), one entry
/// (uniform) or one per sample point; the compliance in the pass's number.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tables<'a, V: Vector> {
    /// The compliance: one entry (uniform) or one per point.
    pub comp: &'a [V],
    /// The intrinsic strain.
    pub hat: &'a [DVec3],
    /// The stretch and shear compliance.
    pub ext: &'a [DVec3],
    /// The largest stretch or shear compliance, 1/N.
    pub max_ext: f64,
    /// The weight.
    pub weight: Option<DVec3>,
    /// The tendons.
    pub tendons: Option<Tendons<'a>>,
    /// The intrinsic strain's derivative part per point (empty: none; one: uniform).
    pub dhat: &'a [V],
    /// Each tendon's tension's derivative part, as [`Tendons::list`] (empty: none).
    pub dtension: &'a [V::R],
}

impl<V: Vector> Law<V> for Tables<'_, V> {
    #[inline(always)]
    fn compliance(&self, j: usize) -> V {
        if self.comp.len() == 1 {
            self.comp[0]
        } else {
            self.comp[j]
        }
    }
    #[inline(always)]
    fn intrinsic(&self, j: usize) -> Option<DVec3> {
        pick(self.hat, j)
    }
    #[inline(always)]
    fn extension(&self, j: usize) -> Option<DVec3> {
        pick(self.ext, j)
    }
    #[inline(always)]
    fn max_extension(&self) -> f64 {
        self.max_ext
    }
    #[inline(always)]
    fn weight(&self) -> Option<DVec3> {
        self.weight
    }
    #[inline(always)]
    fn tendons(&self) -> Option<Tendons<'_>> {
        self.tendons
    }
    #[inline(always)]
    fn intrinsic_change(&self, j: usize) -> Option<V> {
        pick(self.dhat, j)
    }
    #[inline(always)]
    fn tension_change(&self, i: usize) -> Option<V::R> {
        self.dtension.get(i).copied()
    }
}

/// An inextensible, unshearable (Kirchhoff) rod.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NoExtension;

/// Stretch and shear compliance per sample point, and its largest component.
#[derive(Clone, Debug)]
pub(crate) struct TableExtension(pub Vec<DVec3>, pub f64);

impl Extension for NoExtension {
    #[inline(always)]
    fn at(&self, _j: usize) -> Option<DVec3> {
        None
    }
    #[inline(always)]
    fn max_compliance(&self) -> f64 {
        0.0
    }
}

impl Extension for TableExtension {
    #[inline(always)]
    fn at(&self, j: usize) -> Option<DVec3> {
        Some(self.0[j])
    }
    #[inline(always)]
    fn max_compliance(&self) -> f64 {
        self.1
    }
}

/// Compliance per sample point (tapered rods).
#[derive(Clone, Debug)]
pub(crate) struct TableCompliance(pub Vec<DVec3>);

/// A naturally straight rod.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NoIntrinsic;

/// Intrinsic strain per sample point.
#[derive(Clone, Debug)]
pub(crate) struct TableIntrinsic(pub Vec<DVec3>);

impl Compliance for TableCompliance {
    #[inline(always)]
    fn at(&self, j: usize) -> DVec3 {
        self.0[j]
    }
}

impl Intrinsic for NoIntrinsic {
    #[inline(always)]
    fn at(&self, _j: usize) -> Option<DVec3> {
        None
    }
}

impl Intrinsic for TableIntrinsic {
    #[inline(always)]
    fn at(&self, j: usize) -> Option<DVec3> {
        Some(self.0[j])
    }
}

impl TableCompliance {
    /// `scale / k(s_j)` at the given sample points.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64], scale: f64) -> Self {
        Self(points.iter().map(|s| scale / rod.stiffness_at(*s)).collect())
    }
}

impl TableIntrinsic {
    /// `scale * theta_hat(s_j)` at the given sample points; `None` when the rod has none.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64], scale: f64) -> Option<Self> {
        rod.active_intrinsic()?;
        Some(Self(points.iter().map(|s| rod.intrinsic_at(*s) * scale).collect()))
    }
}

impl TableExtension {
    /// `[1/EA, 1/GA_y, 1/GA_z](s_j)` at the given sample points (0 for an absent
    /// strain) and its largest component; `None` when the rod neither stretches nor shears.
    pub(crate) fn build(rod: &crate::Rod, points: &[f64]) -> Option<Self> {
        if !rod.has_extension() {
            return None;
        }
        let table: Vec<DVec3> = points.iter().map(|s| rod.extension_compliance_at(*s)).collect();
        let max = table.iter().map(|c| c.max_element()).fold(0.0, f64::max);
        Some(Self(table, max))
    }
}
