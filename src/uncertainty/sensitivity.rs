//! The sensitivities of the estimated shape: the derivative of every point's position
//! and frame with respect to the base wrench and the stiffness parameters, by forward
//! mode through the scheme's own pass (docs/MODEL.md, "Uncertainty: sensitivities").
//!
//! One pass of the scheme (`crate::passes`) over jets with [`LANES`] derivative lanes gives
//! the shape's derivative along up to [`LANES`] directions at once; more directions
//! (a profiled rod's station values) take one more pass per [`LANES`]. A direction is a
//! change of the wrench (6 numbers, base frame) and of the stiffness parameters
//! ([`Rod::stiffness_parameters`]) together: [`SensitivityEstimator::new`] takes the unit
//! directions (the Jacobian), the linearised covariance ([`super::LinearEstimator`])
//! the columns of the covariance's square root (the Jacobian times them, which is all
//! the covariance needs).
//!
//! On an actuated rod a direction may also change the actuators' values (a tendon's
//! tension, a chamber's value): the jet pass runs the actuated law with the sample's
//! tendons and chambers, and carries a value's change as the derivative part of the
//! tension in the tendons' pull and of the intrinsic strain the chambers add to
//! (`Law::tension_change`, `Law::intrinsic_change` in `discrete::law`): the same pass,
//! differentiated. `rk4`'s lane pass has no tendons, so an actuated rod takes the jet
//! pass on every scheme.

use glam::{DMat3, DVec3};

use super::lanes::{self, Build, SINGLE_LANES, double, single};
use crate::discrete::DiscreteRod;
use crate::discrete::law::{Tables, Tendon, Tendons};
use crate::discrete::{DiscreteActuator, DiscreteRod as Discrete};
use crate::estimator::{EstimateError, Estimator};
use crate::number::jet::{Jet, V3};
use crate::number::{Mat, Vector};
use crate::passes::{self, Load, Reader};
use crate::rod::{Profile, Rod};
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Derivative lanes per sensitivity pass: the six wrench components and the three uniform
/// stiffnesses in one pass.
pub const LANES: usize = 9;

/// The jet of a sensitivity pass.
type Lane = Jet<LANES>;

/// One direction of change: of the base wrench (`fx .. mz`, N and N·m, base frame), of
/// the stiffness parameters (N·m², [`Rod::stiffness_parameters`]' layout) and of the
/// actuators' values (one per `[[actuator]]`, file order: N for a tendon, a chamber's unit).
#[derive(Clone, Debug, PartialEq)]
pub struct Direction {
    /// The wrench's change.
    pub wrench: [f64; 6],
    /// The stiffness parameters' change (empty: none).
    pub stiffness: Vec<f64>,
    /// The actuators' values' change (empty: none).
    pub actuation: Vec<f64>,
}

impl Direction {
    /// A change of the wrench alone.
    pub fn wrench(wrench: [f64; 6]) -> Self {
        Self {
            wrench,
            stiffness: Vec::new(),
            actuation: Vec::new(),
        }
    }
}

/// The derivatives of a shape along each direction, preallocated
/// ([`SensitivityEstimator::new_sensitivities`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeSensitivities {
    directions: usize,
    /// Point i's position derivative along direction d at `i * directions + d`, m per
    /// unit of the direction, base frame (zero at the clamped base).
    pub positions: Vec<DVec3>,
    /// Point i's frame derivative along direction d at `i * directions + d`, as the
    /// rotation vector `delta` of `F(x + t e_d) = F(x) exp([t delta x]) + O(t²)`, in the
    /// point's own frame (the convention of [`super::rotation_vector`] and of
    /// [`super::ShapeCovariance::tip_rotation`]), rad per unit.
    pub rotations: Vec<DVec3>,
}

impl ShapeSensitivities {
    /// Zero sensitivities for `segments + 1` points and `directions` directions.
    pub fn new(segments: usize, directions: usize) -> Self {
        Self {
            directions,
            positions: vec![DVec3::ZERO; (segments + 1) * directions],
            rotations: vec![DVec3::ZERO; (segments + 1) * directions],
        }
    }

    /// The number of directions.
    pub fn directions(&self) -> usize {
        self.directions
    }

    /// The number of points (segments + 1).
    pub fn points(&self) -> usize {
        self.positions.len() / self.directions.max(1)
    }

    /// Point i's position derivative along direction d, m per unit.
    pub fn position(&self, point: usize, direction: usize) -> DVec3 {
        self.positions[point * self.directions + direction]
    }

