"""Fuzz every wire decoder and the scenario loader with hypothesis (issue 6).

Targets: `swarm.messages.decode` for each message class, `sim_world.scenario.scenario_from_dict`
on mutated scenario mappings, and the YAML path of `load_scenario` on random and mangled YAML
text (most inputs through the same parse + validate steps in memory, a share through real
files). The only exceptions allowed out are `DecodeError` and `ScenarioError`; anything else
is a failure, printed with the input that caused it (every failure is collected: the run
never stops at the first one).

Inputs per target: random bytes; msgpack of random value trees; valid messages deep-mutated
(a field replaced, deleted or added anywhere in the tree, with edge values: NaN, ±inf,
int64/uint64 bounds, wrong types); valid payloads truncated or bit-flipped.

    .venv/bin/python benchmarks/fuzz_decoders.py [--examples 3000] [--seed 0] [--only NAME]

`--examples` is the number of hypothesis examples per target; each decoder example also
yields BYTE_VARIANTS derived inputs (truncated, overwritten, inserted bytes) and each YAML
example TEXT_VARIANTS derived texts, so the default is about 8 x 3000 x 17 + 3000 + 3000 x 5
+ 300 = 426000 inputs. `make test` runs a short version (tests/unit/test_fuzz_short.py).
Exit status 1 when any input failed.
"""

from __future__ import annotations

import argparse
import copy
import math
import random
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import yaml
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sim_world.scenario import (  # noqa: E402
    ScenarioError,
    _parse_yaml,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from swarm.formation import library_shape  # noqa: E402
from swarm.messages import (  # noqa: E402
    MESSAGE_TYPES,
    ClockMsg,
    CmdMsg,
    DecodeError,
    EventMsg,
    FormationMsg,
    MissionMsg,
    PoseMsg,
    SensorsMsg,
    TruthMsg,
    decode,
    encode,
)

# -- valid seeds to mutate --------------------------------------------------------------------


def valid_messages() -> dict[type, bytes]:
    """One valid payload per message class."""
    mission = load_scenario("open-field").mission
    m = library_shape("triangle", [1, 2, 3, 4, 5], 1.3)
    msgs = [
        PoseMsg(2, 7, 0.7, 1.0, -2.0, 0.5, 0.3, -0.1, "follower", 1, 1, 0.02),
        CmdMsg(2, 7, 7, 1.5, -0.5),
        SensorsMsg(2, 7, 0.7, 3, -4, np.linspace(0.1, 8.0, 16, dtype=np.float32), 21, -28),
        FormationMsg(
            epoch=2,
            leader=1,
            sigma=1,
            rho=0.9,
            d_max=math.inf,
            scale=0.87,
            matrix=m,
            shape="triangle",
            nominal=m,
            nominal_shape="triangle",
            spacing=1.3,
            waypoint=(3.0, 0.5),
            goal=(20.0, 0.0),
            route=((5.0, 0.0),),
            route_index=0,
            reason="passage 4.2 m < formation 4.7 m",
            t=12.5,
            stopped=False,
        ),
        ClockMsg(7, 0.7, 0.1, "lockstep"),
        TruthMsg(7, 0.7, (1, 2), np.arange(6, dtype=float).reshape(2, 3), (True, False), 0, 1),
        EventMsg(0.7, "robot/1", "mode", "sigma 1"),
        MissionMsg(mission),
    ]
    out = {type(x): encode(x) for x in msgs}
    assert set(out) == set(MESSAGE_TYPES), "a message class has no fuzz seed"
    return out


def valid_scenario() -> dict[str, Any]:
    """A valid scenario mapping with every optional section present."""
    d = scenario_to_dict(load_scenario("corridor"))
    d["route"] = [[3.0, 0.0]]
    d["obstacles"] += [
        {"type": "rect", "center": [30.0, 10.0], "size": [2.0, 1.0], "angle": 0.3},
        {"type": "wall", "from": [30.0, -10.0], "to": [34.0, -10.0], "thickness": 0.2},
    ]
    d["faults"] = [{"at": 10.0, "robot": 2, "action": "stop"}]
    return d


# -- strategies --------------------------------------------------------------------------------

EDGE_INTS = [0, 1, -1, 2, 5, 65535, 65536, 2**31 - 1, 2**31, 2**63 - 1, -(2**63), 2**64 - 1]
EDGE_FLOATS = [0.0, -0.0, 1e-300, -1e-300, 1e308, -1e308, math.nan, math.inf, -math.inf, 0.1]
KEY_NAMES = [
    "v", "type", "nrid", "seq", "t", "tick", "x", "y", "theta", "vel", "omega", "role",
    "leader", "epoch", "matrix", "nominal", "ranges", "poses", "alive", "mission", "goal",
    "route", "robot", "lidar", "starts", "formation", "obstacles", "faults", "robots",
    "duration", "dt", "shape", "spacing", "pose", "center", "size", "radius", "points",
]  # fmt: skip

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.sampled_from(EDGE_INTS),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.sampled_from(EDGE_FLOATS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from([*KEY_NAMES, "lockstep", "leader", "follower", "triangle", "kill", ""]),
    st.binary(max_size=48),
)
trees = st.recursive(
    scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=6),
        st.dictionaries(
            st.one_of(st.sampled_from(KEY_NAMES), st.text(max_size=6)), kids, max_size=6
        ),
    ),
    max_leaves=24,
)


