"""`swarm view RUN_DIR` and `swarm up --viewer`: the rerun viewer on a run's recording.

The viewer is rerun's own binary (shipped in the rerun-sdk wheel). With a display it is the
native viewer; without one (or with `--web`) it is rerun's web viewer, served over HTTP with
its gRPC proxy, both bound to 127.0.0.1. Every process started here is ended by its PID.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path
from urllib.parse import quote

from launcher.procs import end_process, spawn
from sim_world.recording import RRD_NAME

LOOPBACK = "127.0.0.1"
READY_TIMEOUT_S = 20.0  # [s] wall clock for the viewer's ports to open


class ViewError(Exception):
    """The viewer cannot be started (no recording, no rerun)."""


def rerun_binary() -> str:
    """Path of the rerun CLI binary from the rerun-sdk wheel (or on PATH)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise ViewError("rerun-sdk is not installed (pip install .[viz])")
    return found


def has_display() -> bool:
    """True when a native window can be opened (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def proxy_url(grpc_port: int) -> str:
    """The rerun gRPC proxy URL an SDK logs to and a viewer reads from."""
    return f"rerun+http://{LOOPBACK}:{grpc_port}/proxy"


def web_url(web_port: int, grpc_port: int) -> str:
    """The web viewer's address, told to open the proxy on `grpc_port`."""
    return f"http://{LOOPBACK}:{web_port}/?url={quote(proxy_url(grpc_port), safe='')}"


def web_viewer_cmd(grpc_port: int, web_port: int, rrd: Path | None = None) -> list[str]:
    """rerun serving its web viewer and gRPC proxy on 127.0.0.1 (optionally a .rrd file)."""
    cmd = [
        rerun_binary(),
        "--serve-web",
        "--bind",
        LOOPBACK,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]
    return [*cmd, str(rrd)] if rrd is not None else cmd


def native_viewer_cmd(grpc_port: int, rrd: Path | None = None) -> list[str]:
    """The native viewer; its own gRPC server (for live data) bound to 127.0.0.1."""
    cmd = [rerun_binary(), "--bind", LOOPBACK, "--port", str(grpc_port)]
    return [*cmd, str(rrd)] if rrd is not None else [*cmd, "--expect-data-soon"]


def wait_for_port(port: int, proc: subprocess.Popen, timeout_s: float = READY_TIMEOUT_S) -> None:
    """Block until something accepts on 127.0.0.1:`port`; raise if `proc` exits or time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ViewError(f"the viewer exited with code {proc.returncode}")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex((LOOPBACK, port)) == 0:
                return
        time.sleep(0.05)  # poll period, bounded by the deadline
    raise ViewError(f"the viewer did not open port {port} within {timeout_s:.0f} s")


def stop(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """End the viewer by the PID we hold (SIGTERM, then SIGKILL)."""
    end_process(proc, grace_s)


def start_web_viewer(
    rrd: Path | None = None, *, web_port: int = 0, log_path: Path | None = None
) -> tuple[subprocess.Popen, str, int]:
    """Serve the web viewer (on a .rrd, or waiting for live data); returns (proc, url, grpc)."""
    grpc_port = free_port()
    web_port = web_port or free_port()
    proc = spawn(web_viewer_cmd(grpc_port, web_port, rrd), log_path)
    try:
        wait_for_port(web_port, proc)
        wait_for_port(grpc_port, proc)
    except ViewError:
        stop(proc)
        raise
    return proc, web_url(web_port, grpc_port), grpc_port


def start_live_viewer(log_path: Path) -> tuple[subprocess.Popen, str, str | None]:
    """For `swarm up --viewer`: (viewer process, proxy URL for the world, web URL or None)."""
    if has_display():
        grpc_port = free_port()
        proc = spawn(native_viewer_cmd(grpc_port), log_path)
        try:
            wait_for_port(grpc_port, proc)
        except ViewError:
            stop(proc)
            raise
        return proc, proxy_url(grpc_port), None
    proc, url, grpc_port = start_web_viewer(log_path=log_path)
    return proc, proxy_url(grpc_port), url


def run_view(run_dir: Path, *, web: bool = False, port: int = 0) -> int:
    """Open `run_dir/run.rrd`: the native viewer (blocks until closed) or the web viewer."""
    rrd = run_dir / RRD_NAME if run_dir.is_dir() else run_dir
    if not rrd.is_file():
        raise ViewError(f"{rrd}: no recording (was the run made with the viz extra installed?)")
    if not web and has_display():
        return subprocess.run(native_viewer_cmd(free_port(), rrd), check=False).returncode
    proc, url, _ = start_web_viewer(rrd, web_port=port)
    print(f"rerun web viewer: {url}  (Ctrl-C to stop)", flush=True)
    try:
        proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        stop(proc)
    return 0
