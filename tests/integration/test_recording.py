"""The run's recording (`run.rrd`) and plots, from real `swarm up` runs (issue 5).

The recording is read back with rerun's own reader (`rerun.chunk.RrdReader`), entity by
entity, and checked against the run's report and trajectory; the browser test serves it with
rerun's web viewer on 127.0.0.1 and screenshots it with headless Chromium over the DevTools
protocol on a pipe (no debugging port is opened).
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rr_chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk (the viz extra) is not installed")
Image = pytest.importorskip("PIL.Image", reason="Pillow (a matplotlib dependency) is missing")

from sim_world.plots import (  # noqa: E402
    DPI,
    FORMATION_ERROR_PNG,
    FORMATION_ERROR_SIZE_IN,
    TRAJECTORIES_PNG,
    TRAJECTORIES_SIZE_IN,
)
from sim_world.recording import RRD_NAME, TRAIL_EVERY, robot_color  # noqa: E402
from sim_world.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
RUN_TIMEOUT_S = 60.0  # [s] wall clock for a whole open-field run (it takes about 8 s)
EVENT_TIMEOUT_S = 30.0  # [s] wall clock to wait for a file to appear or grow
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
WINDOW = (1280, 800)
TICKS_BEFORE_SIGINT = 50
RENDER_TIMEOUT_S = 60.0  # [s] wall clock for the web viewer to draw the world


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "launcher.cli", *args]


def read_recording(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Rows of every entity in `path` (temporal rows only; static ones under 'static:<path>')."""
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in rr_chunk.RrdReader(path).stream().to_chunks():
        key = ("static:" if chunk.is_static else "") + chunk.entity_path
        rows[key].extend(chunk.to_record_batch().to_pylist())
    for key in rows:
        if not key.startswith("static:"):
            rows[key].sort(key=lambda r: r.get("tick") or 0)
    return dict(rows)