def _mutate(tree: Any, draw: Callable[[Any], Any], depth: int = 0) -> Any:
    """A copy of `tree` with one node replaced, deleted or added, anywhere."""
    containers = isinstance(tree, (dict, list)) and len(tree) > 0
    if not containers or depth > 6 or draw(st.integers(0, 4)) == 0:
        return draw(trees)
    if isinstance(tree, dict):
        key = draw(st.sampled_from(sorted(tree, key=repr)))
        op = draw(st.integers(0, 5))
        out = dict(tree)
        if op == 0:
            del out[key]
        elif op == 1:
            out[draw(st.sampled_from(KEY_NAMES))] = draw(trees)
        else:
            out[key] = _mutate(tree[key], draw, depth + 1)
        return out
    i = draw(st.integers(0, len(tree) - 1))
    op = draw(st.integers(0, 5))
    out = list(tree)
    if op == 0:
        del out[i]
    elif op == 1:
        out.insert(i, draw(trees))
    elif op == 2:
        out = out * draw(st.integers(2, 40))  # long lists (many columns, beams, robots)
    else:
        out[i] = _mutate(tree[i], draw, depth + 1)
    return out


def _pack(value: Any) -> bytes:
    return msgpack.packb(value, use_bin_type=True, strict_types=False)


@st.composite
def payloads(draw: Callable[[Any], Any], seed_payload: bytes) -> bytes:
    """Bytes for a decoder: random, msgpack trees, mutated / truncated / flipped valid ones."""
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(st.binary(max_size=256))
    if kind == 1:
        try:
            return _pack(draw(trees))
        except (OverflowError, ValueError, TypeError):
            return b"\xc1"
    if kind == 2:
        return seed_payload[: draw(st.integers(0, max(0, len(seed_payload) - 1)))]
    if kind == 3:
        data = bytearray(seed_payload)
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        return bytes(data)
    base = msgpack.unpackb(seed_payload, raw=False)
    mutated = base
    for _ in range(draw(st.integers(1, 3))):
        mutated = _mutate(mutated, draw)
    try:
        return _pack(mutated)
    except (OverflowError, ValueError, TypeError):
        return seed_payload


