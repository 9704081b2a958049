//! The Foxglove schema messages of an estimate (protobuf, from the `foxglove` crate's
//! schemas), built once for both places that show it in Foxglove: the WebSocket sink
//! (`run --foxglove`, [`crate::foxglove`]) and the MCAP recorder ([`crate::recording::mcap`]).
//!
//! - [`scene`]: `foxglove.SceneUpdate`, entity `rod` (the centreline as a line strip, base
//!   and tip axes as red/green/blue arrows, a simulated source's true tip as an orange
//!   sphere, with `--uncertainty` every point's 2-sigma ellipsoid) and entity `wrench` (the
//!   base force, white, and moment, purple, as arrows from the base).
//! - [`actuators`]: entity `actuators` of an actuated rod's scene (`run --actuation`): each
//!   tendon's path at its offset as a line strip, each chamber's span of the backbone as a
//!   thick translucent strip, each labelled with its name and value.
//! - [`tip_pose`]: `foxglove.PoseInFrame`, the tip pose in [`BASE_FRAME`].
//! - [`frame_transforms`]: `foxglove.FrameTransforms`, the base frame in its parent.

use foxglove::messages::{
    ArrowPrimitive, Color, FrameTransform, FrameTransforms, KeyValuePair, LinePrimitive, Point3, Pose, PoseInFrame,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};
use glam::{DMat3, DQuat, DVec3};

use crate::output::ShapeRecord;

/// The frame every shape is in.
pub const BASE_FRAME: &str = "base";

/// Unix time `unix` (s) as a Foxglove timestamp (clamped to what it holds).
pub fn stamp(unix: f64) -> Timestamp {
    let sec = unix.floor().clamp(0.0, u32::MAX as f64);
    let nsec = ((unix - sec) * 1e9).round().clamp(0.0, 999_999_999.0);
    Timestamp::new(sec as u32, nsec as u32)
}

fn v3(v: DVec3) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn quat(q: DQuat) -> Quaternion {
    Quaternion {
        x: q.x,
        y: q.y,
        z: q.z,
        w: q.w,
    }
}

