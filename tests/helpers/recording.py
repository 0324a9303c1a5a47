"""Shared builders for the recording tests: seeded synthetic bus traffic."""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from pathlib import Path

from stack.recording.writer import McapRecorder

T0_NS = 1_700_000_000_000_000_000  # a wall-clock epoch time (Nov 2023)

TOPIC_SCHEMAS: dict[str, str] = {
    "antfield/robot/scan": "foxglove.LaserScan",
    "antfield/robot/odom": "antfield.Odometry",
    "antfield/robot/cmd_vel": "antfield.VelocityCommand",
    "antfield/robot/map": "foxglove.Grid",
}


def schema_bytes(name: str) -> bytes:
    return json.dumps({"title": name, "type": "object"}, sort_keys=True).encode()


@dataclass(frozen=True)
class Sent:
    topic: str
    schema_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


def traffic(n: int, seed: int, topics: list[str] | None = None) -> list[Sent]:
    """``n`` messages spread over ``topics`` with increasing receive times (1 ms apart, with
    jitter) and stamps a little earlier, payloads of random size and content."""
    rng = random.Random(seed)
    names = topics if topics is not None else list(TOPIC_SCHEMAS)
    out: list[Sent] = []
    t = T0_NS
    for i in range(n):
        topic = rng.choice(names)
        t += 1_000_000 + rng.randrange(0, 200_000)
        values = [rng.random() for _ in range(rng.randrange(1, 40))]
        body = {"i": i, "stamp_ns": t - 5_000, "v": values}
        out.append(
            Sent(topic, TOPIC_SCHEMAS[topic], json.dumps(body).encode(), t, t - 5_000)
        )
    return out


def record(path: Path, messages: list[Sent], **options: object) -> McapRecorder:
    """Write ``messages`` to ``path`` (options go to McapRecorder) and finish."""
    recorder = McapRecorder(path, **options)  # type: ignore[arg-type]
    with recorder:
        for m in messages:
            recorder.write_message(
                m.topic, m.schema_name, schema_bytes(m.schema_name), "json", m.data,
                m.log_time_ns, m.publish_time_ns,
            )
    return recorder
