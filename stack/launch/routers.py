"""Access control enforced by Zenoh routers, for graphs whose nodes sit behind them.

A session checks what arrives by the certificate of the link it came over. A node behind
a router receives everything over the router's link, so its own rules could not tell the
planner from the controller. The router can tell them apart: each of its clients has its
own link. With ``security.access_control`` and nodes placed behind routers
(:mod:`stack.launch.sessions`), the graph's sessions hold no rules and each router holds
them all (``antfield router --launch FILE``). These are the rules generated from the
launch files (:mod:`stack.security.acl`: each node may send its outputs and subscribe to
its inputs, the tools only read), plus the routers named as trusted forwarders. A
trusted router may send anything on the graph's keys, because the router on the far
side has already checked its own clients.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.launch.graph import plan_graph
from stack.launch.sessions import graph_subjects
from stack.launch.spec import load_launch
from stack.security.acl import ALL_MESSAGES, GRAPH_KEYS, AccessPolicy, Subject
from stack.security.keys import SUBJECT_RE


def router_policy(launch_files: Sequence[Path]) -> AccessPolicy:
    """The subjects of every graph in ``launch_files`` (their arguments' defaults), one
    per name: each host's half of a graph, or the whole."""
    subjects: dict[str, Subject] = {}
    for f in launch_files:
        launch = load_launch(f)
        for s in graph_subjects(launch, plan_graph(launch)):
            if s.name in subjects and subjects[s.name] != s:
                raise ConfigError(f"{f}: subject {s.name!r} differs from another launch "
                                  "file's (a node of the same name with other topics)")
            subjects.setdefault(s.name, s)
    return AccessPolicy(tuple(subjects.values()))


def router_access(policy: AccessPolicy, trusted: Sequence[str]) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for a router: ``policy``'s rules, and every
    message on the graph's keys from the ``trusted`` routers (their certificates'
    common names)."""
    for name in trusted:
        if not SUBJECT_RE.match(name):
            raise ConfigError(f"--trust {name!r}: a router's subject is letters, digits "
                              "and underscores, as `antfield keys init --name` made it")
        if name in policy.names():
            raise ConfigError(f"--trust {name}: that is a subject of the graph, not a router")
    section = policy.to_zenoh()
    if not trusted:
        return section
    section["rules"].append({"id": "routers/forward", "messages": list(ALL_MESSAGES),
                             "flows": ["ingress"], "permission": "allow",
                             "key_exprs": sorted(GRAPH_KEYS)})
    section["subjects"] += [{"id": n, "cert_common_names": [n]} for n in trusted]
    section["policies"].append({"id": "routers/policy", "rules": ["routers/forward"],
                                "subjects": list(trusted)})
    for p in section["policies"]:
        if p["id"] == "graph/egress":
            p["subjects"] = [*p["subjects"], *trusted]
    return section