    /// Point i's frame derivative along direction d (rotation vector, own frame), rad per unit.
    pub fn rotation(&self, point: usize, direction: usize) -> DVec3 {
        self.rotations[point * self.directions + direction]
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.positions.iter().all(|v| v.is_finite()) && self.rotations.iter().all(|v| v.is_finite())
    }
}

/// Up to [`LANES`] directions done by one pass.
#[derive(Clone, Debug)]
struct Chunk {
    /// The first direction.
    first: usize,
    /// Directions in this chunk.
    lanes: usize,
    /// Per wrench component, its derivative along each lane.
    wrench: [[f64; LANES]; 6],
    /// The compliance at the sample points (one entry for a uniform rod) with its
    /// derivative along each lane.
    compliance: Vec<V3<Lane>>,
    /// The derivative of the chambers' intrinsic strain at every sample point along each
    /// lane (value zero; empty when no direction of the chunk changes a chamber).
    dhat: Vec<V3<Lane>>,
    /// The derivative of each tendon's tension along each lane, in the rod's tendon
    /// order (value zero; empty when no direction of the chunk changes a tendon).
    dtension: Vec<Lane>,
}

/// An actuated sample as the jet pass takes it: every tendon with its tension (a slack
/// one too: its tension's derivative counts) and the intrinsic strain with the chambers'.
#[derive(Clone, Debug)]
struct ActuatedTables {
    tendons: Vec<Tendon>,
    hat: Vec<DVec3>,
    per_length: f64,
}

impl ActuatedTables {
    /// Room for `actuators` (none: empty) at `points` sample points, strains in the unit `scale`.
    fn new(actuators: usize, points: usize, scale: f64) -> Self {
        Self {
            tendons: Vec::with_capacity(actuators),
            hat: Vec::with_capacity(if actuators == 0 { 0 } else { points }),
            per_length: 1.0 / scale,
        }
    }
}

/// Up to `N` directions done by one pass of `rk4`'s lane pass (`uncertainty::lanes`).
#[derive(Clone, Debug)]
struct LaneChunk<const N: usize> {
    first: usize,
    lanes: usize,
    force: double::V<double::L<N>>,
    moment: double::V<double::L<N>>,
    /// The compliance's derivative at the sample points (one entry: uniform).
    comp: Vec<double::V<double::L<N>>>,
    /// False when `comp` is all zero (no direction of the chunk changes the stiffness).
    stiff: bool,
}

/// Up to eight directions done by one pass of `rk4`'s f32 lane pass, for the
/// covariance: the seeds divided by `scale` (the largest of them), so that the lanes
/// stay near 1 in f32 whatever the units, and the outer products multiplied by
/// `scale²` in f64.
#[derive(Clone, Debug)]
struct SingleChunk {
    force: single::V<single::L<SINGLE_LANES>>,
    moment: single::V<single::L<SINGLE_LANES>>,
    comp: Vec<single::V<single::L<SINGLE_LANES>>>,
    stiff: bool,
    scale2: f64,
}

/// `rk4`'s lane passes: eight lanes for up to eight directions (the wrench's six, one
/// AVX-512 register a number), twelve a pass beyond (the wrench and the three uniform
/// stiffnesses in one pass).
#[derive(Clone, Debug)]
enum LanePasses {
    Eight(Vec<LaneChunk<8>>),
    Twelve(Vec<LaneChunk<12>>),
}

/// An [`Estimator`] that also gives the derivative of the shape along chosen directions
/// of the wrench and the stiffness. Build once; [`SensitivityEstimator::estimate`]
/// allocates nothing.
///
/// `rk4` runs its own sensitivity pass with the directions as SIMD lanes; every other
/// scheme (and `rk4` after [`SensitivityEstimator::with_jets`]) the generic jet pass. The
/// two differentiate the same map.
#[derive(Clone, Debug)]
pub struct SensitivityEstimator {
    nominal: Estimator,
    chunks: Vec<Chunk>,
    lane_passes: Option<LanePasses>,
    /// The covariance's f32 lane passes (`rk4`; empty otherwise).
    single: Vec<SingleChunk>,
    /// The lane passes' tape of the value (sized once; empty without them), in f64
    /// for the sensitivities and in f32 for the covariance.
    tape: double::Tape,
    tape32: single::Tape,
    hat: Vec<DVec3>,
    ext: Vec<DVec3>,
    directions: usize,
    build: Build,
    /// An actuated rod's sample tables (capacity once; empty otherwise).
    actuated: ActuatedTables,
}

