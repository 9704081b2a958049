//! `--base-pose ros2:/tf` in process: a robot's transforms published with ros2-client on
//! `lo` (world -> tool0 moving on /tf, tool0 -> ft_sensor fixed on /tf_static, as a robot's
//! state publisher sends them); the reader composes the chain from the world down to the
//! sensor frame, turns it to the rod's base by the mounting, and puts the newest into the
//! base-pose slot; a transform of the base frame that is not a rotation is counted.

use std::time::{Duration, Instant};

use glam::{DMat3, DQuat, DVec3};
use rodshape::ros2::msg::{Header, Quaternion, TFMessage, Time, Transform, TransformStamped};
use rodshape::ros2::{Network, TfOptions, base_pose_stream};
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name};

fn transform(parent: &str, child: &str, q: DQuat, stamp: f64) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp: Time::from_unix(stamp),
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform {
            translation: DVec3::new(0.1, 0.0, 0.3).into(),
            rotation: Quaternion {
                x: q.x,
                y: q.y,
                z: q.z,
                w: q.w,
            },
        },
    }
}

#[test]
fn the_base_orientation_is_composed_from_tf() {
    let domain = crate::common::dds_domain(3);
    let network = Network {
        domain_id: domain,
        interface: Some("lo".into()),
    };
    let mounting = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_z(-1.1);
    let mut stream = base_pose_stream(&TfOptions {
        network,
        topic: "/tf".into(),
        frame: "ft_sensor".into(),
        world: "world".into(),
        base_in_frame: mounting,
    })
    .unwrap();

    let (_context, mut node) = crate::common::ros2_node(domain, "robot_state");
    let reliable = QosProfile::subscription_default().reliability(Reliability::Reliable {
        when_full: WhenFull::Wait(Duration::from_secs(1)),
    });
    let tf_qos = reliable
        .clone()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 100 });
    let static_qos = reliable
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let ty = || MessageTypeName::new("tf2_msgs", "TFMessage");
    let tf = node
        .create_topic(&Name::new("/", "tf").unwrap(), ty(), &tf_qos)
        .unwrap();
    let tf_static = node
        .create_topic(&Name::new("/", "tf_static").unwrap(), ty(), &static_qos)
        .unwrap();
    let tf = node.create_publisher::<TFMessage>(&tf, None).unwrap();
    let tf_static = node.create_publisher::<TFMessage>(&tf_static, None).unwrap();
    let flange_to_sensor = DQuat::from_rotation_y(0.3);
    tf_static
        .publish(TFMessage {
            transforms: vec![transform("tool0", "ft_sensor", flange_to_sensor, 1.0)],
        })
        .unwrap();
    // The arm turns: world -> base_link fixed in the message too, base_link -> tool0 moving.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut k = 0;
    let want = loop {
        assert!(Instant::now() < deadline, "no base pose from /tf: {stream:?}");
        let stamp = 2.0 + k as f64;
        let arm = DQuat::from_rotation_z(0.01 * k as f64) * DQuat::from_rotation_x(0.7);
        tf.publish(TFMessage {
            transforms: vec![
                transform("world", "base_link", DQuat::from_rotation_z(0.2), stamp),
                transform("base_link", "tool0", arm, stamp),
            ],
        })
        .unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(30));
        // Once the reader keeps up (matched, /tf_static in), the newest is this message's.
        if stream.newest().is_some_and(|p| p.t == stamp) {
            break DQuat::from_rotation_z(0.2) * arm * flange_to_sensor * DQuat::from_mat3(&mounting);
        }
    };
    let p = stream.newest().unwrap();
    let d = p.orientation.dot(want).abs();
    assert!((1.0 - d).abs() < 1e-12, "orientation {} against {want}", p.orientation);
    let g = rodshape::rod::gravity_in_base(want);
    assert!((p.gravity - g).length() < 1e-12, "{} against {g}", p.gravity);
    // Not a rotation: counted, the last good one holds.
    tf.publish(TFMessage {
        transforms: vec![TransformStamped {
            child_frame_id: "ft_sensor".into(),
            ..transform("tool0", "ft_sensor", DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), 9.0)
        }],
    })
    .unwrap();
    let t0 = Instant::now();
    while stream.counts().rejected == 0 && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(stream.counts().rejected, 1, "{stream:?}");
    assert_eq!(stream.newest().unwrap().t, p.t);
    let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
    assert!(said.iter().any(|m| m.contains("|q| = 0.000000")), "{said:?}");
    stream.finish();
}
