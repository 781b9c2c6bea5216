"""The model in swarm/ imports without zenoh: only swarm.transport (and swarm.cli) may use it."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ALLOWED_TO_USE_ZENOH = {"swarm.transport", "swarm.cli"}

SCRIPT = textwrap.dedent(
    """
    import importlib, importlib.abc, json, pkgutil, sys

    class NoZenoh(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "zenoh" or name.startswith("zenoh."):
                raise ImportError(f"zenoh is blocked in this test: {name}")
            return None

    sys.meta_path.insert(0, NoZenoh())
    import swarm

    allowed = set(json.loads(sys.argv[1]))
    result = {"imported": [], "failed": {}, "blocked_ok": False}
    try:
        import zenoh  # noqa: F401
    except ImportError:
        result["blocked_ok"] = True
    def onerror(name):
        result["failed"][name] = f"package failed to import: {sys.exc_info()[1]!r}"

    for info in pkgutil.walk_packages(swarm.__path__, prefix="swarm.", onerror=onerror):
        if info.name in allowed:
            continue
        try:
            importlib.import_module(info.name)
            result["imported"].append(info.name)
        except Exception as e:
            result["failed"][info.name] = f"{type(e).__name__}: {e}"
    result["zenoh_loaded"] = "zenoh" in sys.modules
    try:
        importlib.import_module("swarm.transport")
        result["transport_imports"] = True
    except ImportError:
        result["transport_imports"] = False
    print(json.dumps(result))
    """
)


def test_model_modules_import_without_zenoh() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(sorted(ALLOWED_TO_USE_ZENOH))],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["blocked_ok"], "the zenoh blocker did not work"
    assert result["failed"] == {}, result["failed"]
    assert not result["zenoh_loaded"]
    # sanity: the modules known to exist were found, and transport really needs zenoh
    assert {"swarm.kinematics", "swarm.formation", "swarm.messages", "swarm.keys"} <= set(
        result["imported"]
    )
    assert result["transport_imports"] is False