impl SensitivityEstimator {
    /// The estimator with the unit directions: the six wrench components (`fx .. mz`)
    /// then each stiffness parameter ([`Rod::stiffness_parameters`]) then each actuator's
    /// value: the sensitivities are the Jacobian of the shape.
    pub fn new(rod: &Rod, scheme: Scheme, segments: usize) -> Result<Self, EstimateError> {
        let (nk, na) = (rod.stiffness_parameters().len(), rod.actuators.len());
        let one = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
        let unit = |n: usize, i: usize| -> Vec<f64> { (0..n).map(|j| one(i, j)).collect() };
        let mut dirs: Vec<Direction> = (0..6)
            .map(|i| Direction::wrench(std::array::from_fn(|j| one(i, j))))
            .collect();
        dirs.extend((0..nk).map(|i| Direction {
            stiffness: unit(nk, i),
            ..Direction::wrench([0.0; 6])
        }));
        dirs.extend((0..na).map(|i| Direction {
            actuation: unit(na, i),
            ..Direction::wrench([0.0; 6])
        }));
        Self::with_directions(rod, scheme, segments, &dirs)
    }

    /// The estimator with the given directions (a stiffness part, when not empty, has
    /// one number per stiffness parameter).
    pub fn with_directions(
        rod: &Rod,
        scheme: Scheme,
        segments: usize,
        directions: &[Direction],
    ) -> Result<Self, EstimateError> {
        let nominal = Estimator::new(rod, scheme, segments)?;
        let (points, scale) = nominal.discrete().sample_points();
        let nk = rod.stiffness_parameters().len();
        // One compliance for all points only when every direction keeps it uniform.
        let profiled = nk > 3;
        let count = if profiled || !nominal.discrete().uniform_compliance {
            points.len()
        } else {
            1
        };
        let mut chunks = Vec::new();
        for (c, group) in directions.chunks(LANES).enumerate() {
            let mut wrench = [[0.0; LANES]; 6];
            for (l, d) in group.iter().enumerate() {
                for (i, w) in d.wrench.iter().enumerate() {
                    wrench[i][l] = *w;
                }
            }
            let compliance = (0..count)
                .map(|j| {
                    let c = nominal.discrete().compliance_at(j);
                    let mut d = [[0.0; LANES]; 3];
                    for (l, dir) in group.iter().enumerate() {
                        let dc = compliance_change(rod, nominal.discrete(), points[j], scale, j, dir);
                        for a in 0..3 {
                            d[a][l] = dc[a];
                        }
                    }
                    V3::new(Jet::new(c.x, d[0]), Jet::new(c.y, d[1]), Jet::new(c.z, d[2]))
                })
                .collect();
            let (dhat, dtension) = actuation_changes(nominal.discrete(), group, points.len());
            chunks.push(Chunk {
                first: c * LANES,
                lanes: group.len(),
                wrench,
                compliance,
                dhat,
                dtension,
            });
        }
        let table = |f: &dyn Fn(usize) -> Option<DVec3>, len: usize| -> Vec<DVec3> {
            match f(0) {
                None => Vec::new(),
                Some(_) => (0..len).map(|j| f(j).expect("present at every point")).collect(),
            }
        };
        // chain-mid takes the stretch and shear at the link centres, one more than its joints.
        let ext_len = points.len() + usize::from(scheme == Scheme::ChainMid);
        let hat = table(&|j| nominal.discrete().intrinsic_at(j), points.len());
        let ext = table(&|j| nominal.discrete().extension_at(j), ext_len);
        let at = |j: usize, dir: &Direction| compliance_change(rod, nominal.discrete(), points[j], scale, j, dir);
        // rk4's lane pass has no tendons nor chambers: an actuated rod takes the jets.
        let lanes = scheme == Scheme::Rk4 && rod.actuators.is_empty();
        let lane_passes = lanes.then(|| {
            if directions.len() <= 8 {
                LanePasses::Eight(lane_chunks::<8>(directions, count, &at))
            } else {
                LanePasses::Twelve(lane_chunks::<12>(directions, count, &at))
            }
        });
        let single = if lanes {
            single_chunks(directions, count, &at)
        } else {
            Vec::new()
        };
        Ok(Self {
            build: if nominal.fused() {
                Build::detect()
            } else {
                Build::Portable
            },
            tape: if lane_passes.is_some() {
                double::Tape::new(nominal.segments())
            } else {
                double::Tape::default()
            },
            tape32: if lane_passes.is_some() {
                single::Tape::new(nominal.segments())
            } else {
                single::Tape::default()
            },
            single,
            nominal,
            chunks,
            lane_passes,
            actuated: ActuatedTables::new(rod.actuators.len(), points.len(), scale),
            hat,
            ext,
            directions: directions.len(),
        })
    }

