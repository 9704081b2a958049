//! The simulated stream of base orientations (`[base_pose]` in a scene): what a robot
//! driver publishes about its flange, sans-I/O. Each orientation is the scene's
//! `[base_tilt]` at a sample instant, turned so that the world's z is up (the scene's
//! gravity at rest points along -z): `rodshape run --base-pose` turns it back into the
//! gravity the simulator's truth used, `R^T (0, 0, -9.81)`. A scene whose base also
//! translates (`[base_motion]`) sends the base point's acceleration too (world frame), so
//! that the daemon's `R^T (g - a)` is the truth's apparent gravity.

use std::fmt::Write as _;

use glam::{DQuat, DVec3};
use serde::Deserialize;

use super::{Scene, SceneError};

/// `[base_pose]`: the scene publishes its base orientation (`rodshape run --sensor sim:`
/// with `--base-pose udp://...` sends it there; firmware-sim does not send base poses yet).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasePoseTable {
    /// Orientations a second [default: the sensor's sample rate, one per sample].
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Each orientation is sent this long before the sensor's sample of the same instant,
    /// ms (negative: after). Default 0.5: a robot controller's pose is usually fresher
    /// than a filtered force sample; it also leaves the reader thread the time to take it.
    #[serde(default = "default_lead")]
    pub lead_ms: f64,
    /// The stream stops after this many seconds (a robot driver that hangs) [default: never].
    #[serde(default)]
    pub stall_after_s: Option<f64>,
    /// Each datagram carries the base's acceleration (`[base_motion]`'s, world frame) when
    /// the scene has one [default: true]; false: orientations only, as a robot driver that
    /// publishes none (the daemon then estimates under the weight alone).
    #[serde(default = "yes")]
    pub acceleration: bool,
}

fn yes() -> bool {
    true
}

fn default_lead() -> f64 {
    0.5
}

impl Default for BasePoseTable {
    fn default() -> Self {
        Self {
            rate_hz: None,
            lead_ms: default_lead(),
            stall_after_s: None,
            acceleration: true,
        }
    }
}

/// The schedule of a scene's base orientations, on the simulator's clock (s since boot).
#[derive(Clone, Debug)]
pub struct PoseSchedule {
    scene: Scene,
    /// The scene's frame at rest in the world (z up).
    rest_in_world: DQuat,
    period: f64,
    lead: f64,
    stall_after: Option<f64>,
    /// The datagrams carry the base's acceleration.
    acceleration: bool,
    next: u64,
}

impl PoseSchedule {
    /// The schedule of `scene`'s `[base_pose]` (or the defaults), at `sensor_period` s a
    /// sample. The scene must have weight, at 9.81 m/s² (what the daemon's world has).
    pub fn new(scene: &Scene, table: BasePoseTable, sensor_period: f64) -> Result<Self, SceneError> {
        let invalid = |key: &str, value: String, expected: &str| SceneError::Invalid {
            key: key.to_owned(),
            value,
            expected: expected.to_owned(),
        };
        let g = scene.rod.default_gravity();
        if scene.rod.active_gravity().is_none() || (g.length() - crate::rod::STANDARD_GRAVITY).abs() > 1e-9 {
            return Err(invalid(
                "base_pose",
                format!("gravity {g} m/s²"),
                "a base-pose stream needs the rod's weight ([effects.gravity]) at 9.81 m/s², the daemon's world",
            ));
        }
        let period = match table.rate_hz {
            Some(hz) if hz.is_finite() && hz > 0.0 && hz <= 100_000.0 => 1.0 / hz,
            Some(hz) => {
                return Err(invalid(
                    "base_pose.rate_hz",
                    hz.to_string(),
                    "must be in (0, 100000] Hz",
                ));
            }
            None => sensor_period,
        };
        if !(table.lead_ms.is_finite() && table.lead_ms.abs() <= 1000.0) {
            return Err(invalid(
                "base_pose.lead_ms",
                table.lead_ms.to_string(),
                "must be a number of ms within +-1000",
            ));
        }
        if let Some(s) = table.stall_after_s
            && !(s.is_finite() && s >= 0.0)
        {
            return Err(invalid(
                "base_pose.stall_after_s",
                s.to_string(),
                "must be 0 or more seconds",
            ));
        }
        Ok(Self {
            rest_in_world: DQuat::from_rotation_arc(g.normalize(), DVec3::NEG_Z),
            scene: scene.clone(),
            period,
            lead: table.lead_ms * 1e-3,
            stall_after: table.stall_after_s,
            acceleration: table.acceleration && scene.base_motion.is_some(),
            next: 0,
        })
    }

