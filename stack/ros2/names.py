"""rmw_zenoh's names: data key expressions, liveliness tokens, QoS strings (pure).

Everything here follows ros2/rmw_zenoh ``docs/design.md`` ("Topic and Service name
mapping to Zenoh key expressions", "Graph Cache") and the code it points to
(``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``: ``TopicInfo``, ``Entity``,
``mangle_name``, ``qos_to_keyexpr``; ``qos.cpp``: the defaults a QoS string omits):

- data: ``<domain_id>/<fully qualified name without the leading '/'>/<DDS type>/<hash>``,
  e.g. ``0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_64c1...``;
- node token: ``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<name>``;
- entity token: ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<MP|MS|SS|SC>/<enclave>/
  <namespace>/<name>/<topic>/<DDS type>/<hash>/<qos>``,

where a *mangled* name has every ``/`` replaced by ``%`` (the empty namespace ``/`` is
``%``), and ``<qos>`` is ``reliability:durability:history,depth:deadline_s,deadline_ns:
lifespan_s,lifespan_ns:liveliness,lease_s,lease_ns`` with each field left empty when it
equals rmw_zenoh's default (reliable, volatile, keep-last, depth 42, infinite durations,
automatic liveliness), the numbers being ``rmw_qos_*_policy_e`` values.

Nothing here imports Zenoh: these are strings, built and parsed.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from stack.errors import ConfigError

ADMIN_SPACE = "@ros2_lv"
"""The hermetic first chunk of every rmw_zenoh liveliness token (``*`` never matches it)."""
SLASH_REPLACEMENT = "%"
DEFAULT_DEPTH = 42
"""rmw_zenoh's default history depth (``RMW_ZENOH_DEFAULT_HISTORY_DEPTH``): a QoS string
omits a depth equal to it."""
MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID ROS 2 documents (``ROS_DOMAIN_ID`` 0-101 and 215-232 are safe
for DDS; rmw_zenoh itself takes any unsigned number)."""

_NAME_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Reliability(IntEnum):
    """``rmw_qos_reliability_policy_e``."""

    SYSTEM_DEFAULT = 0
    RELIABLE = 1
    BEST_EFFORT = 2


class Durability(IntEnum):
    """``rmw_qos_durability_policy_e``."""

    SYSTEM_DEFAULT = 0
    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class History(IntEnum):
    """``rmw_qos_history_policy_e``."""

    SYSTEM_DEFAULT = 0
    KEEP_LAST = 1
    KEEP_ALL = 2


class EntityKind(StrEnum):
    """The ``<entity_kind>`` chunk of a liveliness token."""

    NODE = "NN"
    PUBLISHER = "MP"
    SUBSCRIPTION = "MS"
    SERVICE = "SS"
    CLIENT = "SC"


@dataclass(frozen=True)
class QoS:
    """A ROS 2 QoS profile as rmw_zenoh keeps it (deadline, lifespan and lease infinite,
    liveliness automatic: the only ones rmw_zenoh supports)."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = 10

    def keyexpr(self) -> str:
        """rmw_zenoh's ``qos_to_keyexpr``: fields equal to its defaults left empty."""
        rel = "" if self.reliability == Reliability.RELIABLE else str(int(self.reliability))
        dur = "" if self.durability == Durability.VOLATILE else str(int(self.durability))
        hist = "" if self.history == History.KEEP_LAST else str(int(self.history))
        depth = "" if self.depth == DEFAULT_DEPTH else str(self.depth)
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"

    @classmethod
    def parse(cls, text: str) -> QoS:
        """The profile of a QoS string (rmw_zenoh's ``keyexpr_to_qos``); ConfigError if it
        is not one, or names a deadline, lifespan or liveliness this bridge never uses."""
        parts = text.split(":")
        if len(parts) != 6:
            raise ConfigError(f"QoS string {text!r}: expected 6 ':'-separated fields")
        hist_depth, deadline, lifespan, liveliness = (p.split(",") for p in parts[2:])
        if len(hist_depth) != 2 or deadline != ["", ""] or lifespan != ["", ""] or (
            liveliness != ["", "", ""]
        ):
            raise ConfigError(f"QoS string {text!r}: not of the form r:d:h,depth:,:,:,,")
        try:
            return cls(
                reliability=Reliability(int(parts[0])) if parts[0] else Reliability.RELIABLE,
                durability=Durability(int(parts[1])) if parts[1] else Durability.VOLATILE,
                history=History(int(hist_depth[0])) if hist_depth[0] else History.KEEP_LAST,
                depth=int(hist_depth[1]) if hist_depth[1] else DEFAULT_DEPTH,
            )
        except ValueError as err:
            raise ConfigError(f"QoS string {text!r}: {err}") from None


RELIABLE_10 = QoS()
"""rclcpp's default (``rclcpp::QoS(10)``): reliable, volatile, keep last 10."""
SENSOR_DATA = QoS(Reliability.BEST_EFFORT, Durability.VOLATILE, History.KEEP_LAST, 5)
"""``rmw_qos_profile_sensor_data``: best effort, keep last 5 (what rviz2 and Nav2 use for
scans by default; a reliable publisher reaches best-effort subscribers)."""
MAP_QOS = QoS(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, History.KEEP_LAST, 1)
"""map_server's QoS for ``/map``: reliable, transient local, keep last 1."""


def mangle(name: str) -> str:
    """``mangle_name``: every ``/`` becomes ``%``."""
    return name.replace("/", SLASH_REPLACEMENT)


