"""What ``antfield bench fuzz`` fuzzes: every file reader and every message decoder.

A :class:`Target` is one reader with the hypothesis strategy of its inputs (bytes), the
call that reads one input, the errors it may raise (the project's typed ones) and one
valid input, whose reading is the target's baseline. Inputs are of three kinds, drawn
in turn:

- arbitrary bytes;
- byte-level mutations of a valid file or payload (flips, inserted and deleted spans,
  duplicated spans, truncation, numbers swapped for extreme ones, 64-bit length fields
  overwritten: what a corrupt or hostile file looks like);
- structural mutations of a valid document (YAML and JSON): a node of the parsed tree
  replaced by an arbitrary value, a key deleted or added, a value nested deeply, a list
  repeated, then written out again: inputs that pass the syntax and test the checks.

File readers read a real file (written to a scratch folder for each case), so the
readers' own opening and decoding are exercised as ``antfield`` runs them.
"""

from __future__ import annotations

import copy
import io
import json
import math
import random
import re
import shutil
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from hypothesis import strategies as st

from stack.errors import AntfieldError

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"

# --- values a careless or hostile writer puts in a file ----------------------------------

EXTREME_NUMBERS = (b"0", b"-1", b"-0", b"1", b"2", b"65535", b"65536", b"4096", b"2147483648",
                   b"-2147483649", b"9223372036854775808", b"18446744073709551616",
                   b"99999999999999999999999999999", b"1e309", b"-1e309", b"1e-400", b"nan",
                   b".nan", b".inf", b"-.inf", b"0x7fffffff", b"1_000_000", b"3.5", b"",
                   b"100000000", b"1" * 5000)
EXTREME_U64 = (0, 1, 0xFF, 0x7FFFFFFF, 0xFFFFFFFF, 2**40, 2**62, 2**63 - 1, 2**64 - 1)
SPECIAL_TEXT = ("", "nan", "-1", "../../etc/passwd", "\x00", "~", "$(arg x)", "$(env HOME)",
                "$(dirname)", "x" * 3000, "[", "{", "*", "@", "é", "\U0001f916", "null",
                "true", "0x10", "1e5", "scenarios/nowhere.yaml")
STRUCTURE_BYTES = b" \n\t:-,[]{}#&*!|>'\"%@`?0123456789.eE+aZ_/\\\x00\xff\xc3"
_DIGITS = re.compile(rb"-?\d+(\.\d+)?")
MAX_DOCUMENT = 32 * 1024
"""Bytes a generated input is cut to: a reader's cost grows with its input, and a hang is
a cost that does not."""

# Inputs are made by plain functions of a ``random.Random`` that hypothesis seeds for each
# case (``st.randoms``): one hypothesis draw a case instead of dozens, so the fuzz spends
# its time in the readers, and a run is reproduced by its hypothesis seed.


def random_value(rng: random.Random, depth: int = 0) -> Any:
    """An arbitrary JSON/YAML value: what a structural mutation puts in place of a node."""
    k = rng.random()
    if depth < 3 and k < 0.12:
        return [random_value(rng, depth + 1) for _ in range(rng.randrange(5))]
    if depth < 3 and k < 0.24:
        return {random_text(rng): random_value(rng, depth + 1) for _ in range(rng.randrange(5))}
    leaf = rng.randrange(9)
    if leaf == 0:
        return None
    if leaf == 1:
        return rng.random() < 0.5
    if leaf == 2:
        return rng.randint(-10, 10)
    if leaf == 3:
        return rng.randint(-(2**70), 2**70)
    if leaf == 4:
        return rng.choice((0.0, -0.0, 1e308, -1e-308, math.nan, math.inf, -math.inf,
                           rng.uniform(-1e6, 1e6)))
    if leaf in (5, 6):
        return random_text(rng)
    return rng.choice(SPECIAL_TEXT)


def random_text(rng: random.Random, max_len: int = 12) -> str:
    alphabet = "abcxyz_-./ :#[]{}0123456789é\t"
    return "".join(rng.choice(alphabet) for _ in range(rng.randrange(max_len + 1)))


def random_bytes(rng: random.Random) -> bytes:
    """Arbitrary bytes, or text of the characters file formats give meaning to."""
    n = rng.randrange(2049)
    if rng.random() < 0.5:
        return rng.randbytes(n)
    return bytes(rng.choices(STRUCTURE_BYTES, k=n))