    /// The same estimator with the generic jet pass for every scheme, `rk4` included
    /// (the reference its lane pass is tested against).
    pub fn with_jets(mut self) -> Self {
        self.lane_passes = None;
        self.single.clear();
        self
    }

    /// The same estimator on the portable build (no fused multiply-add), shape and sensitivities.
    pub fn portable(mut self) -> Self {
        self.nominal = self.nominal.portable();
        self.build = Build::Portable;
        self
    }

    /// The plain estimator (scheme, segments, the last sample's diagnostics).
    pub fn estimator(&self) -> &Estimator {
        &self.nominal
    }

    /// The number of directions.
    pub fn directions(&self) -> usize {
        self.directions
    }

    /// Sensitivity passes per sample (one per [`LANES`] directions; `rk4`: one per 8 or 12),
    /// besides the shape's.
    pub fn passes(&self) -> usize {
        match &self.lane_passes {
            Some(LanePasses::Eight(c)) => c.len(),
            Some(LanePasses::Twelve(c)) => c.len(),
            None => self.chunks.len(),
        }
    }

    /// Passes per sample of the linearised covariance besides the shape's: `rk4`'s f32
    /// lane passes (one per eight directions), else [`SensitivityEstimator::passes`].
    pub(crate) fn covariance_passes(&self) -> usize {
        if self.has_lanes() {
            self.single.len()
        } else {
            self.passes()
        }
    }

    /// A shape buffer sized for this estimator.
    pub fn new_shape(&self) -> RodShape {
        self.nominal.new_shape()
    }

    /// A sensitivity buffer sized for this estimator.
    pub fn new_sensitivities(&self) -> ShapeSensitivities {
        ShapeSensitivities::new(self.nominal.segments(), self.directions)
    }

