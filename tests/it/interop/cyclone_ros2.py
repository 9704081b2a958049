"""ROS 2 messages over Cyclone DDS, an independent DDS implementation, for rodshape's
interop tests (tests/ros2_interop.rs). No ROS install: the ROS 2 message types are
declared here as IDL structs with the type names ROS 2's DDS middlewares use.

    python cyclone_ros2.py subscribe NAMESPACE COUNT TIMEOUT_S
        prints one JSON line per message on NAMESPACE/{shape,tip,wrench} and /tf_static,
        until COUNT of each (and the static transform) arrived or TIMEOUT_S passed;
        "ready" first, once the readers exist.
    python cyclone_ros2.py publish TOPIC FRAME COUNT RATE_HZ WAIT_S
        waits up to WAIT_S for a subscriber, then publishes COUNT WrenchStamped
        messages at RATE_HZ (reliable), message i carrying force (i, 2i, -i) / 1000 and
        torque (0.5, -0.25, i / 1e4) and the current time as its stamp; prints one JSON
        line per message sent.
    python cyclone_ros2.py publish_imu TOPIC FRAME RATE_HZ FX FY FZ BAD WAIT_S
        waits up to WAIT_S for a subscriber, prints "matched", then publishes
        sensor_msgs/Imu readings at RATE_HZ (reliable) until its stdin closes: each with
        the current time as its stamp, linear_acceleration (FX, FY, FZ) m/s², angular
        velocity zero; with BAD = 1, after each good one six bad ones: a NaN, one of
        25 g, one in another frame, one stamped 1 s earlier, one whose
        linear_acceleration_covariance[0] is -1, and (from another participant) one cut
        after its header. Prints {"done": {kind: count}} at the end.
    python cyclone_ros2.py publish_joint_state TOPIC RATE_HZ NAMES EFFORTS BAD WAIT_S
        as publish_imu, sensor_msgs/JointState messages: the joints NAMES (comma-separated)
        with the efforts EFFORTS (comma-separated), positions and no velocities; with
        BAD = 1, after each good one six bad ones: the last joint missing, the effort one
        short, the last effort NaN, the last effort -1, one stamped 1 s earlier, and (from
        another participant) one cut after its header.

The network comes from CYCLONEDDS_URI (the tests bind it to lo, multicast off, peer
127.0.0.1), the domain from ROS_DOMAIN_ID.
"""

