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
from cyclonedds.idl.types import float64, int32, sequence, uint32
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


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "subscribe":
        subscribe(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    elif mode == "publish":
        publish(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6]))
    else:
        sys.exit("unknown mode " + mode)
