"""Bad invocations and bad scenario files: one exact line on stderr, exit code 2, no traceback.

Every case fails before a Zenoh session opens. Most run in-process (`launcher.cli.main` with
capsys: imports cost ~0.5 s per subprocess); `SUBPROCESS_CASES` run as real processes and
also check that no traceback reaches the user. Lists inside messages (commands, built-in
scenarios, valid keys, shapes...) come from the same constants the code uses.

Argparse's own errors (unknown command, missing or mistyped flag) are expected in the
project's one-line form ``<prog>: <argparse message>`` (``swarm robot: the following arguments
are required: --nrid``), which needs launcher/cli.py's parser to override
`ArgumentParser.error` (argparse's default prints a usage block and ``... error: ...``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from launcher.cli import build_parser, main
from sim_world.scenario import _TOP_KEYS, FAULT_ACTIONS, OBSTACLE_TYPES, SCENARIO_DIR
from swarm.formation import SHAPES

ROOT = Path(__file__).resolve().parents[2]
SUBPROCESS_TIMEOUT_S = 30.0


def _commands() -> str:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return ", ".join(repr(c) for c in sub.choices)


ARGPARSE_CASES = {
    "no command",
    "unknown command",
    "extra argument",
    "missing --nrid",
    "--nrid abc",
    "--mode bogus",
    "--lease-ms abc",
    "world without --scenario",
    "--seed x",
    "--speed abc",
}


YAML_LEAK_CASES = {"bad !!int tag", "bad !!bool tag", "YAML nested too deeply"}

BUILTINS = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))
NO_NET = ["--no-multicast"]  # never needed (nothing opens), but never multicast either

BASE = """\
name: t
dt: 0.1
duration: 100
formation: {shape: triangle, spacing: 1.3}
robots:
  - {nrid: 1, pose: [0.0, 0.0, 0.0]}
  - {nrid: 2, pose: [-1.0, 1.0, 0.0]}
  - {nrid: 3, pose: [-1.0, -1.0, 0.0]}