YAML_SNIPPETS = [
    ":", "- ", "{", "}", "[", "]", "&a", "*a", "!!python/object:os.system", "!!binary", "\t",
    "'", '"', "? ", "|", ">", "%YAML 1.1\n", "---\n", "...\n", "<<: *a\n", "1e400", ".nan",
    ".inf", "0x1F", "0o7", "~", "null", "yes", "2001-12-14", "é", "\x00", "\\u0000",
    "!!int ", "!!float ", "!!bool ", "!!timestamp ", "!!str ", "!!set ", "!!omap ", "0b", "1:x",
    '"\\U001e4002"', "[" * 1200, "{a: " * 1200,
]  # fmt: skip


@st.composite
def scenario_maps(draw: Callable[[Any], Any], base: dict[str, Any]) -> Any:
    out: Any = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        out = _mutate(out, draw)
    return out


@st.composite
def yaml_texts(draw: Callable[[Any], Any], base: dict[str, Any]) -> str:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.text(max_size=200))
    if kind == 1:
        return "".join(draw(st.lists(st.sampled_from([*YAML_SNIPPETS, "a", "1", "\n"]))))
    try:
        text = yaml.safe_dump(draw(scenario_maps(base)), default_flow_style=kind == 2)
    except yaml.YAMLError:
        text = yaml.safe_dump(base)
    lines = text.splitlines()
    for _ in range(draw(st.integers(0, 3))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.integers(0, 3))
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, draw(st.sampled_from(YAML_SNIPPETS)) + lines[i])
        elif op == 2:
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        else:
            lines[i] = "  " + lines[i]
    return "\n".join(lines)


# -- cheap derived inputs ---------------------------------------------------------------------

BYTE_VARIANTS = 16  # derived byte inputs per hypothesis example (decoding costs microseconds)
TEXT_VARIANTS = 4  # derived YAML texts per example


def byte_variants(data: bytes, n: int = BYTE_VARIANTS) -> list[bytes]:
    """`n` inputs derived from `data`: truncated, bytes overwritten, bytes inserted."""
    rnd = random.Random(data)
    out = []
    for _ in range(n):
        if not data:
            out.append(bytes([rnd.randrange(256)]))
            continue
        k = rnd.randrange(3)
        if k == 0:
            out.append(data[: rnd.randrange(len(data))])
        elif k == 1:
            b = bytearray(data)
            for _ in range(rnd.randint(1, 3)):
                b[rnd.randrange(len(b))] = rnd.randrange(256)
            out.append(bytes(b))
        else:
            i = rnd.randrange(len(data) + 1)
            out.append(
                data[:i] + bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 4))) + data[i:]
            )
    return out


def text_variants(text: str, n: int = TEXT_VARIANTS) -> list[str]:
    """`n` texts derived from `text`: truncated, or a character swapped in."""
    rnd = random.Random(text)
    out = []
    for _ in range(n):
        if not text or rnd.random() < 0.5:
            out.append(text[: rnd.randrange(len(text) + 1)])
        else:
            i = rnd.randrange(len(text))
            out.append(text[:i] + rnd.choice(YAML_SNIPPETS) + text[i + 1 :])
    return out


# -- targets -----------------------------------------------------------------------------------


@dataclass
class Stats:
    """What a fuzz run saw, per target."""

    inputs: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    def total(self) -> int:
        return sum(self.inputs.values())


Allowed = (DecodeError, ScenarioError)


def _call(stats: Stats, name: str, fn: Callable[[], object], shown: object) -> None:
    stats.inputs[name] = stats.inputs.get(name, 0) + 1
    try:
        fn()
    except Allowed as e:
        stats.rejected[name] = stats.rejected.get(name, 0) + 1
        if "\n" in str(e):
            stats.failures.append(f"{name}: multi-line message {str(e)!r} for {shown!r:.300}")
    except Exception as e:  # the point of the fuzzer: anything else is a bug
        stats.failures.append(f"{name}: {type(e).__name__}: {e} for input {shown!r:.300}")