    /// The base orientation in the world at time `t` (s): `rest_in_world * tilt(t)`.
    pub fn orientation_at(&self, t: f64) -> DQuat {
        match &self.scene.base_tilt {
            Some(tilt) => self.rest_in_world * tilt.orientation_at(t),
            None => self.rest_in_world,
        }
    }

    /// The base point's acceleration in the world at time `t` (s), m/s² (gravity not
    /// included): `rest_in_world a(t)`; `None` when the stream carries none.
    pub fn acceleration_at(&self, t: f64) -> Option<DVec3> {
        self.acceleration
            .then(|| self.rest_in_world * self.scene.base_acceleration_at(t))
    }

    /// When the next orientation is to be sent, s (infinite once the stream stalled).
    pub fn next_due(&self) -> f64 {
        let t = self.next as f64 * self.period;
        if self.stall_after.is_some_and(|s| t > s) {
            return f64::INFINITY;
        }
        (t - self.lead).max(0.0)
    }

    /// Calls `send(t, orientation, acceleration)` for every orientation due by `now`,
    /// oldest first (the acceleration when the stream carries it).
    pub fn poll(&mut self, now: f64, mut send: impl FnMut(f64, DQuat, Option<DVec3>)) {
        while self.next_due() <= now {
            let t = self.next as f64 * self.period;
            self.next += 1;
            send(t, self.orientation_at(t), self.acceleration_at(t));
        }
    }
}

