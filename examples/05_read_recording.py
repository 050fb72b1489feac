"""Reading an MCAP recording: the channels of a session, the optimiser's optima and the PSM's joints over time.

``needleguide record --duration 10 --out session.mcap`` records every documented key of a running system;
``python examples/05_read_recording.py session.mcap`` then lists its channels with their message counts,
reads the JSON optima (z*, H) and decodes the PSM's joint states (ROS 2 CDR, sensor_msgs/JointState) with
nothing but the mcap and rosbags packages. Foxglove and Lichtblick open the same file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

OPTIMUM = "needleguide/optimiser/optimum"  # docs/bus.md
JOINT_STATE = "sensor_msgs/msg/JointState"


def main(path: Path) -> dict[str, Any]:
    store = get_typestore(Stores.ROS2_HUMBLE)
    optima: list[dict[str, Any]] = []
    joints: list[tuple[float, list[float]]] = []  # (log time [s], the PSM's six joints)
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, f"{path} has no summary"
        counts = {
            channel.topic: summary.statistics.channel_message_counts.get(channel_id, 0)
            for channel_id, channel in summary.channels.items()
        }
        psm_js = [topic for topic in counts if topic.endswith("measured_js") and "PSM" in topic and "jaw" not in topic]
        for schema, channel, message in reader.iter_messages(topics=[OPTIMUM, *psm_js]):
            if channel.message_encoding == "json":
                optima.append(json.loads(message.data))
            elif schema is not None and schema.name == JOINT_STATE:
                state = store.deserialize_cdr(message.data, JOINT_STATE)
                joints.append((message.log_time / 1e9, [float(v) for v in state.position]))
    for topic, count in sorted(counts.items()):
        print(f"{count:7d}  {topic}")
    feasible = [o for o in optima if o.get("feasible")]
    if feasible:
        print(f"last optimum: z* = {feasible[-1]['z_star']}, H = {feasible[-1]['H']:.3f} ({len(optima)} received)")
    if joints:
        q = np.array([position for _, position in joints])
        span_s = joints[-1][0] - joints[0][0]
        print(f"PSM joints: {len(q)} states over {span_s:.1f} s")
        print(f"  q1..q6 from {q.min(0).round(3).tolist()} to {q.max(0).round(3).tolist()}")
    return {"counts": counts, "optima": optima, "joints": joints}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path)
    main(parser.parse_args().file)