def targets(stats: Stats, tmp: Path) -> dict[str, Callable[[int, int], None]]:
    """name -> run(examples, seed): each runs one hypothesis loop over its input strategy."""
    seeds = valid_messages()
    base = valid_scenario()
    out: dict[str, Callable[[int, int], None]] = {}

    def conf(n: int, s: int):
        def wrap(f):
            return seed(s)(
                settings(
                    max_examples=n,
                    database=None,
                    deadline=None,
                    derandomize=False,
                    phases=[Phase.generate],
                    suppress_health_check=list(HealthCheck),
                )(f)
            )

        return wrap

    for cls, payload in seeds.items():
        name = f"decode({cls.__name__})"

        def run(n: int, s: int, cls: type = cls, payload: bytes = payload, name: str = name):
            @conf(n, s)
            @given(payloads(payload))
            def loop(data: bytes) -> None:
                for d in (data, *byte_variants(data)):
                    _call(stats, name, lambda d=d: decode(cls, d), d)

            loop()

        out[name] = run

    def run_dict(n: int, s: int) -> None:
        @conf(n, s)
        @given(scenario_maps(base))
        def loop(data: Any) -> None:
            _call(stats, "scenario_from_dict", lambda: scenario_from_dict(data), data)

        loop()

    def run_yaml(n: int, s: int) -> None:
        @conf(n, s)
        @given(yaml_texts(base))
        def loop(text: str) -> None:
            for t in (text, *text_variants(text)):

                def parse(t: str = t) -> None:
                    scenario_from_dict(_parse_yaml(t, "fuzz.yaml"), file_name="fuzz.yaml")

                _call(stats, "yaml text", parse, t)

        loop()

    def run_files(n: int, s: int) -> None:
        path = tmp / "fuzz.yaml"
        rnd = random.Random(s)

        @conf(n, s)
        @given(yaml_texts(base))
        def loop(text: str) -> None:
            raw = text.encode("utf-8", "surrogatepass")
            if rnd.random() < 0.1:
                raw = raw[: rnd.randrange(len(raw) + 1)] + bytes([rnd.randrange(128, 256)])
            path.write_bytes(raw)
            _call(stats, "load_scenario(file)", lambda: load_scenario(str(path)), text)

        loop()

    out["scenario_from_dict"] = run_dict
    out["yaml text"] = run_yaml
    out["load_scenario(file)"] = run_files
    return out


FILE_SHARE = 0.1  # load_scenario through real files: a tenth of the YAML budget (file I/O)


def run(examples_per_target: int, seed_value: int = 0, only: Sequence[str] | None = None) -> Stats:
    """Fuzz every target (or those whose name contains one of `only`): counts and failures."""
    stats = Stats()
    with tempfile.TemporaryDirectory(prefix="swarm-fuzz-") as d:
        for i, (name, fn) in enumerate(targets(stats, Path(d)).items()):
            if only is not None and not any(o in name for o in only):
                continue
            n = examples_per_target
            if name == "load_scenario(file)":
                n = max(1, int(n * FILE_SHARE))
            fn(n, seed_value + i)
    return stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=3000, help="hypothesis examples per target")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--only", action="append", default=None, help="targets whose name contains this"
    )
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    stats = run(args.examples, args.seed, args.only)
    wall = time.perf_counter() - t0
    width = max(len(n) for n in stats.inputs)
    print(f"{'target':<{width}}  {'inputs':>8}  {'rejected':>8}")
    for name, n in stats.inputs.items():
        print(f"{name:<{width}}  {n:>8}  {stats.rejected.get(name, 0):>8}")
    print(f"{'total':<{width}}  {stats.total():>8}  in {wall:.0f} s")
    print(f"failures: {len(stats.failures)}")
    kinds = Counter(": ".join(f.split(": ", 2)[:2]) for f in stats.failures)  # target: type
    for kind, n in kinds.most_common():
        example = next(f for f in stats.failures if f.startswith(kind))
        print(f"  {n:>6} x {kind}\n         e.g. {example[len(kind) :][:240]}")
    return 1 if stats.failures else 0


if __name__ == "__main__":
    sys.exit(main())