/// One orientation as the daemon's UDP stream takes it, `{"t":..,"orientation":[w,x,y,z]}`,
/// with `"acceleration":[ax,ay,az]` when given, into `out` (replaced; no allocation once it
/// has the room).
pub fn datagram(out: &mut String, t: f64, q: DQuat, acceleration: Option<DVec3>) {
    out.clear();
    let _ = write!(
        out,
        "{{\"t\":{t:?},\"orientation\":[{:?},{:?},{:?},{:?}]",
        q.w, q.x, q.y, q.z
    );
    if let Some(a) = acceleration {
        let _ = write!(out, ",\"acceleration\":[{:?},{:?},{:?}]", a.x, a.y, a.z);
    }
    out.push('}');
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::{Rod, gravity_in_base};
    use crate::scene::{BaseTilt, Effects, GravityEffect, LoadProgram, SensorTable};

    fn scene(acceleration: [f64; 3]) -> Scene {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        let effects = Effects {
            gravity: Some(GravityEffect {
                linear_density: Some(0.2),
                acceleration: Some(acceleration),
            }),
            ..Effects::default()
        };
        let load = LoadProgram::Constant {
            force: [0.0, 0.3, 0.0],
            moment: [0.0; 3],
        };
        Scene::new(rod, SensorTable::default(), load, effects)
            .unwrap()
            .with_base_tilt(BaseTilt {
                axis: [0.0, 1.0, 1.0],
                amplitude_deg: 40.0,
                frequency_hz: 0.7,
                phase: 0.3,
            })
            .unwrap()
    }

    /// The published orientation turns back into the gravity the simulator's truth uses,
    /// also when the scene's gravity at rest is not along -z.
    #[test]
    fn the_orientation_gives_back_the_scenes_gravity() {
        for g in [[0.0, 0.0, -9.81], [9.81, 0.0, 0.0], [0.0, -9.81 * 0.6, 9.81 * 0.8]] {
            let scene = scene(g);
            let mut s = PoseSchedule::new(&scene, BasePoseTable::default(), 1e-3).unwrap();
            let mut sent = Vec::new();
            s.poll(0.0105, |t, q, a| {
                assert_eq!(a, None, "no [base_motion]: no acceleration");
                sent.push((t, q));
            });
            // Sample instants 0, 1 ms, ... each 0.5 ms ahead: the one of 11 ms is due at 10.5 ms.
            assert_eq!(sent.len(), 12);
            for (k, (t, q)) in sent.iter().enumerate() {
                assert_eq!(*t, k as f64 * 1e-3);
                let d = (gravity_in_base(*q) - scene.gravity_at(*t)).length();
                assert!(d < 1e-14, "{g:?} at {t}: {d:e}");
            }
        }
    }

    #[test]
    fn the_stream_stalls_and_bad_tables_are_refused() {
        let scene = scene([0.0, 0.0, -9.81]);
        let table = BasePoseTable {
            rate_hz: Some(100.0),
            lead_ms: 0.0,
            stall_after_s: Some(0.05),
            acceleration: true,
        };
        let mut s = PoseSchedule::new(&scene, table, 1e-3).unwrap();
        let mut n = 0;
        s.poll(10.0, |_, _, _| n += 1);
        assert_eq!(n, 6, "0, 10, ..., 50 ms");
        assert_eq!(s.next_due(), f64::INFINITY);
        for (t, key) in [
            (
                BasePoseTable {
                    rate_hz: Some(0.0),
                    ..table
                },
                "base_pose.rate_hz",
            ),
            (
                BasePoseTable {
                    lead_ms: f64::NAN,
                    ..table
                },
                "base_pose.lead_ms",
            ),
            (
                BasePoseTable {
                    stall_after_s: Some(-1.0),
                    ..table
                },
                "base_pose.stall_after_s",
            ),
        ] {
            let e = PoseSchedule::new(&scene, t, 1e-3).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        let e = PoseSchedule::new(&self::scene([0.0, 0.0, -1.62]), table, 1e-3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("9.81"), "{e}");
        let mut line = String::new();
        datagram(&mut line, 0.25, DQuat::IDENTITY, None);
        assert_eq!(line, r#"{"t":0.25,"orientation":[1.0,0.0,0.0,0.0]}"#);
        assert_eq!(
            crate::daemon::base_pose::parse_datagram(line.as_bytes()).unwrap(),
            (0.25, DQuat::IDENTITY, glam::DVec3::ZERO)
        );
        let a = DVec3::new(0.5, -3.25, 1e-3);
        datagram(&mut line, 0.25, DQuat::IDENTITY, Some(a));
        assert_eq!(
            line,
            r#"{"t":0.25,"orientation":[1.0,0.0,0.0,0.0],"acceleration":[0.5,-3.25,0.001]}"#
        );
        assert_eq!(
            crate::daemon::base_pose::parse_datagram(line.as_bytes()).unwrap(),
            (0.25, DQuat::IDENTITY, a)
        );
    }

    /// A base that tilts and translates: the stream's orientation and acceleration give back
    /// the truth's apparent gravity `R(t)^T (g - a(t))`; without `acceleration` it carries none.
    #[test]
    fn the_acceleration_gives_back_the_scenes_apparent_gravity() {
        use crate::daemon::base_pose::apparent_gravity;
        use crate::scene::BaseMotion;
        for g in [[0.0, 0.0, -9.81], [0.0, -9.81 * 0.6, 9.81 * 0.8]] {
            let mut scene = scene(g);
            scene.base_motion = Some(BaseMotion {
                axis: [0.2, 1.0, -0.4],
                amplitude_m: 0.3,
                frequency_hz: 1.3,
                phase: 0.4,
            });
            scene.validate().unwrap();
            let mut s = PoseSchedule::new(&scene, BasePoseTable::default(), 1e-3).unwrap();
            let mut n = 0;
            s.poll(0.5, |t, q, a| {
                let a = a.expect("the stream carries the acceleration");
                let d = (apparent_gravity(q, a) - scene.gravity_at(t)).length();
                assert!(d < 1e-13, "{g:?} at {t}: {d:e}");
                n += 1;
            });
            assert!(n > 400 && scene.base_acceleration_at(0.1).length() > 1.0, "{n}");
            let table = BasePoseTable {
                acceleration: false,
                ..BasePoseTable::default()
            };
            let mut s = PoseSchedule::new(&scene, table, 1e-3).unwrap();
            s.poll(0.01, |_, _, a| assert_eq!(a, None));
        }
    }
}