def byte_mutant(rng: random.Random, seeds: tuple[bytes, ...]) -> bytes:
    """One of ``seeds`` with 1-8 byte-level mutations: flips, inserted and deleted spans,
    duplicated spans, truncation, numbers swapped for extreme ones, 64-bit fields set."""
    data = bytearray(rng.choice(seeds))
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(8)
        n = len(data)
        at = rng.randint(0, n)
        if op == 0 and n:
            data[min(at, n - 1)] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            data[min(at, n - 1)] = rng.choice(STRUCTURE_BYTES)
        elif op == 2:
            data[at:at] = (rng.randbytes(rng.randrange(65)) if rng.random() < 0.5
                           else rng.choice(EXTREME_NUMBERS))
        elif op == 3:
            del data[at:at + rng.randint(1, 64)]
        elif op == 4 and n:
            span = bytes(data[at:at + rng.randint(1, 256)])
            data[at:at] = span * rng.randint(1, 64)
        elif op == 5:
            del data[at:]
        elif op == 6:
            found = list(_DIGITS.finditer(bytes(data)))
            if found:
                m = rng.choice(found)
                data[m.start():m.end()] = rng.choice(EXTREME_NUMBERS)
        elif op == 7 and n >= 8:
            pos = min(at, n - 8)
            data[pos:pos + 8] = rng.choice(EXTREME_U64).to_bytes(8, "little")
    return bytes(data[:MAX_DOCUMENT * 4])


def _paths(tree: Any, limit: int = 200, depth: int = 12) -> list[tuple[Any, ...]]:
    """Paths to the nodes of ``tree``, breadth first: at most ``limit`` nodes, none
    deeper than ``depth`` (a mutant nested 70 deep is mutated near its top)."""
    out: list[tuple[Any, ...]] = []
    todo: deque[tuple[Any, tuple[Any, ...]]] = deque([(tree, ())])
    while todo and len(out) < limit:
        node, here = todo.popleft()
        out.append(here)
        if len(here) >= depth:
            continue
        if isinstance(node, dict):
            todo.extend((v, (*here, k)) for k, v in node.items())
        elif isinstance(node, list):
            todo.extend((v, (*here, i)) for i, v in enumerate(node[:limit]))
    return out