fn pose(position: DVec3, rotation: DQuat) -> Pose {
    Pose {
        position: Some(v3(position)),
        orientation: Some(quat(rotation)),
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// An arrow from `from` along `dir` (a unit vector), `length` long.
fn arrow(from: DVec3, dir: DVec3, length: f64, c: Color) -> ArrowPrimitive {
    ArrowPrimitive {
        pose: Some(pose(from, DQuat::from_rotation_arc(DVec3::X, dir))),
        shaft_length: 0.8 * length,
        shaft_diameter: 0.08 * length.max(0.05),
        head_length: 0.2 * length,
        head_diameter: 0.2 * length.max(0.05),
        color: Some(c),
    }
}

/// The spheres of an estimate: a simulated source's true tip (orange, `L/50` across), and
/// with `--uncertainty` each point's 2-sigma ellipsoid (a sphere primitive's size is its
/// diameters along the axes of its pose), translucent.
fn spheres(e: &ShapeRecord, rod_length: f64) -> Vec<SpherePrimitive> {
    let mut out = Vec::new();
    if let Some(t) = e.true_tip {
        let d = 0.02 * rod_length;
        out.push(SpherePrimitive {
            pose: Some(pose(t, DQuat::IDENTITY)),
            size: Some(Vector3 { x: d, y: d, z: d }),
            color: Some(color(1.0, 0.7, 0.3, 1.0)),
        });
    }
    if e.uncertainty.is_some() {
        out.extend(
            e.positions
                .iter()
                .zip(&e.position_covariances)
                .skip(1)
                .filter_map(|(p, c)| {
                    let (axes, semi) = crate::uncertainty::ellipsoid(c, 2.0)?;
                    let d = semi * 2.0;
                    Some(SpherePrimitive {
                        pose: Some(pose(*p, DQuat::from_mat3(&axes).normalize())),
                        size: Some(v3(d)),
                        color: Some(color(0.3, 0.76, 0.97, 0.25)),
                    })
                }),
        );
    }
    out
}

/// The scene of one estimate (see the module documentation), stamped `unix` (s), sized
/// for a rod `rod_length` long (axes `L/10`, the line `L/100` thick, the wrench arrows
/// `L/4` per N or N·m, at most `L`); both entities' metadata carry the sample's `seq`.
pub fn scene(e: &ShapeRecord, unix: f64, rod_length: f64) -> SceneUpdate {
    let ts = Some(stamp(unix));
    let seq = vec![KeyValuePair {
        key: "seq".into(),
        value: e.sample.sequence.to_string(),
    }];
    let axis = 0.1 * rod_length;
    let tip = e.positions.last().copied().unwrap_or(DVec3::ZERO);
    let mut arrows = Vec::with_capacity(6);
    for (origin, frame) in [(DVec3::ZERO, DMat3::IDENTITY), (tip, e.tip_rotation)] {
        for (i, c) in [
            color(0.9, 0.2, 0.2, 1.0),
            color(0.2, 0.8, 0.2, 1.0),
            color(0.2, 0.4, 0.95, 1.0),
        ]
        .into_iter()
        .enumerate()
        {
            arrows.push(arrow(origin, frame.col(i).normalize(), axis, c));
        }
    }
    let rod = SceneEntity {
        timestamp: ts,
        frame_id: BASE_FRAME.into(),
        id: "rod".into(),
        metadata: seq.clone(),
        arrows,
        lines: vec![LinePrimitive {
            r#type: 0, // line strip
            pose: Some(pose(DVec3::ZERO, DQuat::IDENTITY)),
            thickness: 0.01 * rod_length,
            scale_invariant: false,
            points: e.positions.iter().map(|p| Point3 { x: p.x, y: p.y, z: p.z }).collect(),
            color: Some(color(0.3, 0.76, 0.97, 1.0)),
            ..Default::default()
        }],
        spheres: spheres(e, rod_length),
        ..Default::default()
    };
    let w = e.sample.wrench;
    let wrench_arrows = [
        (w.force, color(1.0, 1.0, 1.0, 1.0)),
        (w.moment, color(0.73, 0.41, 0.78, 1.0)),
    ]
    .into_iter()
    .filter(|(v, _)| v.length() > 1e-12 && v.is_finite())
    .map(|(v, c)| {
        arrow(
            DVec3::ZERO,
            v.normalize(),
            (0.25 * rod_length * v.length()).min(rod_length),
            c,
        )
    })
    .collect();
    let wrench = SceneEntity {
        timestamp: ts,
        frame_id: BASE_FRAME.into(),
        id: "wrench".into(),
        metadata: seq,
        arrows: wrench_arrows,
        ..Default::default()
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![rod, wrench],
    }
}

/// Colours of the actuators, by index (cycled).
const ACTUATOR_COLORS: [(f64, f64, f64); 4] = [
    (0.9, 0.45, 0.45),
    (0.4, 0.85, 0.55),
    (0.95, 0.8, 0.3),
    (0.75, 0.5, 0.95),
];

/// Entity `actuators` of an estimate made with live actuation (its `actuation` one value
/// per actuator of `drawing`, its frames at every point), stamped `unix` (s): one line per
/// actuator (a tendon's path `p + R r` to the tip, `L/200` thick; a chamber's span of the
/// backbone, `L/30` thick, translucent) and its label ([`ActuatorDrawing::label`]) at the
/// line's last point, in the order of the rod file; metadata `seq`, and each actuator's
/// name with its value. `None` when the estimate has no values or frames.
///
/// [`ActuatorDrawing::label`]: crate::actuator_view::ActuatorDrawing::label
pub fn actuators(e: &ShapeRecord, drawing: &crate::actuator_view::ActuatorDrawing, unix: f64) -> Option<SceneEntity> {
    if e.actuation.len() != drawing.actuators.len() || e.rotations.len() != e.positions.len() {
        return None;
    }
    let length = drawing.rod_length;
    let mut metadata = vec![KeyValuePair {
        key: "seq".into(),
        value: e.sample.sequence.to_string(),
    }];
    let (mut lines, mut texts) = (Vec::new(), Vec::new());
    let mut points = Vec::new();
    for (k, a) in drawing.actuators.iter().enumerate() {
        points.clear();
        drawing.points(k, &e.positions, &e.rotations, &mut points);
        let (r, g, b) = ACTUATOR_COLORS[k % ACTUATOR_COLORS.len()];
        let chamber = a.kind == crate::rod::ActuatorKind::Chamber;
        let mut label = String::new();
        drawing.label(k, e.actuation[k], &mut label);
        if let Some(end) = points.last() {
            texts.push(TextPrimitive {
                pose: Some(pose(*end + DVec3::new(0.0, 0.0, 0.03 * length), DQuat::IDENTITY)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(color(r, g, b, 1.0)),
                text: label,
            });
        }
        lines.push(LinePrimitive {
            r#type: 0, // line strip
            pose: Some(pose(DVec3::ZERO, DQuat::IDENTITY)),
            thickness: if chamber { length / 30.0 } else { length / 200.0 },
            scale_invariant: false,
            points: points.iter().map(|p| Point3 { x: p.x, y: p.y, z: p.z }).collect(),
            color: Some(color(r, g, b, if chamber { 0.45 } else { 1.0 })),
            ..Default::default()
        });
        metadata.push(KeyValuePair {
            key: a.name.clone(),
            value: format!("{:?}", e.actuation[k]),
        });
    }
    Some(SceneEntity {
        timestamp: Some(stamp(unix)),
        frame_id: BASE_FRAME.into(),
        id: "actuators".into(),
        metadata,
        lines,
        texts,
        ..Default::default()
    })
}

/// The tip pose of an estimate in [`BASE_FRAME`], stamped `unix` (s).
pub fn tip_pose(e: &ShapeRecord, unix: f64) -> PoseInFrame {
    let tip = e.positions.last().copied().unwrap_or(DVec3::ZERO);
    PoseInFrame {
        timestamp: Some(stamp(unix)),
        frame_id: BASE_FRAME.into(),
        pose: Some(pose(tip, DQuat::from_mat3(&e.tip_rotation).normalize())),
    }
}

/// The frame `child` in `parent` (`v_parent = rotation v_child + translation`), stamped `unix` (s).
pub fn frame_transforms(
    parent: &str,
    child: &str,
    (rotation, translation): (DMat3, DVec3),
    unix: f64,
) -> FrameTransforms {
    FrameTransforms {
        transforms: vec![FrameTransform {
            timestamp: Some(stamp(unix)),
            parent_frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Some(v3(translation)),
            rotation: Some(quat(DQuat::from_mat3(&rotation).normalize())),
        }],
    }
}