def with_field(rows: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [r for r in rows if r.get(name) is not None]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One finished open-field run, shared by the tests that only read it."""
    out = tmp_path_factory.mktemp("open-field")
    proc = subprocess.run(
        swarm("up", "--scenario", "open-field", "--out", str(out), "--quiet"),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


# -- the recording ----------------------------------------------------------------------------
def test_recording_holds_every_entity_with_one_sample_per_tick(run_dir: Path) -> None:
    report = json.loads((run_dir / "report.json").read_text())
    ticks = report["ticks"]
    with np.load(run_dir / "trajectory.npz") as z:
        error, nrids = z["error"], [int(n) for n in z["nrids"]]
    sc = load_scenario("open-field")
    rec = read_recording(run_dir / RRD_NAME)

    # static map, once
    circles = with_field(rec["static:/world/obstacles/circles"], "Points2D:positions")
    assert len(circles[0]["Points2D:positions"]) == len(sc.circles)
    polys = with_field(rec["static:/world/obstacles/polygons"], "LineStrips2D:strips")
    assert len(polys[0]["LineStrips2D:strips"]) == len(sc.polygons)
    assert "static:/world/goal" in rec

    # robots: a pose per tick, the last one the report's final pose
    robots = with_field(rec["/world/robots"], "Points2D:positions")
    assert [r["tick"] for r in robots] == list(range(1, ticks + 1))
    last = np.array(robots[-1]["Points2D:positions"])
    final = np.array([report["robots"][str(n)]["final_pose"][:2] for n in nrids])
    np.testing.assert_allclose(last, final, atol=1e-3)
    assert len(with_field(rec["/world/robots/heading"], "Arrows2D:vectors")) == ticks
    labels = with_field(rec["/world/robots"], "Points2D:labels")
    assert labels[-1]["Points2D:labels"][0] == "1 L"  # the leader is marked (once it leads)

    # bounded trail segments, one per TRAIL_EVERY ticks, each TRAIL_EVERY + 1 points long
    for n in nrids:
        segs = with_field(rec[f"/world/trails/{n}"], "LineStrips2D:strips")
        assert len(segs) == ticks // TRAIL_EVERY
        assert all(len(s["LineStrips2D:strips"][0]) == TRAIL_EVERY + 1 for s in segs[1:])
        assert segs[-1]["LineStrips2D:strips"][0][-1] == pytest.approx(
            robots[-(ticks % TRAIL_EVERY) - 1]["Points2D:positions"][nrids.index(n)], abs=1e-4
        )

    # the leader's lidar, slots of the followers and links to them
    led_from = next(r["tick"] for r in labels if r["Points2D:labels"][0] == "1 L")
    lidar = with_field(rec["/world/lidar/1"], "Points2D:positions")
    assert [r["tick"] for r in lidar] == list(range(led_from, ticks + 1))  # once it leads
    assert "/world/lidar/2" not in rec  # only the leader's scans without --record-all-scans
    targets = with_field(rec["/world/targets"], "Points2D:positions")
    assert len(targets) == int(np.isfinite(error).any(axis=1).sum())
    assert len(targets[-1]["Points2D:positions"]) == len(nrids) - 1

    # time series: formation error per follower (same samples as the report's), σ every tick
    for j, n in enumerate(nrids):
        series = rec.get(f"/plots/error/{n}", [])
        want = error[np.isfinite(error[:, j]), j]
        assert len(series) == want.size
        if want.size:
            got = np.array([r["Scalars:scalars"][0] for r in series])
            np.testing.assert_allclose(got, want, atol=1e-9)
    assert len(rec["/plots/sigma"]) == ticks

    # decisions and the end of the run in the text log
    texts = [r["TextLog:text"][0] for r in rec["/log"]]
    assert any(t.startswith("σ=0 (keep)") for t in texts)
    assert any(t.startswith("leader is robot 1") for t in texts)
    assert texts[-1] == "run ended: goal reached"


def wait_for_world_ticks(proc: subprocess.Popen, run: Path, ticks: int) -> None:
    """Block until the world of `swarm up` (run folder `run`) has published `ticks` ticks."""
    from swarm.keys import Keys
    from swarm.messages import TruthMsg, decode
    from swarm.transport import local_options, open_session

    deadline = time.monotonic() + EVENT_TIMEOUT_S
    launcher = run / "launcher.json"
    while not launcher.exists():
        assert proc.poll() is None and time.monotonic() < deadline, "no launcher.json"
        time.sleep(0.05)  # poll period, bounded by the deadline
    port = int(json.loads(launcher.read_text())["endpoint"].rsplit(":", 1)[1])
    seen = threading.Event()

    def on_truth(sample: Any) -> None:
        if decode(TruthMsg, sample.payload.to_bytes()).tick >= ticks:
            seen.set()

    with open_session(local_options(port, listen=False)) as session:
        sub = session.declare_subscriber(Keys("default").truth, on_truth)
        try:
            while not seen.wait(0.1):
                assert proc.poll() is None, "swarm up ended before it was interrupted"
                assert time.monotonic() < deadline, f"the world did not reach tick {ticks}"
        finally:
            sub.undeclare()


def test_all_scans_passage_and_flip_in_process(tmp_path: Path) -> None:
    """RunRecording driven directly: every robot's lidar, the D_max segment, the y flip."""
    import math

    from sim_world.physics import WorldSim
    from sim_world.recording import RunRecording
    from swarm.messages import FormationMsg

    sc = load_scenario("paper-fig16")
    m = sc.mission
    starts = np.array([[s.x, s.y, s.theta] for s in m.starts])
    sim = WorldSim(
        m.robot, list(m.nrids), starts, sc.polygons, sc.circles, m.dt_s, np.random.default_rng(0)
    )
    rec = RunRecording(sc, tmp_path, all_scans=True)
    d_max, waypoint = 3.0, (4.0, 1.0)
    formation = FormationMsg(
        epoch=1, leader=1, sigma=1, rho=0.8, d_max=d_max, scale=0.8, matrix=m.formation,
        shape=m.shape, nominal=m.formation, nominal_shape=m.shape, spacing=m.spacing_m,
        waypoint=waypoint, goal=m.goal, route=m.route, route_index=0, reason="test", t=0.0,
        stopped=False,
    )  # fmt: skip
    for _ in range(12):
        result = sim.step()
        rec.tick(sim, formation, set(m.nrids), result.scans)
    rec.close("test over")
    got = read_recording(tmp_path / RRD_NAME)
    for n in m.nrids:
        assert len(with_field(got[f"/world/lidar/{n}"], "Points2D:positions")) == 12
    seg = np.array(
        with_field(got["/world/passage/d_max"], "LineStrips2D:strips")[0]["LineStrips2D:strips"][0]
    )
    assert np.linalg.norm(seg[1] - seg[0]) == pytest.approx(d_max, abs=1e-4)
    assert seg.mean(axis=0) == pytest.approx(waypoint, abs=1e-4)
    lead_theta = float(starts[0, 2])
    along = np.array([math.cos(lead_theta), math.sin(lead_theta)])
    assert abs(float((seg[1] - seg[0]) @ along)) < 0.05  # across the path (heading barely moved)
    flip = got["static:/world"][0]
    assert flip["Transform3D:scale"][0] == pytest.approx([1.0, -1.0, 1.0])
    assert any("σ=1 (isomorphic)" in r["TextLog:text"][0] for r in got["/log"])


def test_interrupted_run_still_leaves_a_readable_recording(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        swarm("up", "--scenario", "open-field", "--out", str(tmp_path), "--quiet"),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    rrd = tmp_path / RRD_NAME
    try:
        wait_for_world_ticks(proc, tmp_path, TICKS_BEFORE_SIGINT)
        os.kill(proc.pid, signal.SIGINT)  # swarm up forwards it to the world
        proc.wait(timeout=EVENT_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["outcome"] == "interrupted"
    assert report["ticks"] >= TICKS_BEFORE_SIGINT
    rec = read_recording(rrd)
    robots = with_field(rec["/world/robots"], "Points2D:positions")
    assert robots[-1]["tick"] == report["ticks"]
    assert [r["TextLog:text"][0] for r in rec["/log"]][-1] == "run ended: interrupted"
    assert (tmp_path / TRAJECTORIES_PNG).exists()


def test_without_rerun_the_run_says_so_once_and_runs(tmp_path: Path) -> None:
    shadow = tmp_path / "shadow" / "rerun"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text('raise ImportError("rerun hidden by the test")\n')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shadow.parent), str(ROOT)])}
    out = tmp_path / "run"
    proc = subprocess.Popen(
        swarm("up", "--scenario", "open-field", "--out", str(out), "--quiet"),
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for_world_ticks(proc, out, TICKS_BEFORE_SIGINT)  # robots and world run without it
        os.kill(proc.pid, signal.SIGINT)
        stdout, _ = proc.communicate(timeout=EVENT_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=10)
    assert stdout.count("recording is off") == 1, stdout
    report = json.loads((out / "report.json").read_text())
    assert report["ticks"] >= TICKS_BEFORE_SIGINT
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert not (out / RRD_NAME).exists()
    assert (out / TRAJECTORIES_PNG).exists()  # matplotlib is still there


# -- the plots --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "size_in", "colours"),
    [
        (TRAJECTORIES_PNG, TRAJECTORIES_SIZE_IN, 5),  # every robot's path
        # every follower: converged curves overlap, the legend's thick marks do not
        (FORMATION_ERROR_PNG, FORMATION_ERROR_SIZE_IN, 4),
    ],
)
def test_plots_exist_have_their_size_and_are_not_blank(
    run_dir: Path, name: str, size_in: tuple[float, float], colours: int
) -> None:
    with Image.open(run_dir / name) as img:
        assert img.format == "PNG"
        assert img.size == (round(size_in[0] * DPI), round(size_in[1] * DPI))
        px = np.asarray(img.convert("RGB"), dtype=float)
    assert px.std() > 10.0  # not one flat colour
    drawn = [(np.abs(px - np.array(robot_color(i))).sum(axis=2) < 40).sum() for i in range(5)]
    assert sum(int(n > 50) for n in drawn) >= colours, drawn


