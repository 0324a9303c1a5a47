"""``antfield cat FILE [--topics ...] [--json]``: the messages of a recording, one per line."""

from __future__ import annotations

import argparse
import base64
import json
import sys
from typing import Any

from stack.recording import iter_messages
from stack.recording.replay import TopicSelector, recording_span
from tools.argtypes import non_negative_int, positive_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "cat",
        help="print the messages of recordings as lines (JSON with --json)",
        description="Messages in log-time order (several files are merged). With --json each "
        "line is {topic, schema, log_time_ns, publish_time_ns, sequence, message}; a payload "
        "that is not JSON is given as data_base64.",
    )
    p.add_argument("files", nargs="+", help="MCAP files")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="names or keys to print")
    p.add_argument("--regex", nargs="+", metavar="RE", help="keys matching these")
    p.add_argument("--exclude", nargs="+", metavar="RE", help="leave out keys matching these")
    p.add_argument("--start-time", type=non_negative_int, metavar="NS",
                   help="first log time (ns, inclusive)")
    p.add_argument("--end-time", type=non_negative_int, metavar="NS",
                   help="last log time (ns, exclusive)")
    p.add_argument("--limit", type=positive_int, help="stop after this many messages")
    p.add_argument("--json", action="store_true", help="JSON lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    selector = TopicSelector.of(args.topics, args.regex, args.exclude)
    span = recording_span(args.files)
    topics = sorted(t for t in span.topics if selector.matches(t))
    out = sys.stdout
    messages = iter_messages(args.files, topics=topics, start_time=args.start_time,
                             end_time=args.end_time)
    for n, m in enumerate(messages):
        if args.limit is not None and n >= args.limit:
            break
        if args.json:
            line: dict[str, Any] = {
                "topic": m.topic, "schema": m.schema_name, "log_time_ns": m.log_time_ns,
                "publish_time_ns": m.publish_time_ns, "sequence": m.sequence,
            }
            try:
                line["message"] = json.loads(m.data)
            except (ValueError, UnicodeDecodeError):
                line["data_base64"] = base64.b64encode(m.data).decode("ascii")
            out.write(json.dumps(line, separators=(",", ":")) + "\n")
        else:
            text = m.data.decode("utf-8", errors="replace")
            out.write(f"{m.log_time_ns} {m.topic} [{m.schema_name or '-'}] {text}\n")
    out.flush()
    return 0