import json
import os
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Path(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    header: Header
    poses: sequence[PoseStamped]


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header
    wrench: Wrench


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class CutJointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    """A malformed JointState: its header alone, under the JointState's type name."""
    header: Header


@dataclass
class CutImu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    """A malformed Imu: its header alone, under the Imu's type name."""
    header: Header


@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: array[float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: array[float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: array[float64, 9]


def xyz(v):
    return [v.x, v.y, v.z]


def xyzw(q):
    return [q.x, q.y, q.z, q.w]


def header(h):
    return {"stamp": [h.stamp.sec, h.stamp.nanosec], "frame_id": h.frame_id}


def pose(p):
    return {"position": xyz(p.position), "orientation": xyzw(p.orientation)}


def emit(obj):
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def dds_name(ros_name):
    return "rt" + ros_name


def subscribe(namespace, count, timeout):
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    sensor = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(1000))
    latched = Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    ns = namespace.rstrip("/")
    readers = {
        "shape": DataReader(dp, Topic(dp, dds_name(ns + "/shape"), Path), qos=sensor),
        "tip": DataReader(dp, Topic(dp, dds_name(ns + "/tip"), PoseStamped), qos=sensor),
        "wrench": DataReader(dp, Topic(dp, dds_name(ns + "/wrench"), WrenchStamped), qos=sensor),
        "tf_static": DataReader(dp, Topic(dp, dds_name("/tf_static"), TFMessage), qos=latched),
    }
    emit("ready")
    got = {k: 0 for k in readers}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(got[k] >= (1 if k == "tf_static" else count) for k in got):
            break
        idle = True
        for kind, reader in readers.items():
            for m in reader.take(N=256):
                idle = False
                if type(m).__name__ == "InvalidSample":
                    continue  # an instance state change (the writer went away), no data
                got[kind] += 1
                if kind == "shape":
                    emit({"topic": kind, "header": header(m.header),
                          "poses": [dict(pose(p.pose), header=header(p.header)) for p in m.poses]})
                elif kind == "tip":
                    emit({"topic": kind, "header": header(m.header), "pose": pose(m.pose)})
                elif kind == "wrench":
                    emit({"topic": kind, "header": header(m.header),
                          "force": xyz(m.wrench.force), "torque": xyz(m.wrench.torque)})
                else:
                    emit({"topic": kind, "transforms": [
                        {"header": header(t.header), "child_frame_id": t.child_frame_id,
                         "translation": xyz(t.transform.translation),
                         "rotation": xyzw(t.transform.rotation)} for t in m.transforms]})
        if idle:
            time.sleep(0.002)
    emit({"done": got})


def publish(topic, frame, count, rate, wait):
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
              Policy.History.KeepLast(1000))
    writer = DataWriter(dp, Topic(dp, dds_name(topic), WrenchStamped), qos=qos)
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        if writer.get_matched_subscriptions():
            break
        time.sleep(0.01)
    else:
        emit({"error": "no subscriber matched within %s s" % wait})
        sys.exit(2)
    emit("matched")
    # Let the subscriber's side finish matching (its reader learns of this writer too).
    time.sleep(0.5)
    period = 1.0 / rate
    start = time.monotonic()
    for i in range(count):
        now = time.time()
        sec = int(now)
        msg = WrenchStamped(
            header=Header(stamp=Time(sec=sec, nanosec=int((now - sec) * 1e9)), frame_id=frame),
            wrench=Wrench(force=Vector3(i / 1000.0, 2 * i / 1000.0, -i / 1000.0),
                          torque=Vector3(0.5, -0.25, i / 1e4)),
        )
        writer.write(msg)
        emit({"i": i, "stamp": [msg.header.stamp.sec, msg.header.stamp.nanosec]})
        next_at = start + (i + 1) * period
        pause = next_at - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    # Reliable: give the last ones time to be acknowledged before the writer goes.
    time.sleep(1.0)
    emit({"done": count})


def stamp(t):
    sec = int(t // 1)
    return Time(sec=sec, nanosec=min(int((t - sec) * 1e9), 999999999))


def imu(t, frame, f, covariance0=0.0):
    return Imu(
        header=Header(stamp=stamp(t), frame_id=frame),
        orientation=Quaternion(0.0, 0.0, 0.0, 1.0),
        orientation_covariance=[-1.0] + [0.0] * 8,
        angular_velocity=Vector3(0.0, 0.0, 0.0),
        angular_velocity_covariance=[0.0] * 9,
        linear_acceleration=Vector3(*f),
        linear_acceleration_covariance=[covariance0] + [0.0] * 8,
    )


def publish_imu(topic, frame, rate, f, bad, wait):
    nan = float("nan")

    def messages(now):
        yield "good", imu(now, frame, f)
        if bad:
            yield "nan", imu(now, frame, (f[0], nan, f[2]))
            yield "25g", imu(now, frame, (0.0, 0.0, 25 * 9.80665))
            yield "frame", imu(now, frame + "_other", f)
            yield "went_back", imu(now - 1.0, frame, f)
            yield "no_acceleration", imu(now, frame, f, covariance0=-1.0)

    cut = (lambda now: CutImu(header=Header(stamp=stamp(now), frame_id=frame))) if bad else None
    publish_until_closed(topic, Imu, CutImu, rate, messages, cut, wait)


def publish_joint_state(topic, rate, names, efforts, bad, wait):
    def joints(now, names, efforts):
        return JointState(header=Header(stamp=stamp(now), frame_id=""), name=names,
                          position=[0.0] * len(names), velocity=[], effort=efforts)

    def messages(now):
        yield "good", joints(now, names, efforts)
        if bad:
            yield "missing", joints(now, names[:-1], efforts[:-1])
            yield "short", joints(now, names, efforts[:-1])
            yield "nan", joints(now, names, efforts[:-1] + [float("nan")])
            yield "negative", joints(now, names, efforts[:-1] + [-1.0])
            yield "went_back", joints(now - 1.0, names, efforts)

    cut = (lambda now: CutJointState(header=Header(stamp=stamp(now), frame_id=""))) if bad else None
    publish_until_closed(topic, JointState, CutJointState, rate, messages, cut, wait)


def publish_until_closed(topic, kind, cut_kind, rate, messages, cut, wait):
    """Waits up to `wait` s for a subscriber, prints "matched", then writes the messages
    of `messages(now)` at `rate` Hz (and, when `cut` is given, `cut(now)` from another
    participant) until stdin closes; prints {"done": {kind: count}}."""
    import threading

    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
              Policy.History.KeepLast(1000))
    writer = DataWriter(dp, Topic(dp, dds_name(topic), kind), qos=qos)
    writers = [writer]
    if cut:
        # Another participant sends the malformed ones (one topic, one type per participant).
        dp_cut = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))
        cut_writer = DataWriter(dp_cut, Topic(dp_cut, dds_name(topic), cut_kind), qos=qos)
        writers.append(cut_writer)
    deadline = time.monotonic() + wait
    while not all(w.get_matched_subscriptions() for w in writers):
        if time.monotonic() > deadline:
            emit({"error": "no subscriber matched within %s s" % wait})
            sys.exit(2)
        time.sleep(0.01)
    emit("matched")
    closed = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
    sent = {"good": 0}
    period = 1.0 / rate
    start = time.monotonic()
    i = 0
    while not closed.is_set():
        now = time.time()
        for what, m in messages(now):
            writer.write(m)
            sent[what] = sent.get(what, 0) + 1
        if cut:
            cut_writer.write(cut(now))
            sent["cut"] = sent.get("cut", 0) + 1
        i += 1
        pause = start + i * period - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    emit({"done": sent})


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "subscribe":
        subscribe(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    elif mode == "publish":
        publish(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6]))
    elif mode == "publish_imu":
        publish_imu(sys.argv[2], sys.argv[3], float(sys.argv[4]),
                    (float(sys.argv[5]), float(sys.argv[6]), float(sys.argv[7])),
                    sys.argv[8] == "1", float(sys.argv[9]))
    elif mode == "publish_joint_state":
        publish_joint_state(sys.argv[2], float(sys.argv[3]), sys.argv[4].split(","),
                            [float(v) for v in sys.argv[5].split(",")], sys.argv[6] == "1",
                            float(sys.argv[7]))
    else:
        sys.exit("unknown mode " + mode)