def demangle(name: str) -> str:
    return name.replace(SLASH_REPLACEMENT, "/")


def check_domain_id(domain_id: int) -> int:
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ConfigError(f"domain_id {domain_id}: must be 0..{MAX_DOMAIN_ID} (ROS_DOMAIN_ID)")
    return domain_id


def fully_qualified(name: str, namespace: str = "/") -> str:
    """The fully qualified ROS 2 name of ``name`` (relative or absolute) in ``namespace``
    (design.ros2.org "Topic and Service names"); ConfigError for a name ROS 2 refuses."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    full = name if name.startswith("/") else f"{ns}/{name}"
    tokens = full[1:].split("/")
    if not full.startswith("/") or not all(_NAME_TOKEN.match(t) for t in tokens):
        raise ConfigError(
            f"ROS 2 name {name!r} in namespace {namespace!r}: each '/'-separated token must "
            "be letters, digits and '_', not starting with a digit"
        )
    return full


def dds_type_name(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``, the type as DDS (and rmw_zenoh) names
    it in CDR."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise ConfigError(f"ROS 2 type {msgtype!r}: expected package/msg/Name")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_name(dds_name: str) -> str:
    """The inverse of :func:`dds_type_name`."""
    m = re.fullmatch(r"([A-Za-z0-9_]+)::([a-z]+)::dds_::([A-Za-z0-9_]+)_", dds_name)
    if m is None:
        raise ConfigError(f"DDS type {dds_name!r}: expected pkg::msg::dds_::Name_")
    return f"{m[1]}/{m[2]}/{m[3]}"


def topic_keyexpr(domain_id: int, topic: str, msgtype: str, type_hash: str) -> str:
    """The data key expression of a topic (``TopicInfo``): ``topic`` is fully qualified."""
    return f"{check_domain_id(domain_id)}/{topic.strip('/')}/{dds_type_name(msgtype)}/{type_hash}"


@dataclass(frozen=True)
class NodeInfo:
    """Who a token belongs to: the domain, the Zenoh session, the node's id in it, name,
    namespace and SROS enclave (``/`` each when unset)."""

    domain_id: int
    zid: str
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"


def node_token(node: NodeInfo) -> str:
    """The node's ``NN`` liveliness token."""
    return "/".join((
        ADMIN_SPACE, str(check_domain_id(node.domain_id)), node.zid, str(node.node_id),
        str(node.node_id), EntityKind.NODE.value, mangle(node.enclave), mangle(node.namespace),
        mangle(node.name),
    ))


def entity_token(
    node: NodeInfo,
    entity_id: int,
    kind: EntityKind,
    topic: str,
    msgtype: str,
    type_hash: str,
    qos: QoS,
) -> str:
    """A publisher's, subscription's, service's or client's liveliness token; ``topic`` is
    fully qualified."""
    if kind == EntityKind.NODE:
        raise ConfigError("entity_token is for endpoints: use node_token for the node")
    return "/".join((
        ADMIN_SPACE, str(check_domain_id(node.domain_id)), node.zid, str(node.node_id),
        str(entity_id), kind.value, mangle(node.enclave), mangle(node.namespace),
        mangle(node.name), mangle(topic), mangle(dds_type_name(msgtype)), mangle(type_hash),
        qos.keyexpr(),
    ))


@dataclass(frozen=True)
class ParsedToken:
    """A liveliness token read back: what ``ros2 node list`` and ``ros2 topic info -v``
    show of an entity. ``topic``, ``msgtype``, ``type_hash`` and ``qos`` are None for a
    node."""

    domain_id: int
    zid: str
    node_id: int
    entity_id: int
    kind: EntityKind
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    msgtype: str | None = None
    type_hash: str | None = None
    qos: QoS | None = None


def parse_token(token: str) -> ParsedToken:
    """Parse a liveliness token as rmw_zenoh's ``Entity::make(keyexpr)`` does: 9 chunks for
    a node, 13 for an endpoint, none empty; ConfigError otherwise."""
    parts = token.split("/")
    if len(parts) not in (9, 13) or parts[0] != ADMIN_SPACE or not all(parts):
        raise ConfigError(f"liveliness token {token!r}: not an rmw_zenoh token")
    try:
        kind = EntityKind(parts[5])
        domain, node_id, entity_id = int(parts[1]), int(parts[3]), int(parts[4])
    except ValueError as err:
        raise ConfigError(f"liveliness token {token!r}: {err}") from None
    if (kind == EntityKind.NODE) != (len(parts) == 9):
        raise ConfigError(f"liveliness token {token!r}: {kind.value} with {len(parts)} chunks")
    base = ParsedToken(domain, parts[2], node_id, entity_id, kind, demangle(parts[6]),
                       demangle(parts[7]), demangle(parts[8]))
    if kind == EntityKind.NODE:
        return base
    return ParsedToken(
        **{**base.__dict__, "topic": demangle(parts[9]),
           "msgtype": ros_type_name(demangle(parts[10])), "type_hash": demangle(parts[11]),
           "qos": QoS.parse(parts[12])},
    )


def entity_gid(token: str) -> bytes:
    """The 16-byte GID of the entity a token names. rmw_zenoh derives its GIDs from the
    token too (XXH3-128 of the token's text), so one token always has one GID; this
    bridge uses BLAKE2b-128 of the same text (the standard library has no XXH3). A GID is
    opaque to its receivers: rmw_zenoh only compares it and shows it."""
    return hashlib.blake2b(token.encode(), digest_size=16).digest()