    /// The shape at `wrench` (the plain estimator's, bit for bit) and its sensitivities,
    /// under the rod file's gravity. Errors as [`Estimator::estimate`], or
    /// [`EstimateError::ShapeSize`] for a sensitivity buffer of another size; then neither
    /// buffer is touched. Sensitivities that overflow are left non-finite
    /// ([`ShapeSensitivities::is_finite`]).
    pub fn estimate(
        &mut self,
        wrench: &BaseWrench,
        shape: &mut RodShape,
        sensitivities: &mut ShapeSensitivities,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, passive(None), shape, sensitivities)
    }

    /// [`SensitivityEstimator::estimate`] with this sample's gravity vector (m/s², base
    /// frame), as [`Estimator::estimate_with_gravity`].
    pub fn estimate_with_gravity(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        shape: &mut RodShape,
        sensitivities: &mut ShapeSensitivities,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, passive(Some(gravity)), shape, sensitivities)
    }

    /// [`SensitivityEstimator::estimate`] (`gravity` `None`) or
    /// [`SensitivityEstimator::estimate_with_gravity`] with this sample's actuation, as
    /// [`Estimator::estimate_actuated`]: the sensitivities are those of the actuated rod,
    /// and a direction's `actuation` part is a change of the values.
    pub fn estimate_actuated(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: &[f64],
        shape: &mut RodShape,
        sensitivities: &mut ShapeSensitivities,
    ) -> Result<(), EstimateError> {
        self.estimate_under(
            wrench,
            Sample {
                gravity,
                actuation: Some(actuation),
            },
            shape,
            sensitivities,
        )
    }

    fn estimate_under(
        &mut self,
        wrench: &BaseWrench,
        sample: Sample,
        shape: &mut RodShape,
        sensitivities: &mut ShapeSensitivities,
    ) -> Result<(), EstimateError> {
        let expected = self.nominal.segments() + 1;
        if sensitivities.directions != self.directions || sensitivities.positions.len() != expected * self.directions {
            return Err(EstimateError::ShapeSize {
                expected,
                got: sensitivities.points(),
            });
        }
        let g = self.nominal_shape(wrench, sample, shape, false)?;
        self.sensitivities(wrench, g, sample.actuation.is_some(), sensitivities);
        Ok(())
    }

    /// The plain estimator's shape under the sample's gravity (the rod file's when `None`)
    /// and actuation, its value recorded for the lane passes when they run (in f32 for the
    /// covariance's when `single`), an actuated sample's tables filled for the jet passes;
    /// the gravity the sensitivities are taken under.
    fn nominal_shape(
        &mut self,
        wrench: &BaseWrench,
        sample: Sample,
        shape: &mut RodShape,
        single: bool,
    ) -> Result<DVec3, EstimateError> {
        let gravity = sample.gravity;
        if let Some(values) = sample.actuation {
            self.nominal.estimate_actuated(wrench, gravity, values, shape)?;
            let act = self
                .nominal
                .discrete()
                .actuation
                .as_ref()
                .expect("checked by the estimate");
            let t = &mut self.actuated;
            act.fill(values, &mut t.tendons, &mut t.hat)
                .expect("checked by the estimate");
            t.tendons.clear();
            for (a, v) in act.actuators.iter().zip(values) {
                if let DiscreteActuator::Tendon(r) = a {
                    t.tendons.push(Tendon {
                        offset: *r,
                        tension: *v,
                    });
                }
            }
            return Ok(gravity.unwrap_or_else(|| self.nominal.default_gravity()));
        }
        if self.lane_passes.is_some() {
            return if single {
                self.nominal.estimate_on_tape(wrench, gravity, shape, &mut self.tape32)
            } else {
                self.nominal.estimate_on_tape(wrench, gravity, shape, &mut self.tape)
            };
        }
        match gravity {
            Some(g) => {
                self.nominal.estimate_with_gravity(wrench, g, shape)?;
                Ok(g)
            }
            None => {
                self.nominal.estimate(wrench, shape)?;
                Ok(self.nominal.default_gravity())
            }
        }
    }

    /// True when the sensitivities come from `rk4`'s lane pass (then the linearised
    /// covariance sums straight from the lanes), false for the generic jet passes.
    pub fn has_lanes(&self) -> bool {
        self.lane_passes.is_some()
    }

    /// The shape the sensitivity passes follow: the value part of the first jet pass at
    /// `wrench` (the plain estimator's shape to round-off: tests/it/tangents.rs checks it).
    /// `out` is one of [`SensitivityEstimator::new_shape`]'s.
    pub fn value_shape(&self, wrench: &BaseWrench, out: &mut RodShape) {
        out.positions[0] = DVec3::ZERO;
        out.rotations[0] = DMat3::IDENTITY;
        let gravity = self.nominal.default_gravity();
        jet_pass(self, &self.chunks[0], wrench, (gravity, None), &mut |i,
                                                                       p: &V3<Lane>,
                                                                       r: &Mat<
            V3<Lane>,
        >| {
            out.positions[i] = p.value();
            out.rotations[i] = r.value();
        });
    }

    /// The shape and, for each point, `sum_d t_d t_d^T` of its position sensitivities, and of
    /// the tip frame's rotation sensitivities, summed straight from the lanes (no sensitivity
    /// buffer): the linearised covariance when the directions are the covariance's
    /// square-root columns. Only with the lane pass ([`SensitivityEstimator::has_lanes`]);
    /// `positions` holds `segments + 1` matrices (checked by the caller).
    pub(crate) fn estimate_outer(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        shape: &mut RodShape,
        positions: &mut [DMat3],
        tip_rotation: &mut DMat3,
    ) -> Result<(), EstimateError> {
        debug_assert!(self.has_lanes(), "estimate_outer is called only with the lane pass");
        let g = self.nominal_shape(wrench, passive(gravity), shape, true)?;
        positions.fill(DMat3::ZERO);
        *tip_rotation = DMat3::ZERO;
        outer_lanes(self, g, positions, tip_rotation);
        Ok(())
    }

    /// The sensitivity passes: `rk4`'s lane pass (fused where the CPU has FMA), else the jet
    /// pass.
    fn sensitivities(&self, wrench: &BaseWrench, gravity: DVec3, actuated: bool, out: &mut ShapeSensitivities) {
        match &self.lane_passes {
            Some(LanePasses::Eight(c)) => run_lanes(self, c, gravity, out),
            Some(LanePasses::Twelve(c)) => run_lanes(self, c, gravity, out),
            None => run_sensitivities(self, wrench, gravity, actuated.then_some(&self.actuated), out),
        }
    }
}

/// A sample's gravity (the rod file's when `None`) and actuation (`None`: passive).
#[derive(Clone, Copy)]
struct Sample<'a> {
    gravity: Option<DVec3>,
    actuation: Option<&'a [f64]>,
}

/// A passive sample under `gravity`.
fn passive(gravity: Option<DVec3>) -> Sample<'static> {
    Sample {
        gravity,
        actuation: None,
    }
}