# -- the web viewer ---------------------------------------------------------------------------
class DevTools:
    """Chromium driven over the DevTools protocol on a pipe (fds 3 and 4 of the child)."""

    def __init__(self, chromium: Path, user_data_dir: Path, log_path: Path) -> None:
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def wire_fds() -> None:  # runs in the child before exec
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        width, height = WINDOW
        with log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                [
                    str(chromium),
                    *CHROMIUM_FLAGS,
                    f"--user-data-dir={user_data_dir}",
                    "--remote-debugging-pipe",
                    f"--window-size={width},{height}",
                    "about:blank",
                ],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=wire_fds,  # dup2 only: safe before exec
                pass_fds=(3, 4),
                start_new_session=True,
            )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + EVENT_TIMEOUT_S
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply["result"]
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"chromium did not answer {method}")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if ready:
                data = os.read(self._from_child, 1 << 20)
                if not data:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += data

    def close(self) -> None:
        for fd in (self._to_child, self._from_child):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)


def world_drawn(png: bytes, n_robots: int) -> bool:
    """True when the world view (left part of the viewer) shows most robots' colours."""
    import io

    with Image.open(io.BytesIO(png)) as img:
        px = np.asarray(img.convert("RGB"), dtype=int)
    h, w, _ = px.shape
    region = px[int(0.08 * h) : int(0.85 * h), : int(0.55 * w)]
    seen = sum(
        int((np.abs(region - np.array(robot_color(i))).sum(axis=2) < 30).sum() > 20)
        for i in range(n_robots)
    )
    return seen >= n_robots - 1