goal: [20.0, 0.0]
"""
MATRIX_CYCLE = BASE.replace(
    "{shape: triangle, spacing: 1.3}",
    "{matrix: [[1, 0, 0, 0], [2, 3, 1.0, 3.14], [3, 2, 1.0, 3.14]]}",
)

# file name -> contents (str, or bytes for non-text); written to tmp_path
FILES: dict[str, str | bytes] = {
    "syntax.yaml": "name: t\nduration: [100\n",
    "unknown_key.yaml": BASE + "colour: red\n",
    "obstacle_size.yaml": BASE + "obstacles:\n  - {type: rect, center: [8, 3], size: [4, -1]}\n",
    "obstacle_type.yaml": BASE + "obstacles:\n  - {type: blob, center: [0, 0]}\n",
    "bowtie.yaml": BASE
    + "obstacles:\n  - {type: polygon, points: [[0, 10], [2, 12], [2, 10], [0, 12]]}\n",
    "inside.yaml": BASE + "obstacles:\n  - {type: circle, center: [0, 0], radius: 1.0}\n",
    "shape.yaml": BASE.replace("shape: triangle", "shape: hexagon"),
    "spacing.yaml": BASE.replace("spacing: 1.3", "spacing: 0"),
    "cycle.yaml": MATRIX_CYCLE,
    "dup.yaml": BASE.replace("nrid: 3,", "nrid: 2,"),
    "fault_robot.yaml": BASE + "faults:\n  - {at: 10, robot: 7, action: kill}\n",
    "fault_action.yaml": BASE + "faults:\n  - {at: 10, robot: 1, action: explode}\n",
    "no_duration.yaml": BASE.replace("duration: 100\n", ""),
    "neg_dt.yaml": BASE.replace("dt: 0.1", "dt: -0.1"),
    "beams.yaml": BASE + "robot: {lidar: {beams: 0}}\n",
    "vmax_nan.yaml": BASE + "robot: {v_max: .nan}\n",
    "goal.yaml": BASE.replace("goal: [20.0, 0.0]", "goal: [20.0]"),
    "toplevel.yaml": "- just\n- a list\n",
    "empty.yaml": "",
    "dupkey.yaml": BASE + "formation: {shape: line, spacing: 1.0}\n",
    "binary.yaml": b"\xff\xfe bad",
    "swarm_id.yaml": BASE + "swarm_id: a/b\n",
    "tagint.yaml": BASE.replace("duration: 100", "duration: !!int 0x"),
    "tagbool.yaml": BASE.replace("name: t", "name: !!bool maybe"),
    "deep.yaml": "a: " + "[" * 2000 + "]" * 2000 + "\n",
    "bad.json5": '{ mode: "peer", connect: { endpoints: [ "tcp/127.0.0.1:7447" ] \n',
    "unknown.json5": "{ bogus_field: 1 }\n",
}

W = "swarm world: "
# (id, argv with {tmp} for the folder of FILES, exact stderr line)
CASES: list[tuple[str, list[str], str]] = [
    # -- argparse (one line, see the module docstring) ---------------------------------------
    ("no command", [], "swarm: the following arguments are required: COMMAND"),
    (
        "unknown command",
        ["bogus"],
        f"swarm: argument COMMAND: invalid choice: 'bogus' (choose from {_commands()})",
    ),
    ("extra argument", ["scenarios", "extra"], "swarm: unrecognized arguments: extra"),
    ("missing --nrid", ["robot"], "swarm robot: the following arguments are required: --nrid"),
    (
        "--nrid abc",
        ["robot", "--nrid", "abc"],
        "swarm robot: argument --nrid: invalid int value: 'abc'",
    ),
    (
        "--mode bogus",
        ["robot", "--nrid", "1", "--mode", "bogus"],
        "swarm robot: argument --mode: invalid choice: 'bogus' (choose from 'peer', 'client', "
        "'router')",
    ),
    (
        "router in peer mode",
        ["router", "--mode", "peer"],
        "swarm router: --mode: swarm router always runs in router mode, got 'peer'",
    ),
    (
        "up --secure with a bad speed",
        ["up", "--secure", "--speed", "0"],
        "swarm up: --speed: expected a positive factor, got 0.0",
    ),
    (
        "--lease-ms abc",
        ["robot", "--nrid", "1", "--lease-ms", "abc"],
        "swarm robot: argument --lease-ms: invalid int value: 'abc'",
    ),
    (
        "world without --scenario",
        ["world"],
        "swarm world: --scenario: required (or --resume RUN_DIR)",
    ),
    (
        "world --resume without a checkpoint",
        ["world", "--resume", "{tmp}"],
        "swarm world: --resume: no readable checkpoint in {tmp}",
    ),
    ("--seed x", ["up", "--seed", "x"], "swarm up: argument --seed: invalid int value: 'x'"),
    (
        "--speed abc",
        ["up", "--speed", "abc"],
        "swarm up: argument --speed: invalid float value: 'abc'",
    ),
    # -- the commands' own checks --------------------------------------------------------------
    (
        "--nrid 0",
        ["robot", "--nrid", "0"],
        "swarm robot: --nrid: expected an integer in 1..65535, got 0",
    ),
    (
        "--nrid 70000",
        ["robot", "--nrid", "70000"],
        "swarm robot: --nrid: expected an integer in 1..65535, got 70000",
    ),
    (
        "up --speed 0",
        ["up", "--scenario", "open-field", "--speed", "0"],
        "swarm up: --speed: expected a positive factor, got 0.0",
    ),
    (
        "up --speed -1",
        ["up", "--scenario", "open-field", "--speed", "-1"],
        "swarm up: --speed: expected a positive factor, got -1.0",
    ),
    (
        "world --speed 0",
        ["world", "--scenario", "open-field", "--speed", "0", *NO_NET],
        "swarm world: --speed: expected a positive factor, got 0.0",
    ),
    (
        "world --await-observer -1",
        ["world", "--scenario", "open-field", "--await-observer", "-1", *NO_NET],
        "swarm world: --await-observer: expected seconds >= 0, got -1.0",
    ),
    (
        "world --await-observer nan",
        ["world", "--scenario", "open-field", "--await-observer", "nan", *NO_NET],
        "swarm world: --await-observer: expected seconds >= 0, got nan",
    ),
    (
        "--connect nonsense",
        ["robot", "--nrid", "1", "--connect", "nonsense"],
        "swarm robot: --connect: invalid endpoint 'nonsense': expected <protocol>/<address>, "
        "e.g. tcp/127.0.0.1:7447",
    ),
    (
        "--connect without port",
        ["robot", "--nrid", "1", "--connect", "tcp/127.0.0.1"],
        "swarm robot: --connect: invalid endpoint 'tcp/127.0.0.1': expected tcp/<host>:<port>",
    ),
    (
        "--connect port 99999",
        ["robot", "--nrid", "1", "--connect", "tcp/127.0.0.1:99999"],
        "swarm robot: --connect: invalid endpoint 'tcp/127.0.0.1:99999': port must be 0..65535",
    ),
    (
        "--listen udp",
        ["robot", "--nrid", "1", "--listen", "udp"],
        "swarm robot: --listen: invalid endpoint 'udp': expected <protocol>/<address>, "
        "e.g. tcp/127.0.0.1:7447",
    ),
    (
        "--zenoh-config missing",
        ["robot", "--nrid", "1", "--zenoh-config", "{tmp}/missing.json5"],
        "swarm robot: --zenoh-config: no such file: {tmp}/missing.json5",
    ),
    (
        "--zenoh-config malformed",
        ["robot", "--nrid", "1", "--zenoh-config", "{tmp}/bad.json5"],
        "swarm robot: --zenoh-config {tmp}/bad.json5: line 1, column 41: expected boolean or null",
    ),
    (
        "--zenoh-config unknown field",
        ["monitor", "--zenoh-config", "{tmp}/unknown.json5"],
        "swarm monitor: --zenoh-config {tmp}/unknown.json5: line 1, column 3: unknown field "
        "`bogus_field`, expected one of `id`, `metadata`, `mode`, `region_name`, `gateway`, "
        "`connect`, `listen`, `open`, `scouting`, `...",
    ),
    (
        "--lease-ms 5",
        ["robot", "--nrid", "1", "--lease-ms", "5"],
        "swarm robot: --lease-ms: expected an integer in 100..3600000 [ms], got 5",
    ),
    (
        "--swarm-id a/b",
        ["monitor", "--swarm-id", "a/b"],
        "swarm monitor: --swarm-id: swarm id 'a/b': must not contain '/'",
    ),
    (
        "--multicast-interface with --no-multicast",
        ["robot", "--nrid", "1", "--no-multicast", "--multicast-interface", "127.0.0.1"],
        "swarm robot: --multicast-interface: makes no sense together with --no-multicast",
    ),
    (
        "unknown scenario (up)",
        ["up", "--scenario", "nope"],
        f"swarm up: nope: no built-in scenario of that name (built-ins: {BUILTINS}); "
        "to load a file, give its path",
    ),
    (
        "unknown scenario (world)",
        ["world", "--scenario", "nope", *NO_NET],
        f"swarm world: nope: no built-in scenario of that name (built-ins: {BUILTINS}); "
        "to load a file, give its path",
    ),
    (
        "scenario file not found",
        ["world", "--scenario", "{tmp}/missing.yaml"],
        W + "missing.yaml: file not found: {tmp}/missing.yaml",
    ),
    (
        "scenario is a folder",
        ["world", "--scenario", "{tmp}/adir.yaml"],
        W + "adir.yaml: not a file: {tmp}/adir.yaml",
    ),
    (
        "--seed -1",
        ["up", "--scenario", "open-field", "--seed", "-1"],
        "swarm up: open-field.yaml: seed: expected an integer >= 0 or null (override), got -1",
    ),
    (
        "view without recording",
        ["view", "{tmp}"],
        "swarm view: {tmp}/run.rrd: no recording (was the run made with the viz extra installed?)",
    ),
    # -- scenario files ------------------------------------------------------------------------
    (
        "YAML syntax error",
        ["world", "--scenario", "{tmp}/syntax.yaml"],
        W + "syntax.yaml: line 3, column 1: invalid YAML: expected ',' or ']', but got "
        "'<stream end>'",
    ),
    (
        "unknown key",
        ["world", "--scenario", "{tmp}/unknown_key.yaml"],
        W + f"unknown_key.yaml: colour: unknown key; valid keys: {', '.join(_TOP_KEYS)}",
    ),
    (
        "bad obstacle size",
        ["world", "--scenario", "{tmp}/obstacle_size.yaml"],
        W + "obstacle_size.yaml: obstacles[0].size: expected two positive numbers [m], got [4, -1]",
    ),
    (
        "unknown obstacle type",
        ["world", "--scenario", "{tmp}/obstacle_type.yaml"],
        W + "obstacle_type.yaml: obstacles[0].type: unknown obstacle type 'blob'; expected one "
        f"of {', '.join(OBSTACLE_TYPES)}",
    ),
    (
        "self-intersecting polygon",
        ["world", "--scenario", "{tmp}/bowtie.yaml"],
        W + "bowtie.yaml: obstacles[0].points: not a valid polygon: Self-intersection[1 11]",
    ),
    (
        "robot inside an obstacle",
        ["world", "--scenario", "{tmp}/inside.yaml"],
        W + "inside.yaml: robots[0].pose: robot 1 at [0, 0] is inside obstacles[0] (circle)",
    ),
    (
        "bad formation shape",
        ["world", "--scenario", "{tmp}/shape.yaml"],
        W + f"shape.yaml: formation.shape: unknown shape 'hexagon'; expected one of "
        f"{', '.join(SHAPES)}",
    ),
    (
        "zero spacing",
        ["world", "--scenario", "{tmp}/spacing.yaml"],
        W + "spacing.yaml: formation.spacing: expected a positive number [m], got 0",
    ),
    (
        "matrix with a cycle",
        ["world", "--scenario", "{tmp}/cycle.yaml"],
        W + "cycle.yaml: formation.matrix: formation matrix column 1: nRID 2 is on a leader "
        "cycle (the leader relation must be a tree rooted at the formation leader)",
    ),
    (
        "duplicate nRIDs",
        ["world", "--scenario", "{tmp}/dup.yaml"],
        W + "dup.yaml: robots[2].nrid: duplicate nRID 2 (also robots[1])",
    ),
    (
        "fault for an unknown robot",
        ["world", "--scenario", "{tmp}/fault_robot.yaml"],
        W + "fault_robot.yaml: faults[0].robot: no robot with nRID 7; robots are [1, 2, 3]",
    ),
    (
        "unknown fault action",
        ["world", "--scenario", "{tmp}/fault_action.yaml"],
        W + "fault_action.yaml: faults[0].action: unknown action 'explode'; expected one of "
        f"{', '.join(FAULT_ACTIONS)}",
    ),
    (
        "missing duration",
        ["world", "--scenario", "{tmp}/no_duration.yaml"],
        W + "no_duration.yaml: duration: missing (required)",
    ),
    (
        "negative dt",
        ["world", "--scenario", "{tmp}/neg_dt.yaml"],
        W + "neg_dt.yaml: dt: expected a positive number [s], got -0.1",
    ),
    (
        "zero lidar beams",
        ["world", "--scenario", "{tmp}/beams.yaml"],
        W + "beams.yaml: robot.lidar.beams: expected an integer in [1, 10000], got 0",
    ),
    (
        "NaN v_max",
        ["world", "--scenario", "{tmp}/vmax_nan.yaml"],
        W + "vmax_nan.yaml: robot.v_max: expected a finite number [m/s], got nan",
    ),
    (
        "goal with one number",
        ["world", "--scenario", "{tmp}/goal.yaml"],
        W + "goal.yaml: goal: expected two numbers [x, y] [m], got [20.0]",
    ),
    (
        "top level is a list",
        ["world", "--scenario", "{tmp}/toplevel.yaml"],
        W + "toplevel.yaml: expected a mapping of scenario fields at the top level, got a list",
    ),
    (
        "empty file",
        ["world", "--scenario", "{tmp}/empty.yaml"],
        W + "empty.yaml: empty file; expected a mapping of scenario fields",
    ),
    (
        "duplicate key",
        ["world", "--scenario", "{tmp}/dupkey.yaml"],
        W + "dupkey.yaml: line 10, column 1: invalid YAML: duplicate key 'formation'",
    ),
    (
        "bad !!int tag",
        ["world", "--scenario", "{tmp}/tagint.yaml"],
        W + "tagint.yaml: invalid YAML: cannot read a value (ValueError: invalid literal for "
        "int() with base 16: '')",
    ),
    (
        "bad !!bool tag",
        ["world", "--scenario", "{tmp}/tagbool.yaml"],
        W + "tagbool.yaml: invalid YAML: cannot read a value (KeyError: 'maybe')",
    ),
    (
        "YAML nested too deeply",
        ["world", "--scenario", "{tmp}/deep.yaml"],
        W + "deep.yaml: invalid YAML: nested too deeply",
    ),
    ("not UTF-8", ["world", "--scenario", "{tmp}/binary.yaml"], W + "binary.yaml: not UTF-8 text"),
    (
        "bad swarm_id",
        ["up", "--scenario", "{tmp}/swarm_id.yaml"],
        "swarm up: swarm_id.yaml: swarm_id: expected a Zenoh key chunk without / * $ ? # or "
        "spaces, got 'a/b'",
    ),
]

SUBPROCESS_CASES = {
    "unknown command",
    "missing --nrid",
    "--connect nonsense",
    "YAML syntax error",
    "bad !!int tag",
}


@pytest.fixture
def files(tmp_path: Path) -> Path:
    for name, text in FILES.items():
        path = tmp_path / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
    (tmp_path / "adir.yaml").mkdir()
    return tmp_path


def _fill(argv: list[str], expected: str, tmp: Path) -> tuple[list[str], str]:
    return [a.replace("{tmp}", str(tmp)) for a in argv], expected.replace("{tmp}", str(tmp))


def test_the_table_is_big_and_unique() -> None:
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids)) >= 25
    assert set(ids) >= SUBPROCESS_CASES
    used = {a.split("/")[-1] for _, argv, _ in CASES for a in argv if a.startswith("{tmp}/")}
    assert set(FILES) <= used
    assert set(ids) >= ARGPARSE_CASES | YAML_LEAK_CASES


def _params(cases: list[tuple[str, list[str], str]]) -> list:
    return [
        pytest.param(
            argv,
            expected,
            id=name,
        )
        for name, argv, expected in cases
    ]


@pytest.mark.parametrize(("argv", "expected"), _params(CASES))
def test_bad_input_gives_one_exact_line_and_exit_code_2(
    argv: list[str], expected: str, files: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv, expected = _fill(argv, expected, files)
    try:
        code = main(argv)
    except SystemExit as e:  # argparse exits
        code = e.code
    out, err = capsys.readouterr()
    assert (code, err) == (2, expected + "\n")
    assert out == ""


@pytest.mark.parametrize(
    ("argv", "expected"), _params([c for c in CASES if c[0] in SUBPROCESS_CASES])
)
def test_as_a_real_process_no_traceback_reaches_the_user(
    argv: list[str], expected: str, files: Path
) -> None:
    argv, expected = _fill(argv, expected, files)
    proc = subprocess.run(
        [sys.executable, "-m", "launcher.cli", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
        stdin=subprocess.DEVNULL,
    )
    assert "Traceback" not in proc.stderr
    assert (proc.returncode, proc.stderr, proc.stdout) == (2, expected + "\n", "")


# -- --out must name a directory --------------------------------------------------------------


def test_out_naming_a_file_is_a_usage_error(
    files: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = files / "empty.yaml"  # (`swarm world --out FILE` too, but it installs signal
    # handlers before failing: not in-process)
    code = main(["up", "--scenario", "open-field", "--out", str(target)])
    _, err = capsys.readouterr()
    assert (code, err) == (2, f"swarm up: --out: not a directory: {target}\n")