/// A chunk's derivatives of the actuated law along its directions' `actuation` parts:
/// the chambers' intrinsic strain at each of the `points` sample points and each tendon's
/// tension (empty when no direction changes one of them).
fn actuation_changes(rod: &Discrete, group: &[Direction], points: usize) -> (Vec<V3<Lane>>, Vec<Lane>) {
    let Some(act) = &rod.actuation else {
        return (Vec::new(), Vec::new());
    };
    let moves = |kind: fn(&DiscreteActuator) -> bool| {
        group.iter().any(|d| {
            d.actuation
                .iter()
                .zip(&act.actuators)
                .any(|(v, a)| *v != 0.0 && kind(a))
        })
    };
    let is_tendon = |a: &DiscreteActuator| matches!(a, DiscreteActuator::Tendon(_));
    let mut dhat = Vec::new();
    if moves(|a| !matches!(a, DiscreteActuator::Tendon(_))) {
        let mut d = vec![[[0.0; LANES]; 3]; points];
        for (l, dir) in group.iter().enumerate() {
            for (a, v) in act.actuators.iter().zip(&dir.actuation) {
                if let DiscreteActuator::Chamber { gain, points } = a {
                    for e in &mut d[points.clone()] {
                        for (c, g) in e.iter_mut().zip(gain.to_array()) {
                            c[l] += g * v;
                        }
                    }
                }
            }
        }
        dhat = d
            .iter()
            .map(|e| V3::new(Jet::new(0.0, e[0]), Jet::new(0.0, e[1]), Jet::new(0.0, e[2])))
            .collect();
    }
    let mut dtension = Vec::new();
    if moves(is_tendon) {
        for (k, a) in act.actuators.iter().enumerate() {
            if is_tendon(a) {
                let mut d = [0.0; LANES];
                for (l, dir) in group.iter().enumerate() {
                    d[l] = dir.actuation.get(k).copied().unwrap_or(0.0);
                }
                dtension.push(Jet::new(0.0, d));
            }
        }
    }
    (dhat, dtension)
}

/// The change of the compliance at sample point `j` (arc length `s`) along `dir`:
/// `c = scale / k(s_j)`, so `dc = -(c² / scale) dk`, `dk` the profile of the direction's
/// stiffness change at `s_j` (the profile is linear in its values); zero without one.
fn compliance_change(rod: &Rod, nominal: &DiscreteRod, s: f64, scale: f64, j: usize, dir: &Direction) -> DVec3 {
    if dir.stiffness.len() != rod.stiffness_parameters().len() {
        return DVec3::ZERO;
    }
    let c = nominal.compliance_at(j);
    let dk = profile_change(rod, &dir.stiffness, s / rod.length);
    -c * c / scale * dk
}

/// The lane passes' seeds: `N` directions a chunk, the compliance's derivative at each
/// of `count` sample points by `at`.
fn lane_chunks<const N: usize>(
    directions: &[Direction],
    count: usize,
    at: &dyn Fn(usize, &Direction) -> DVec3,
) -> Vec<LaneChunk<N>> {
    directions
        .chunks(N)
        .enumerate()
        .map(|(c, group)| {
            let (mut force, mut moment) = (double::V::ZERO, double::V::ZERO);
            let mut comp = vec![double::V::ZERO; count];
            for (l, d) in group.iter().enumerate() {
                force.set_lane(l, DVec3::new(d.wrench[0], d.wrench[1], d.wrench[2]));
                moment.set_lane(l, DVec3::new(d.wrench[3], d.wrench[4], d.wrench[5]));
                for (j, v) in comp.iter_mut().enumerate() {
                    v.set_lane(l, at(j, d));
                }
            }
            LaneChunk {
                first: c * N,
                lanes: group.len(),
                force,
                moment,
                stiff: !comp.iter().all(|v| v.is_zero()),
                comp,
            }
        })
        .collect()
}

