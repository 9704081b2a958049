"""Reads an MCAP file with the independent Python `mcap` reader (tests/mcap_python.rs).

    python read_mcap.py FILE

Prints one JSON object: the chunks' compression, the topics with their schema names and
message counts, the /tf transforms, and every /wrench and /shape message's fields that
the test compares with the daemon's JSON lines.
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        compression = sorted({c.compression for c in summary.chunk_indexes})
        topics = {}
        wrenches, shapes, tf = [], [], []
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(channel.topic, {"schema": schema.name, "encoding": channel.message_encoding,
                                                  "count": 0})
            t["count"] += 1
            data = json.loads(message.data)
            if channel.topic == "/wrench":
                w = data["wrench"]
                wrenches.append({"seq": data["seq"], "header": data["header"],
                                 "force": [w["force"][k] for k in "xyz"],
                                 "torque": [w["torque"][k] for k in "xyz"],
                                 "log_time": message.log_time})
            elif channel.topic == "/shape":
                shapes.append({"seq": data["seq"], "positions": [[p[k] for k in "xyz"] for p in data["positions"]]})
            elif channel.topic == "/tf":
                tf.extend(data["transforms"])
    json.dump({"compression": compression, "chunks": len(summary.chunk_indexes), "topics": topics,
               "wrenches": wrenches, "shapes": shapes, "tf": tf}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
