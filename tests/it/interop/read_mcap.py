"""Reads an MCAP file with the independent Python `mcap` reader (tests/mcap_python.rs), and
decodes its messages with the decoders Foxglove publishes beside it: `mcap_ros2` for CDR
(from the file's own `ros2msg` schemas) and `mcap_protobuf` for protobuf (from its
descriptors).

    python read_mcap.py FILE

Prints one JSON object: the chunks' compression, the topics with their schema names,
encodings and message counts, the /tf transforms, every /wrench and /shape message's fields
that the test compares with the daemon's JSON lines, and each /shape/scene line strip and
/shape/tip pose.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders


def xyz(v):
    return [v.x, v.y, v.z]


def main(path):
    factories = [Ros2Decoders(), ProtobufDecoders()]
    decoders = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        compression = sorted({c.compression for c in summary.chunk_indexes})
        topics = {}
        out = {"wrenches": [], "shapes": [], "tf": [], "scenes": [], "tips": []}
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(channel.topic, {"schema": schema.name, "encoding": channel.message_encoding,
                                                  "schema_encoding": schema.encoding, "count": 0})
            t["count"] += 1
            if channel.message_encoding == "json":
                continue
            if channel.id not in decoders:
                decoders[channel.id] = next(d for d in (fac.decoder_for(channel.message_encoding, schema)
                                                        for fac in factories) if d is not None)
            m = decoders[channel.id](message.data)
            if channel.topic == "/wrench":
                out["wrenches"].append({"seq": m.seq, "host_time": m.host_time,
                                        "header": {"stamp": {"sec": m.header.stamp.sec,
                                                             "nanosec": m.header.stamp.nanosec},
                                                   "frame_id": m.header.frame_id},
                                        "force": xyz(m.wrench.force), "torque": xyz(m.wrench.torque),
                                        "sensor_time": list(m.sensor_time), "log_time": message.log_time})
            elif channel.topic == "/shape":
                out["shapes"].append({"seq": m.seq, "scheme": m.scheme, "segments": m.segments,
                                      "flags": list(m.flags), "positions": [xyz(p) for p in m.positions],
                                      "true_tip": [xyz(p) for p in m.true_tip]})
            elif channel.topic == "/shape/scene":
                rod = next(e for e in m.entities if e.id == "rod")
                out["scenes"].append({"seq": int(next(kv.value for kv in rod.metadata if kv.key == "seq")),
                                      "frame_id": rod.frame_id,
                                      "points": [xyz(p) for p in rod.lines[0].points],
                                      "spheres": [xyz(s.pose.position) for s in rod.spheres]})
            elif channel.topic == "/shape/tip":
                p = m.pose
                out["tips"].append({"frame_id": m.frame_id, "position": xyz(p.position),
                                    "orientation": [p.orientation.x, p.orientation.y, p.orientation.z,
                                                    p.orientation.w]})
            elif channel.topic == "/tf":
                out["tf"].extend({"parent_frame_id": t.parent_frame_id, "child_frame_id": t.child_frame_id,
                                  "translation": {"x": t.translation.x, "y": t.translation.y,
                                                  "z": t.translation.z},
                                  "rotation": {"x": t.rotation.x, "y": t.rotation.y, "z": t.rotation.z,
                                               "w": t.rotation.w}} for t in m.transforms)
    json.dump({"compression": compression, "chunks": len(summary.chunk_indexes), "topics": topics, **out},
              sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