/// The covariance's f32 lane passes' seeds: eight directions a chunk, scaled to their
/// largest ([`SingleChunk`]).
fn single_chunks(directions: &[Direction], count: usize, at: &dyn Fn(usize, &Direction) -> DVec3) -> Vec<SingleChunk> {
    directions
        .chunks(SINGLE_LANES)
        .map(|group| {
            let seeds: Vec<(DVec3, DVec3, Vec<DVec3>)> = group
                .iter()
                .map(|d| {
                    let w = d.wrench;
                    let comp = (0..count).map(|j| at(j, d)).collect();
                    (DVec3::new(w[0], w[1], w[2]), DVec3::new(w[3], w[4], w[5]), comp)
                })
                .collect();
            let largest = seeds
                .iter()
                .flat_map(|(f, m, c)| {
                    [f.abs().max_element(), m.abs().max_element()]
                        .into_iter()
                        .chain(c.iter().map(|v| v.abs().max_element()))
                })
                .fold(0.0, f64::max);
            let scale = if largest > 0.0 && largest.is_finite() {
                largest
            } else {
                1.0
            };
            let (mut force, mut moment) = (single::V::ZERO, single::V::ZERO);
            let mut comp = vec![single::V::ZERO; count];
            for (l, (f, m, c)) in seeds.iter().enumerate() {
                force.set_lane(l, *f / scale);
                moment.set_lane(l, *m / scale);
                for (v, c) in comp.iter_mut().zip(c) {
                    v.set_lane(l, *c / scale);
                }
            }
            SingleChunk {
                force,
                moment,
                stiff: !comp.iter().all(|v| v.is_zero()),
                comp,
                scale2: scale * scale,
            }
        })
        .collect()
}

/// Where a sensitivity pass's lanes go: `rot dp` and `phi` of each lane into the sensitivity
/// buffer.
struct SensitivityOut<'a> {
    positions: &'a mut [DVec3],
    rotations: &'a mut [DVec3],
    directions: usize,
    first: usize,
    count: usize,
}

impl double::Out for SensitivityOut<'_> {
    #[inline(always)]
    fn point<T: double::Lane>(&mut self, i: usize, rot: &DMat3, dp: &double::V<T>, phi: &double::V<T>) {
        let base = i * self.directions + self.first;
        for l in 0..self.count {
            self.positions[base + l] = *rot * dp.lane(l);
            self.rotations[base + l] = phi.lane(l);
        }
    }
}

/// `rk4`'s lane passes into `out`, from the value recorded by [`SensitivityEstimator::nominal_shape`].
fn run_lanes<const N: usize>(
    est: &SensitivityEstimator,
    chunks: &[LaneChunk<N>],
    gravity: DVec3,
    out: &mut ShapeSensitivities,
) {
    let dirs = out.directions;
    for m in 0..dirs {
        out.positions[m] = DVec3::ZERO;
        out.rotations[m] = DVec3::ZERO;
    }
    let weight = est.nominal.discrete().weight(gravity);
    for chunk in chunks {
        let law = double::Law {
            dcomp: &chunk.comp,
            stiff: chunk.stiff,
            ext: !est.ext.is_empty(),
        };
        let load = double::Load {
            dforce: chunk.force,
            dmoment: chunk.moment,
            weight,
            step: est.nominal.discrete().step,
            segments: est.nominal.segments(),
        };
        let mut sink = SensitivityOut {
            positions: &mut out.positions,
            rotations: &mut out.rotations,
            directions: dirs,
            first: chunk.first,
            count: chunk.lanes,
        };
        lanes::run_double(est.build, &law, &load, &est.tape, &mut sink);
    }
}

/// Where the covariance's lane passes go: `sum_l dp_l dp_l^T` of each point (turned to
/// the base's axes) and `sum_l phi_l phi_l^T` of the tip, times the chunk's `scale²`.
struct OuterOut<'a> {
    positions: &'a mut [DMat3],
    tip_rotation: &'a mut DMat3,
    last: usize,
    scale2: f64,
}

impl single::Out for OuterOut<'_> {
    #[inline(always)]
    fn point<T: single::Lane>(&mut self, i: usize, rot: &DMat3, dp: &single::V<T>, phi: &single::V<T>) {
        // The lanes are in the point's frame: F (sum dp dp^T) F^T in the base's axes.
        self.positions[i] += *rot * (single::outer_sum(dp) * self.scale2) * rot.transpose();
        if i == self.last {
            *self.tip_rotation += single::outer_sum(phi) * self.scale2;
        }
    }
}

/// `rk4`'s f32 lane passes summed into `sum_d t_d t_d^T` per point (unused lanes are
/// zero), from the value recorded in f32 by [`SensitivityEstimator::nominal_shape`].
fn outer_lanes(est: &SensitivityEstimator, gravity: DVec3, positions: &mut [DMat3], tip_rotation: &mut DMat3) {
    let weight = est.nominal.discrete().weight(gravity).map(|w| w.as_vec3());
    for chunk in &est.single {
        let law = single::Law {
            dcomp: &chunk.comp,
            stiff: chunk.stiff,
            ext: !est.ext.is_empty(),
        };
        let load = single::Load {
            dforce: chunk.force,
            dmoment: chunk.moment,
            weight,
            step: est.nominal.discrete().step as f32,
            segments: est.nominal.segments(),
        };
        let mut sink = OuterOut {
            positions: &mut *positions,
            tip_rotation: &mut *tip_rotation,
            last: est.nominal.segments(),
            scale2: chunk.scale2,
        };
        lanes::run_single(est.build, &law, &load, &est.tape32, &mut sink);
    }
}

