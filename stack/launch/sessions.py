"""The Zenoh configuration of every session of a launched graph: the hub's, each
node's, the recorder's.

The configuration file is chosen by :mod:`stack.transport.config`'s rule (the
launcher's ``--zenoh-config`` > ``ZENOH_CONFIG`` > the launch file's ``zenoh.config`` >
defaults) and read once here, so a missing or broken file fails the launch before
anything starts. The launch file's ``zenoh:`` settings then apply: the hub listens on its
loopback endpoint and on ``zenoh.listen``, connects to ``zenoh.connect``; every node
connects to the hub in ``zenoh.mode`` (a peer also listens on an ephemeral loopback
port, so peers link directly).

With ``security: {enabled: true}`` each session gets its own file in a private folder
(mode 0700, files 0600, removed when the graph stops): the base configuration, the hub
and listen endpoints as ``tls/``, its subject's certificate and password, and the
graph's access-control rules (:mod:`stack.security`), passed to the node with
``--zenoh-config`` so nothing secret is on a command line. The rules come from the
planned graph: each node's declared outputs and inputs after its remaps, plus the
``node/status`` and ``node/params`` every node publishes and the clock it follows.

A node (or the recorder) with its own ``zenoh: {mode, connect}`` joins through those
endpoints (its host's router, docs/routers.md) instead of the hub. With access control
the rules then go to the routers, not to the graph's sessions
(:mod:`stack.launch.routers`): a session checks what arrives by the certificate of the
link it came over, and behind a router everything comes over the router's link, so
only the router can tell its clients apart. Every node must then be behind a router.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.launch.graph import PlannedNode
from stack.launch.spec import PlacementSpec, ResolvedLaunch
from stack.messages.topics import CLOCK, NODE_PARAMS, NODE_STATUS
from stack.security.acl import LAUNCHER, RECORDER, TOOLS, AccessPolicy, Subject, node_subject
from stack.security.keys import load_keys
from stack.security.session import SessionSecurity, secure_endpoint
from stack.transport.config import (
    EPHEMERAL_ENDPOINT,
    TransportConfig,
    config_file,
    load_config_file,
    write_config,
)

FOXGLOVE = "foxglove_bridge"
"""The name of the bridge ``foxglove: true`` adds."""


def _launch_config(launch: ResolvedLaunch) -> Path | None:
    """The launch file's ``zenoh.config``: as given if it exists from here, else from the
    launch file's folder."""
    given = launch.spec.zenoh.config
    if not given:
        return None
    p = Path(given)
    if not p.is_absolute() and not p.exists():
        p = launch.source.parent / p
    return p


@dataclass
class GraphSessions:
    """Where the hub listens, its configuration, and each process's transport flags."""

    hub_endpoint: str
    hub_config: Any
    """A TransportConfig, or a ready ``zenoh.Config`` for a secured graph."""
    base_args: list[str]
    node_files: dict[str, Path] = field(default_factory=dict)
    private_dir: Path | None = None
    access: AccessPolicy | None = None
    node_args: dict[str, list[str]] = field(default_factory=dict)
    """The flags of processes placed behind a router (``zenoh:`` of a node, ``record:``)."""

    def args(self, name: str) -> list[str]:
        """The transport flags of process ``name`` (a node, ``recorder``)."""
        if name in self.node_args:
            return list(self.node_args[name])
        path = self.node_files.get(name)
        if self.private_dir is not None and path is None:
            raise ConfigError(f"security: process {name!r} has no session configuration "
                              "(not in the graph the rules were made from)")
        return ["--zenoh-config", str(path)] if path is not None else list(self.base_args)

    def close(self) -> None:
        """Remove the private folder of session files (idempotent)."""
        folder, self.private_dir = self.private_dir, None
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


def graph_subjects(launch: ResolvedLaunch, planned: Sequence[PlannedNode]) -> list[Subject]:
    """Every session's subject: the nodes, the launcher, the recorder, the tools."""
    ns = launch.spec.namespace
    own = (NODE_STATUS.name, NODE_PARAMS.name)
    subjects: list[Subject] = []
    for node in planned:
        reader = bool(node.node_type is not None
                      and getattr(node.node_type.node_class, "every_namespace", False))
        inputs = set(node.topics("subscribes"))
        if launch.spec.use_sim_time:
            inputs.add(node.spec.remap.get(CLOCK.name, CLOCK.name))
        subjects.append(node_subject(node.spec.name, node.spec.namespace or ns,
                                     [*node.topics("publishes"), *own], inputs, reader=reader))
    names = {s.name for s in subjects}
    extra = [node_subject(LAUNCHER, ns, ["launch/event", "log"], [], reader=True),
             node_subject(RECORDER, ns, own, [], reader=True),
             Subject(TOOLS, reader=True)]
    if launch.spec.foxglove and FOXGLOVE not in names:
        extra.append(node_subject(FOXGLOVE, ns, own, [], reader=True))
    for s in extra:
        if s.name in names:
            raise ConfigError(f"{launch.source}: security: node name {s.name!r} is reserved "
                              "for the launcher's own subjects; rename the node")
    return subjects + extra


