"""Zenoh access-control rules generated from a graph: what each subject may send.

A subject is a session's certificate common name (``cert_common_names``; see
:mod:`stack.security.keys`): a node (its name), the launcher's hub (``launch``), the
graph's recorder and the read-only tools (``tools``). Every session of the graph holds
the same rules and checks what arrives from each remote session (ingress), so a forged
message is refused by every session it reaches, whichever it connected to. What a
session sends (egress) is allowed on the graph's keys to every subject of the graph:
data leaves only towards a subscription that was itself declared, and so checked on
arrival. ``default_permission`` is ``deny``: anything not listed, and any subject not
listed (a certificate of the CA made for another purpose), is refused.

What a node sends, by the keys :mod:`stack.transport` uses (``zenoh.ext`` lays its own
keys under a verbatim ``@adv`` chunk that ``**`` does not match, so they are listed):

- on each output key ``antfield/<ns>/<topic>``: ``put``, and ``reply`` (a publisher
  cache answers with the sample's own key); on ``<key>/@adv/pub/**``: the cache's
  ``declare_queryable`` and the publisher-detection ``liveliness_token``;
- on each input key: ``declare_subscriber``; on ``<key>/@adv/**`` the history
  ``query``, on ``<key>/@adv/pub/**`` the late-publisher ``declare_liveliness_subscriber``
  and ``liveliness_query``;
- its node token ``antfield/<ns>/@node/<name>`` (``liveliness_token``);
- nothing for recorder presence: a publisher is not a declaration the rules see.

A reader (the recorder, ``antfield topic echo``, ``record``, ``view``, the launcher's
monitor) may subscribe, query caches and watch liveliness anywhere under ``antfield``,
including the recorder presence key ``antfield/*/@recorder/*``; the tools subject may
send nothing else. The rule format is Zenoh 1.x's ``access_control`` section (rules,
subjects, policies, ``flows``, ``messages``), checked against eclipse-zenoh 1.10.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from stack.messages.topics import KEY_ROOT, NODE_CHUNK, key_for, node_key
from stack.transport.presence import RECORDER_CHUNK

LAUNCHER = "launch"
"""The launcher's hub session's subject."""
RECORDER = "recorder"
TOOLS = "tools"
"""The read-only subject of ``antfield topic echo``, ``record``, ``view``."""

ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
ADV = "@adv"
"""zenoh-ext's verbatim chunk under a key: publisher caches and detection tokens."""
GRAPH_KEYS = (f"{KEY_ROOT}/**", f"{KEY_ROOT}/**/{ADV}/**", f"{KEY_ROOT}/*/{NODE_CHUNK}/*",
              f"{KEY_ROOT}/*/{RECORDER_CHUNK}/*")
"""Every key a graph session uses: its topics, zenoh-ext's, node tokens, presence."""


@dataclass(frozen=True)
class Subject:
    """One session's identity and what it may send: output and input keys (full
    ``antfield/...`` keys), its node token, and whether it reads everything."""

    name: str
    outputs: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    token: str | None = None
    reader: bool = False


def topic_key(namespace: str, topic: str) -> str:
    """The key of a (remapped) topic name: a full ``antfield/...`` key stays as it is."""
    return topic if topic.startswith(KEY_ROOT + "/") else key_for(namespace, topic)


def node_subject(name: str, namespace: str, outputs: Iterable[str], inputs: Iterable[str],
                 *, reader: bool = False) -> Subject:
    """A node's subject from its topic names (after remaps) in ``namespace``."""
    return Subject(name=name,
                   outputs=tuple(sorted({topic_key(namespace, t) for t in outputs})),
                   inputs=tuple(sorted({topic_key(namespace, t) for t in inputs})),
                   token=node_key(namespace, name), reader=reader)


def _rule(rule_id: str, messages: Sequence[str], keys: Iterable[str],
          flow: str = "ingress") -> dict[str, Any] | None:
    exprs = sorted(set(keys))
    if not exprs:
        return None  # Zenoh refuses a rule without key expressions
    return {"id": rule_id, "messages": list(messages), "flows": [flow],
            "permission": "allow", "key_exprs": exprs}


def _subject_rules(s: Subject) -> list[dict[str, Any]]:
    outs, ins = s.outputs, s.inputs
    reads = [f"{KEY_ROOT}/**", f"{KEY_ROOT}/*/{RECORDER_CHUNK}/*"] if s.reader else []
    adv_reads = [f"{KEY_ROOT}/**/{ADV}/**"] if s.reader else []
    watch = ([f"{KEY_ROOT}/**/{ADV}/pub/**", f"{KEY_ROOT}/*/{NODE_CHUNK}/*"]
             if s.reader else [])
    rules = [
        _rule(f"{s.name}/put", ["put", "reply"], outs),
        _rule(f"{s.name}/advertise", ["declare_queryable", "liveliness_token"],
              [f"{k}/{ADV}/pub/**" for k in outs]),
        _rule(f"{s.name}/token", ["liveliness_token"], [s.token] if s.token else []),
        _rule(f"{s.name}/subscribe", ["declare_subscriber"], [*ins, *reads]),
        _rule(f"{s.name}/history", ["query"], [*(f"{k}/{ADV}/**" for k in ins), *adv_reads]),
        _rule(f"{s.name}/watch", ["declare_liveliness_subscriber", "liveliness_query"],
              [*(f"{k}/{ADV}/pub/**" for k in ins), *watch]),
    ]
    return [r for r in rules if r is not None]


@dataclass(frozen=True)
class AccessPolicy:
    """The graph's subjects and the ``access_control`` section they make."""

    subjects: tuple[Subject, ...]

    def names(self) -> list[str]:
        return [s.name for s in self.subjects]

    def allowed_puts(self, name: str) -> tuple[str, ...]:
        return next((s.outputs for s in self.subjects if s.name == name), ())

    def to_zenoh(self) -> dict[str, Any]:
        """Zenoh 1.x's ``access_control`` configuration section."""
        names = self.names()
        if len(set(names)) != len(names):
            raise ValueError(f"subject names must be unique: {names}")
        rules: list[dict[str, Any]] = []
        policies: list[dict[str, Any]] = []
        for s in self.subjects:
            mine = _subject_rules(s)
            rules += mine
            if mine:
                policies.append({"id": f"{s.name}/policy", "rules": [r["id"] for r in mine],
                                 "subjects": [s.name]})
        egress = _rule("graph/egress", ALL_MESSAGES, GRAPH_KEYS, flow="egress")
        assert egress is not None
        rules.append(egress)
        policies.append({"id": "graph/egress", "rules": ["graph/egress"], "subjects": names})
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": [{"id": s.name, "cert_common_names": [s.name]} for s in self.subjects],
            "policies": policies,
        }