/// The change of the rod's three stiffness profiles at normalised arc length `u` along
/// a change `dk` of its parameters (the profiles are linear in their values).
fn profile_change(rod: &Rod, dk: &[f64], u: f64) -> DVec3 {
    let k = &rod.stiffness;
    let mut rest = dk;
    let mut out = [0.0; 3];
    for (a, p) in [&k.twist, &k.bend_y, &k.bend_z].into_iter().enumerate() {
        let n = match p {
            Profile::Uniform(_) => 1,
            Profile::Stations(v) => v.len(),
        };
        let (head, tail) = rest.split_at(n);
        out[a] = match p {
            Profile::Uniform(_) => head[0],
            Profile::Stations(_) => Profile::Stations(head.to_vec()).at(u),
        };
        rest = tail;
    }
    DVec3::from_array(out)
}

/// The jet passes (plain x86-64: without FMA contraction a fused build of the jets gained
/// little and doubled their compile time).
fn run_sensitivities(
    est: &SensitivityEstimator,
    wrench: &BaseWrench,
    gravity: DVec3,
    actuated: Option<&ActuatedTables>,
    out: &mut ShapeSensitivities,
) {
    let dirs = out.directions;
    for m in 0..dirs {
        out.positions[m] = DVec3::ZERO;
        out.rotations[m] = DVec3::ZERO;
    }
    for chunk in &est.chunks {
        let (first, lanes) = (chunk.first, chunk.lanes);
        let (positions, rotations) = (&mut out.positions, &mut out.rotations);
        jet_pass(
            est,
            chunk,
            wrench,
            (gravity, actuated),
            &mut |i, p: &V3<Lane>, r: &Mat<V3<Lane>>| {
                let base = i * dirs + first;
                let rv = r.value();
                for l in 0..lanes {
                    positions[base + l] = DVec3::new(p.x.d[l], p.y.d[l], p.z.d[l]);
                    rotations[base + l] = frame_sensitivity(&rv, r, l);
                }
            },
        );
    }
}

/// One jet pass of the scheme for `chunk`'s directions at `wrench` under the sample's
/// gravity, with its actuated tables when actuated (the law of
/// [`Estimator::estimate_actuated`]).
fn jet_pass(
    est: &SensitivityEstimator,
    chunk: &Chunk,
    wrench: &BaseWrench,
    (gravity, actuated): (DVec3, Option<&ActuatedTables>),
    out: &mut Reader<V3<Lane>>,
) {
    let rod = est.nominal.discrete();
    let w = wrench.to_array();
    let jet = |i: usize| Lane::new(w[i], chunk.wrench[i]);
    let load = Load {
        force: V3::new(jet(0), jet(1), jet(2)),
        moment: V3::new(jet(3), jet(4), jet(5)),
        step: rod.step,
        segments: rod.segments,
    };
    let law = Tables {
        comp: &chunk.compliance,
        hat: actuated.map_or(&est.hat, |a| &a.hat),
        ext: &est.ext,
        max_ext: rod.max_extension,
        weight: rod.weight(gravity),
        tendons: actuated.filter(|a| !a.tendons.is_empty()).map(|a| Tendons {
            list: &a.tendons,
            per_length: a.per_length,
        }),
        dhat: if actuated.is_some() { &chunk.dhat } else { &[] },
        dtension: if actuated.is_some() { &chunk.dtension } else { &[] },
    };
    passes::run_tables(est.nominal.scheme(), &law, &load, out);
}

/// The rotation vector `delta = vee(F^T dF)` of a frame's derivative along lane `l`, in
/// the frame's own axes (the skew part: `F^T dF` is skew to round-off).
#[inline(always)]
fn frame_sensitivity(f: &DMat3, r: &Mat<V3<Lane>>, l: usize) -> DVec3 {
    let d = |c: &V3<Lane>| DVec3::new(c.x.d[l], c.y.d[l], c.z.d[l]);
    let (dx, dy, dz) = (d(&r.x), d(&r.y), d(&r.z));
    0.5 * DVec3::new(
        f.z_axis.dot(dy) - f.y_axis.dot(dz),
        f.x_axis.dot(dz) - f.z_axis.dot(dx),
        f.y_axis.dot(dx) - f.x_axis.dot(dy),
    )
}