def _get(tree: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        tree = tree[p]
    return tree


def _nested(value: Any, depth: int, as_dict: bool) -> Any:
    for _ in range(depth):
        value = {"a": value} if as_dict else [value]
    return value


def tree_mutant(rng: random.Random, seeds: tuple[Any, ...]) -> Any:
    """A deep copy of one parsed document of ``seeds`` with 1-4 structural mutations: a
    node replaced by an arbitrary value, a key deleted or added, a value nested deeply, a
    list repeated (which a YAML writer turns into aliases)."""
    tree = copy.deepcopy(rng.choice(seeds))
    for _ in range(rng.randint(1, 4)):
        path = rng.choice(_paths(tree))
        op = rng.choice(("replace", "replace", "delete", "add", "nest", "repeat"))
        node = _get(tree, path)
        if op == "delete" and path:
            del _get(tree, path[:-1])[path[-1]]
            continue
        if op == "add" and isinstance(node, dict):
            key = rng.choice([random_text(rng), *map(str, node)])
            node[key] = random_value(rng)
            continue
        if op == "nest":
            new: Any = _nested(node, rng.choice((2, 10, 40, 70)), rng.random() < 0.5)
        elif op == "repeat":
            new = [node] * rng.choice((2, 30, 300))
        else:
            new = random_value(rng)
        if path:
            _get(tree, path[:-1])[path[-1]] = new
        else:
            tree = new
    return tree


_DUMPER: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml's, when built with it


def yaml_text(tree: Any) -> bytes:
    try:
        text = yaml.dump(tree, Dumper=_DUMPER, sort_keys=False, allow_unicode=True,
                         default_flow_style=None).encode("utf-8", "surrogatepass")
    except (yaml.YAMLError, RecursionError, ValueError, TypeError):
        return b"- ?\n"  # not representable (too deep for the emitter): a broken file instead
    return text[:MAX_DOCUMENT]


def json_text(tree: Any) -> bytes:
    try:
        text = json.dumps(tree).encode("utf-8", "surrogatepass")
    except (RecursionError, ValueError, TypeError):
        return b"[" * 10_000
    return text[:MAX_DOCUMENT]


def deep_mutant(rng: random.Random, seeds: tuple[bytes, ...]) -> bytes:
    """A valid document with a deeply nested value appended, or only that value."""
    n = rng.choice((10, 63, 64, 65, 200, 1000, 5000))
    opener, closer = rng.choice(((b"[", b"]"), (b"{a: ", b"}"), (b'{"a":', b"}")))
    deep = opener * n + b"1" + closer * n * rng.randrange(2)
    seed = rng.choice(seeds)
    return rng.choice((seed + b"\nx: " + deep, deep, seed[:len(seed) // 2] + deep))


BATCH = 10
"""Inputs made from one hypothesis example (its engine costs about a millisecond an
example, more than most readers take for an input)."""


def inputs(seeds: tuple[bytes, ...], trees: tuple[Any, ...] = (),
           dump: Callable[[Any], bytes] = yaml_text) -> st.SearchStrategy[list[bytes]]:
    """:data:`BATCH` inputs a hypothesis example: arbitrary bytes, byte mutants of
    ``seeds``, and (given ``trees``) deeply nested documents and structural mutants of the
    parsed ``trees`` written out with ``dump``, in equal shares (without trees: bytes a
    third, byte mutants two thirds)."""
    makers: list[Callable[[random.Random], bytes]] = [
        random_bytes, lambda r: byte_mutant(r, seeds), lambda r: byte_mutant(r, seeds)]
    if trees:
        makers = [random_bytes, lambda r: byte_mutant(r, seeds), lambda r: deep_mutant(r, seeds),
                  lambda r: dump(tree_mutant(r, trees)), lambda r: dump(tree_mutant(r, trees))]
    return st.randoms(use_true_random=True).map(
        lambda rng: [rng.choice(makers)(rng) for _ in range(BATCH)])


# --- targets -----------------------------------------------------------------------------


@dataclass
class Target:
    """One reader: ``read(data)`` reads one input; ``allowed`` is what it may raise."""

    name: str
    what: str
    strategy: st.SearchStrategy[list[bytes]]
    read: Callable[[bytes], object]
    valid: bytes
    allowed: tuple[type[BaseException], ...] = (AntfieldError,)
    batch: int = BATCH
    """Inputs in each example the strategy draws."""


class Scratch:
    """The folder the file readers' cases are written to: a copy of ``scenarios/`` (so a
    scenario or launch file's relative paths name real maps) and one case file per target."""

    def __init__(self, folder: Path) -> None:
        self.root = folder
        shutil.copytree(SCENARIOS, folder / "scenarios", dirs_exist_ok=True)
        self.scenarios = folder / "scenarios"

    def writer(self, relative: str) -> Callable[[bytes], Path]:
        path = self.scenarios / relative

        def write(data: bytes) -> Path:
            path.write_bytes(data)
            return path

        return write


def _read_seed(relative: str) -> bytes:
    return (SCENARIOS / relative).read_bytes()


FILE_TARGETS = ("movingai-map", "movingai-scen", "ros-map-yaml", "ros-map-image",
                "scenario-yaml", "launch-yaml", "mcap-info", "mcap-replay")


def target_names() -> list[str]:
    """Every target's name, in the order of the report (the files', then the topics')."""
    from stack.messages.topics import TOPICS

    return [*FILE_TARGETS, *(f"msg:{name}" for name in TOPICS)]


def file_targets(scratch: Scratch) -> list[Target]:
    """MovingAI map and scen, ROS map.yaml and image, scenario YAML, launch YAML, MCAP."""
    from stack.launch.graph import plan_graph
    from stack.launch.registry import NODE_TYPES
    from stack.launch.spec import load_launch
    from stack.maps import movingai, ros
    from stack.maps.loader import load_map
    from stack.maps.scenario import load_scenario

    out: list[Target] = []

    arena = _read_seed("maps/movingai/arena.map")
    maze = _read_seed("maps/movingai/maze.map")
    write_map = scratch.writer("maps/movingai/case.map")
    out.append(Target("movingai-map", "MovingAI .map (load_map)",
                      inputs((arena, maze, b"type octile\nheight 2\nwidth 2\nmap\n.@\nG.\n")),
                      lambda d: load_map(write_map(d)), arena))

    scen = _read_seed("maps/movingai/arena.map.scen")
    write_scen = scratch.writer("maps/movingai/case.map.scen")

    def read_scen(d: bytes) -> object:
        problems = movingai.load_scen(write_scen(d))
        grid = movingai.load_movingai_map(scratch.scenarios / "maps/movingai/arena.map")
        movingai.check_problems(grid, problems, "case.map.scen")
        return problems

    out.append(Target("movingai-scen", "MovingAI .scen (load_scen, check_problems)",
                      inputs((scen,)), read_scen, scen))

    # map.yaml cases name a 6x4 image: the fuzz is of the YAML (the image has its own)
    ros_yaml = _read_seed("maps/warehouse/map.yaml").replace(b"image: map.pgm",
                                                               b"image: small.pgm")
    (scratch.scenarios / "maps/warehouse/small.pgm").write_bytes(
        b"P5\n6 4\n255\n" + bytes([254, 0, 254, 254, 205, 254] * 4))
    write_ros = scratch.writer("maps/warehouse/case.yaml")
    out.append(Target("ros-map-yaml", "ROS map.yaml with its image (load_map)",
                      inputs((ros_yaml,), (yaml.safe_load(ros_yaml),)),
                      lambda d: load_map(write_ros(d)), ros_yaml))

    pgm = _read_seed("maps/warehouse/map.pgm")
    png = _png_of(pgm)
    image_yaml = scratch.scenarios / "maps/warehouse/image_case.yaml"
    write_image = scratch.writer("maps/warehouse/image_case.img")
    image_yaml.write_text(ros_yaml.decode().replace("image: small.pgm", "image: image_case.img"))

    def read_image(d: bytes) -> object:
        write_image(d)
        return ros.load_ros_map(image_yaml)

    small_pgm = b"P5\n3 2\n255\n" + bytes([0, 254, 205, 254, 0, 254])
    out.append(Target("ros-map-image", "ROS map image, .pgm or .png (load_ros_map)",
                      inputs((pgm, png, small_pgm, b"P2\n2 2\n255\n0 254\n254 0\n")),
                      read_image, pgm))

    scenario_seeds = tuple(_read_seed(r) for r in (
        "dynamic.yaml", "static_3.yaml", "u_trap.yaml", "maps/map1.yaml", "maps/rooms.yaml",
        "maps/maze.yaml", "maps/warehouse.yaml"))
    write_scenario = scratch.writer("case_scenario.yaml")

    def read_scenario(d: bytes) -> object:
        return load_scenario(write_scenario(d))

    out.append(Target("scenario-yaml", "scenario YAML (load_scenario)",
                      inputs(scenario_seeds, tuple(yaml.safe_load(s) for s in scenario_seeds)),
                      read_scenario, _read_seed("dynamic.yaml")))

    # the shipped launch files, on a 4x4 scenario: the graph check reads each node's
    # scenario, and the fuzz is of the launch file, not of map1's generation
    tiny = scratch.scenarios / "tiny.yaml"
    tiny.write_text("name: tiny\nmap:\n  cells: {rows_text: ['....', '.##.', '....', '....']}\n"
                    "start: [0, 3]\ngoal: [3, 0]\n")
    # (scenarios, not the parameter files under scenarios/params/ some launch args name)
    launch_seeds = tuple(re.sub(rb"scenarios/(?!params/)[A-Za-z0-9_/]+\.yaml", str(tiny).encode(),
                                p.read_bytes())
                         for p in sorted((SCENARIOS / "launch").glob("*.yaml")))
    write_launch = scratch.writer("launch/case_launch.yaml")
    demo = next(s for s in launch_seeds if s.startswith(b"# The main demo"))

    def read_launch(d: bytes) -> object:
        return plan_graph(load_launch(write_launch(d)))

    # every node type's parameter model, imported now, untimed: otherwise the first case
    # naming a type demo.yaml does not use imports its node's module inside the timed
    # case (the MAVLink rover's brings in pymavlink)
    for node_type in NODE_TYPES.values():
        node_type.params_model()

    out.append(Target("launch-yaml", "launch YAML (load_launch, the graph check)",
                      inputs(launch_seeds, tuple(yaml.safe_load(s) for s in launch_seeds)),
                      read_launch, demo))

    mcaps = _mcap_seeds(scratch.root)
    write_mcap = scratch.writer("case.mcap")

    def read_info(d: bytes) -> object:
        from stack.recording.info import inspect

        info = inspect(write_mcap(d))
        info.require_complete()
        return info

    def read_replay(d: bytes) -> object:
        from stack.recording.reader import read_stats
        from stack.recording.replay import ReplayOptions, plan_replay

        path = write_mcap(d)
        read_stats(path)
        _window, items = plan_replay([path], ReplayOptions(rate=0.0))
        return sum(1 for _ in items)

    out.append(Target("mcap-info", "MCAP for antfield info (inspect, require_complete)",
                      inputs(mcaps), read_info, mcaps[0]))
    out.append(Target("mcap-replay", "MCAP for antfield replay/cat (read_stats, plan_replay)",
                      inputs(mcaps), read_replay, mcaps[0]))
    return out


def _png_of(pgm: bytes) -> bytes:
    from PIL import Image

    with Image.open(io.BytesIO(pgm)) as img:
        buf = io.BytesIO()
        img.save(buf, format="PNG")
    return buf.getvalue()


def _mcap_seeds(folder: Path) -> tuple[bytes, ...]:
    """Small recordings as the recorder writes them: zstd, lz4 and uncompressed chunks,
    several topics, a latched one, metadata and an attachment."""
    from stack.messages import antfield as af
    from stack.messages.topics import encode, json_schema_bytes
    from stack.recording.writer import McapRecorder

    out = []
    for compression, chunk in (("zstd", 1024), ("lz4", 512), ("none", 1 << 20)):
        path = folder / f"seed-{compression}.mcap"
        path.unlink(missing_ok=True)
        with McapRecorder(path, compression=compression, chunk_size_bytes=chunk,
                          background_flush=False, reserve=False,
                          latched_topics=["antfield/fuzz/goal"]) as rec:
            types = {name: (f"antfield/fuzz/{name}", schema, json_schema_bytes(name), "json")
                     for name, schema in (("odom", "antfield.Odometry"), ("goal", "antfield.Goal"))}
            rec.add_metadata("fuzz", {"seed": compression})
            rec.add_attachment("notes.txt", "text/plain", b"a fuzz seed")
            t0 = 1_700_000_000_000_000_000
            for i in range(40):
                odom = af.Odometry(stamp_ns=t0 + i, pose=af.Pose2DMsg(x=i * 0.1, y=1.0))
                rec.write_message(*types["odom"], encode(odom), t0 + i * 1_000_000, t0 + i)
                if i % 10 == 0:
                    goal = af.Goal(stamp_ns=t0 + i, x=1.0, y=2.0, goal_id=i)
                    rec.write_message(*types["goal"], encode(goal), t0 + i * 1_000_000, t0 + i)
        out.append(path.read_bytes())
    return tuple(out)


def message_targets() -> list[Target]:
    """``decode(topic, payload)`` of every topic of the registry."""
    from stack.messages.topics import TOPICS, MessageError, decode

    out = []
    for name, topic in TOPICS.items():
        valid = example_payload(topic)
        tree = json.loads(valid)
        t = topic

        def read(d: bytes, t: Any = t) -> object:
            return decode(t, d)

        out.append(Target(f"msg:{name}", f"decode {topic.schema_name} ({name})",
                          inputs((valid,), (tree,), dump=json_text), read, valid,
                          allowed=(MessageError,)))
    return out


# --- a valid message of every topic, from its model's JSON schema ------------------------


def example_payload(topic: Any) -> bytes:
    """A valid payload of ``topic``: an instance of its model's JSON schema with every
    property present (validated; a schema this cannot satisfy raises ValueError)."""
    from stack.messages.topics import MessageError, decode, encode

    schema = topic.model.model_json_schema()
    for full in (True, False):
        data = _example(schema, schema.get("$defs", {}), full)
        try:
            return encode(decode(topic, json.dumps(data).encode()))
        except MessageError as err:
            why = err
    raise ValueError(f"no example of {topic.schema_name} from its schema: {why}")


def _example(s: dict[str, Any], defs: dict[str, Any], full: bool = True) -> Any:
    """An instance of schema ``s``: every property (``full``) or the required ones."""
    if "$ref" in s:
        return _example(defs[s["$ref"].rsplit("/", 1)[-1]], defs, full)
    if "const" in s:
        return s["const"]
    if "enum" in s:
        return s["enum"][0]
    if "anyOf" in s:
        return _example(s["anyOf"][0], defs, full)
    if "allOf" in s:
        return _example(s["allOf"][0], defs, full)
    kind = s.get("type")
    if kind == "object":
        props = s.get("properties", {})
        if not props and s.get("additionalProperties"):
            return {"k": 1}
        required = set(s.get("required", ()))
        return {k: _example(v, defs, full) for k, v in props.items() if full or k in required}
    if kind == "array":
        if "prefixItems" in s:
            return [_example(v, defs, full) for v in s["prefixItems"]]
        n = max(2, int(s.get("minItems", 0)))
        n = min(n, int(s.get("maxItems", n)))
        return [_example(s.get("items", {"type": "integer"}), defs, full) for _ in range(n)]
    if kind == "string":
        if s.get("contentEncoding") == "base64" or s.get("format") == "base64":
            return "AAE="
        return "a" * max(1, min(int(s.get("minLength", 1)), int(s.get("maxLength", 8))))
    if kind in ("number", "integer"):
        lo = s.get("minimum", s.get("exclusiveMinimum", 0))
        hi = s.get("maximum", s.get("exclusiveMaximum", lo + 2))
        v = (lo + hi) / 2 if kind == "number" else (int(lo) + int(hi)) // 2
        return v
    if kind == "boolean":
        return True
    if kind == "null":
        return None
    return 1