def screenshot_run(
    rrd: Path, out_png: Path, n_robots: int, work: Path, settle_s: float = 1.0
) -> Path:
    """Serve `rrd` with the web viewer on 127.0.0.1 and save a screenshot of the drawn world."""
    from launcher.view import start_web_viewer
    from launcher.view import stop as stop_viewer

    viewer, url, _ = start_web_viewer(rrd, log_path=work / "viewer.log")
    browser = None
    try:
        browser = DevTools(CHROMIUM, Path(tempfile.mkdtemp(dir=work)), work / "chromium.log")
        target = browser.call("Target.createTarget", {"url": url})["targetId"]
        deadline = time.monotonic() + RENDER_TIMEOUT_S
        png, session = b"", None
        while time.monotonic() < deadline:
            try:
                if session is None:  # (re-)attach: a navigation may swap the page's renderer
                    session = browser.call(
                        "Target.attachToTarget", {"targetId": target, "flatten": True}
                    )["sessionId"]
                shot = browser.call("Page.captureScreenshot", {"format": "png"}, session=session)
            except RuntimeError as err:
                if "attached" not in str(err) and "session" not in str(err).lower():
                    raise
                session = None
                time.sleep(0.5)  # retry period, bounded by the deadline
                continue
            png = base64.b64decode(shot["data"])
            if world_drawn(png, n_robots):
                time.sleep(settle_s)  # let the rest stream in and labels settle: the keeper
                shot = browser.call("Page.captureScreenshot", {"format": "png"}, session=session)
                out_png.write_bytes(base64.b64decode(shot["data"]))
                return out_png
            time.sleep(0.5)  # poll period, bounded by the deadline
        (work / "last-screenshot.png").write_bytes(png)
        raise AssertionError(f"the viewer never drew the world; last screenshot in {work}")
    finally:
        if browser is not None:
            browser.close()
        stop_viewer(viewer)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium is absent (apt chromium)")
def test_web_viewer_shows_the_world(run_dir: Path, tmp_path: Path) -> None:
    shot = screenshot_run(run_dir / RRD_NAME, tmp_path / "viewer.png", 5, tmp_path)
    with Image.open(shot) as img:
        assert img.size[0] == WINDOW[0]
        px = np.asarray(img.convert("RGB"), dtype=float)
    world = px[int(0.08 * px.shape[0]) : int(0.85 * px.shape[0]), : int(0.55 * px.shape[1])]
    assert world.std() > 5.0  # a drawn map, not the flat dark loading screen (std ~1)
    assert world_drawn(shot.read_bytes(), 5)


if __name__ == "__main__":  # the README screenshot: python -m ... RUN_DIR OUT.png SETTLE_S
    work = Path(tempfile.mkdtemp())
    rrd = Path(sys.argv[1]) / RRD_NAME
    n = len(json.loads((Path(sys.argv[1]) / "report.json").read_text())["robots"])
    print(screenshot_run(rrd, Path(sys.argv[2]), n, work, settle_s=float(sys.argv[3])))
    shutil.rmtree(work, ignore_errors=True)