def _placements(launch: ResolvedLaunch) -> dict[str, PlacementSpec]:
    """The processes that join through their own endpoints (a router), by name."""
    out = {n.name: n.zenoh for n in launch.spec.nodes if n.zenoh is not None}
    record = launch.spec.record
    if record is not None and record.zenoh is not None:
        out["recorder"] = record.zenoh
    return out


def graph_sessions(launch: ResolvedLaunch, hub: str, planned: Sequence[PlannedNode] | None,
                   *, zenoh_config: Path | None = None,
                   environ: Mapping[str, str] | None = None) -> GraphSessions:
    """The sessions of ``launch`` around a hub on loopback endpoint ``hub``
    (``tcp/127.0.0.1:PORT``); ``planned`` is needed when security is on."""
    z = launch.spec.zenoh
    if z.mode == "router":
        raise ConfigError(f"{launch.source}: zenoh.mode: router: the nodes of a graph are "
                          "peers or clients; run the router on its own and list it under "
                          "zenoh.connect")
    chosen = config_file(zenoh_config, environ, _launch_config(launch),
                         f"{launch.source}: zenoh.config")
    if chosen is not None:
        load_config_file(*chosen)
    file_kw: dict[str, Any] = ({"zenoh_config": chosen[0], "zenoh_config_source": chosen[1]}
                               if chosen else {})
    security = launch.spec.security
    if not security.enabled:
        hub_tc = TransportConfig(mode="peer", listen=(hub, *z.listen), connect=tuple(z.connect),
                                 **file_kw)
        args = ["--connect", hub, "--mode", z.mode]
        if z.mode == "peer":
            args += ["--listen", EPHEMERAL_ENDPOINT]
        if chosen is not None:
            args += ["--zenoh-config", str(chosen[0].resolve())]
        hub_tc.to_zenoh()  # a bad launch-file endpoint fails here, before anything starts
        placed: dict[str, list[str]] = {}
        for name, where in _placements(launch).items():
            mode, connect = where.mode or z.mode, tuple(where.connect or [hub])
            TransportConfig(mode=mode, connect=connect).to_zenoh()  # a bad endpoint fails here
            placed[name] = [*(a for e in connect for a in ("--connect", e)), "--mode", mode,
                            *(["--listen", EPHEMERAL_ENDPOINT] if mode == "peer" else []),
                            *(["--zenoh-config", str(chosen[0].resolve())] if chosen else [])]
        return GraphSessions(hub, hub_tc, args, node_args=placed)
    if planned is None:
        raise ValueError("a secured graph's sessions need the planned nodes")
    placements = _placements(launch)
    routed = bool(placements) and security.access_control
    if routed:  # the routers hold the rules (stack.launch.routers); every node behind one
        record = launch.spec.record
        direct = [n.name for n in launch.spec.nodes if n.name not in placements]
        if record is not None and record.enabled and "recorder" not in placements:
            direct.append("recorder")
        if direct:
            raise ConfigError(
                f"{launch.source}: security.access_control with nodes behind routers needs "
                f"every node behind one, and {', '.join(direct)} is not: the routers check "
                "the rules, so give it a zenoh: {connect: [ROUTER]} too, or set "
                "access_control: false")
    assert security.keys is not None  # SecuritySpec checks it
    keys_dir = Path(security.keys)
    if not keys_dir.is_absolute() and not keys_dir.exists():
        keys_dir = launch.source.parent / keys_dir
    keys = load_keys(keys_dir)
    subjects = graph_subjects(launch, planned)
    access = AccessPolicy(tuple(subjects)) if security.access_control and not routed else None
    sec = SessionSecurity(keys, tls=security.tls, usrpwd=security.usrpwd, access=access)
    for s in subjects:  # every subject has its certificate and password before anything starts
        if security.tls:
            keys.subject(s.name)
        if security.usrpwd:
            keys.password(s.name)
    hub_ep = sec.endpoint(hub)
    hub_conf = sec.apply(TransportConfig(
        mode="peer", listen=(hub_ep, *(sec.endpoint(e) for e in z.listen)),
        connect=tuple(sec.endpoint(e) for e in z.connect), **file_kw).to_zenoh(), LAUNCHER)
    private = Path(tempfile.mkdtemp(prefix="antfield-sessions-"))
    files: dict[str, Path] = {}
    try:
        for s in subjects:
            if s.name in (LAUNCHER, TOOLS):
                continue
            own = placements.get(s.name)
            mode = (own.mode if own is not None else None) or z.mode
            peer = mode != "client"
            connect = tuple(sec.endpoint(e) for e in own.connect) if own else ()
            tc = TransportConfig(
                mode=mode, connect=connect or (hub_ep,),
                listen=(secure_endpoint(EPHEMERAL_ENDPOINT) if security.tls
                        else EPHEMERAL_ENDPOINT,) if peer else (), **file_kw)
            conf = sec.apply(tc.to_zenoh(), s.name, accepts=peer)
            files[s.name] = write_config(conf, private / f"{s.name}.json5")
    except BaseException:
        shutil.rmtree(private, ignore_errors=True)
        raise
    with contextlib.suppress(OSError):
        os.chmod(private, 0o700)
    return GraphSessions(hub_ep, hub_conf, [], files, private, access)
