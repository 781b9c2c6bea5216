"""What `docker compose` would do with deploy/docker-compose*.yml, without a Docker engine.

- `load_compose(path, env)`: the file with compose's variable interpolation (`interpolate`)
  and YAML anchors/merge keys resolved.
- `validate(doc, path)`: everything `docker compose config` checks that these files use,
  strictly (an unknown key fails), and the demo's own rules (listen on one's own name, depend
  on whom one connects to, configs from volumes written by a one-shot service at the same path).
- `ComposeRun`: runs the services' commands as written, each service in its own network
  namespace (`NetLab`) on a bridge named after its compose network with every service name
  resolvable through /etc/netns/<ns>/hosts; `network_mode: none` is a namespace with only
  loopback. Named volumes are folders shared by every service that mounts them; a container
  path under a mount is rewritten to the volume's folder, a parent of mount points to a
  folder of symlinks to them (the service's view of its file system). The image's `swarm` and
  `python` are this venv's, its WORKDIR is the checkout. Services start in depends_on order,
  each once its dependencies meet their condition: service_started, service_healthy (the
  healthcheck's test command run in the dependency's namespace, `interval` apart, at most
  `retries` times) or service_completed_successfully (the one-shot exited 0). Services with
  `profiles` start only when their profile is asked for. Not emulated: `:ro` (a mount is
  writable here), `init`, users and images.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import yaml

from tests.lan.netlab import ROOT, Host, NetLab, tails, wait_exit

SWARM_BIN = Path(sys.executable).parent / "swarm"
TOP_KEYS = {"services", "networks", "volumes"}
SERVICE_KEYS = {
    "image",
    "build",
    "command",
    "environment",
    "networks",
    "network_mode",
    "volumes",
    "depends_on",
    "healthcheck",
    "profiles",
    "init",
    "stop_signal",
    "stop_grace_period",
    "restart",
    "ports",
}
CONDITIONS = ("service_started", "service_healthy", "service_completed_successfully")
HEALTHCHECK_KEYS = {"test", "interval", "timeout", "retries", "start_period"}
PROGRAMS = ("swarm", "python")  # what a service may run (the image's console script, python)
ONE_SHOT_WALL_S = 60.0  # [s] bound on a one-shot service (pki: about 1 s)
_VAR = re.compile(
    r"\$(?:(\$)|\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?-)([^}]*))?\}|([A-Za-z_][A-Za-z0-9_]*))"
)
_DURATION = re.compile(r"^(\d+(?:\.\d+)?)(ms|s|m)$")


def interpolate(value: object, env: dict[str, str]) -> object:
    """Compose's variable interpolation: $$, $VAR, ${VAR}, ${VAR:-default}, ${VAR-default};
    anything else with a `$` (for example ${VAR:?err}) is refused rather than guessed."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def sub(m: re.Match) -> str:
        if m[1]:
            return "$"
        name = m[2] or m[5]
        op, default = m[3], m[4] or ""
        got = env.get(name)
        if op == ":-":
            return got if got else default
        if op == "-":
            return got if got is not None else default
        return got or ""

    if "$" in _VAR.sub("", value):
        raise ValueError(f"unsupported interpolation in {value!r}")
    return _VAR.sub(sub, value)


def load_compose(path: Path, env: dict[str, str]) -> dict:
    """The compose file at `path`, interpolated with `env`; `x-` extension keys dropped."""
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict), f"{path.name}: the compose file must be a mapping"
    data = {k: v for k, v in data.items() if not str(k).startswith("x-")}
    return interpolate(data, env)


def endpoint_host_port(ep: str) -> tuple[str, int]:
    m = re.fullmatch(r"tcp/([A-Za-z0-9.-]+):(\d+)", ep)
    assert m, f"endpoint {ep!r}: expected tcp/<host>:<port>"
    return m[1], int(m[2])


def flag_values(cmd: list[str], flag: str) -> list[str]:
    return [cmd[i + 1] for i, a in enumerate(cmd[:-1]) if a == flag]


def seconds(value: object, where: str) -> float:
    """A compose duration ("1s", "500ms", "2m") in seconds."""
    m = _DURATION.match(str(value))
    assert m, f"{where}: expected a duration like 1s or 500ms, got {value!r}"
    return float(m[1]) * {"ms": 0.001, "s": 1.0, "m": 60.0}[m[2]]


def depends_on(svc: dict) -> dict[str, str]:
    """A service's dependencies, name -> condition (the short list form is service_started)."""
    deps = svc.get("depends_on", [])
    if isinstance(deps, list):
        return dict.fromkeys(deps, "service_started")
    return {name: spec["condition"] for name, spec in deps.items()}


def mounts(svc: dict) -> dict[str, tuple[str, bool]]:
    """A service's named-volume mounts: container path -> (volume, read-only)."""
    out = {}
    for vol in svc.get("volumes", []):
        src, dst, *mode = vol.split(":")
        out[dst] = (src, mode == ["ro"])
    return out


def _validate_service(name: str, svc: object, doc: dict, path: Path) -> None:
    where = f"services.{name}"
    services, networks, volumes = doc["services"], doc["networks"], doc["volumes"]
    assert isinstance(svc, dict), f"{where}: expected a mapping"
    assert set(svc) <= SERVICE_KEYS, f"{where}: unknown keys {set(svc) - SERVICE_KEYS}"
    assert "image" in svc or "build" in svc, f"{where}: needs image or build"
    if "build" in svc:
        build = svc["build"]
        assert isinstance(build, dict), f"{where}.build: expected a mapping"
        assert set(build) <= {"context", "dockerfile"}, f"{where}.build: {set(build)}"
        context = (path.parent / build["context"]).resolve()
        assert context == ROOT, f"{where}.build.context: {context}"
        assert (context / build.get("dockerfile", "Dockerfile")).is_file()
    cmd = svc["command"]
    assert isinstance(cmd, list) and all(isinstance(a, str) for a in cmd), (
        f"{where}.command: expected a list of strings (exec form), got {cmd!r}"
    )
    assert cmd[0] in PROGRAMS, f"{where}.command: runs {cmd[0]!r}, not one of {PROGRAMS}"
    if cmd[0] == "python":
        assert cmd[1] == "-m", f"{where}.command: python runs a module of the project (-m)"
        module = ROOT / (cmd[2].replace(".", "/") + ".py")
        assert module.is_file(), f"{where}.command: no module {cmd[2]} in the image"
    env = svc.get("environment", {})
    assert isinstance(env, dict), f"{where}.environment: expected a mapping"
    for k, v in env.items():
        assert isinstance(k, str) and isinstance(v, str), f"{where}.environment.{k}: {v!r}"
    if "network_mode" in svc:
        assert svc["network_mode"] == "none", f"{where}.network_mode: only none is used"
        assert "networks" not in svc, f"{where}: network_mode and networks exclude each other"
    else:
        nets = svc["networks"]
        assert isinstance(nets, list) and nets, f"{where}.networks: expected a list"
        for net in nets:
            assert net in networks, f"{where}.networks: {net!r} is not declared"
    for vol in svc.get("volumes", []):
        assert isinstance(vol, str) and vol.count(":") in (1, 2), f"{where}.volumes: {vol!r}"
        src, dst, *mode = vol.split(":")
        assert src in volumes, f"{where}.volumes: named volume {src!r} is not declared"
        assert dst.startswith("/"), f"{where}.volumes: {dst!r} is not absolute"
        assert mode in ([], ["ro"], ["rw"]), f"{where}.volumes: mode of {vol!r}"
    deps = svc.get("depends_on", [])
    assert isinstance(deps, (list, dict)), f"{where}.depends_on: a list or a mapping"
    if isinstance(deps, dict):
        for dep, spec in deps.items():
            assert isinstance(spec, dict) and set(spec) == {"condition"}, f"{where}: {spec!r}"
            assert spec["condition"] in CONDITIONS, f"{where}.depends_on.{dep}: {spec!r}"
    for dep, condition in depends_on(svc).items():
        assert dep in services and dep != name, f"{where}.depends_on: {dep!r}"
        if condition == "service_healthy":
            assert "healthcheck" in services[dep], f"{where}: {dep} has no healthcheck"
    if "healthcheck" in svc:
        hc = svc["healthcheck"]
        assert set(hc) <= HEALTHCHECK_KEYS, f"{where}.healthcheck: {set(hc) - HEALTHCHECK_KEYS}"
        test = hc["test"]
        assert isinstance(test, list) and test[0] == "CMD" and len(test) > 1, (
            f"{where}.healthcheck.test: expected [CMD, program, args...], got {test!r}"
        )
        for key in ("interval", "timeout", "start_period"):
            if key in hc:
                seconds(hc[key], f"{where}.healthcheck.{key}")
        assert isinstance(hc.get("retries", 3), int), f"{where}.healthcheck.retries"
    profiles = svc.get("profiles", [])
    assert isinstance(profiles, list) and all(isinstance(p, str) for p in profiles), where
    assert "0.0.0.0" not in " ".join(cmd), f"{where}: listen on the service's name"
    if cmd[0] == "swarm":
        assert "--no-multicast" in cmd or "--zenoh-config" in cmd, (
            f"{where}: multicast does not cross Docker networks (--no-multicast, or a config)"
        )


def validate(doc: dict, path: Path) -> None:
    """Everything `docker compose config` checks that these files use, and the demo's rules."""
    assert isinstance(doc, dict), "the compose file must be a mapping"
    assert set(doc) <= TOP_KEYS, f"unknown top-level keys: {set(doc) - TOP_KEYS}"
    services, networks, volumes = doc["services"], doc.get("networks"), doc.get("volumes")
    assert isinstance(services, dict) and services, "services must be a mapping"
    assert isinstance(networks, dict) and networks, "top-level networks must be a mapping"
    assert isinstance(volumes, dict) and volumes, "top-level volumes must be a mapping"
    for name, spec in {**networks, **volumes}.items():
        assert spec is None or isinstance(spec, dict), f"{name}: expected a mapping or nothing"
    for name, svc in services.items():
        _validate_service(name, svc, doc, path)
    start_order(services)  # no cycle
    listening: dict[str, str] = {}  # endpoint -> service
    host_ports: list[str] = []
    for name, svc in services.items():
        cmd = svc["command"]
        for port in svc.get("ports", []):
            host_ports.append(str(port).rsplit(":", 1)[0])
        for ep in flag_values(cmd, "--listen"):
            host, _port = endpoint_host_port(ep)
            assert host == name, f"services.{name}: listens on {ep}, not on its own name {name}"
            assert ep not in listening, f"services.{name}: {ep} also used by {listening.get(ep)}"
            listening[ep] = name
    assert len(host_ports) == len(set(host_ports)), f"host port conflict: {host_ports}"
    for name, svc in services.items():
        deps = depends_on(svc)
        for ep in flag_values(svc["command"], "--connect"):
            assert ep in listening, f"services.{name}: connects to {ep}, which nobody listens on"
            target = listening[ep]
            assert target in deps, f"services.{name}: depends on {target}"
        for config in flag_values(svc["command"], "--zenoh-config"):
            _validate_config_source(name, config, services)


def _validate_config_source(name: str, config: str, services: dict) -> None:
    """A --zenoh-config file lies in a read-only volume that a one-shot service the consumer
    waits for mounts at the same path: the paths that service wrote into it hold here too."""
    where = f"services.{name}"
    own = mounts(services[name])
    dst = next((d for d in own if config.startswith(d + "/")), None)
    assert dst is not None, f"{where}: --zenoh-config {config} is in none of its volumes"
    volume, read_only = own[dst]
    assert read_only, f"{where}: mount {volume} read-only (it holds a private key)"
    writers = [
        (n, dep)
        for n, dep in depends_on(services[name]).items()
        if dep == "service_completed_successfully"
        and mounts(services[n]).get(dst, ("",))[0] == volume
    ]
    assert writers, (
        f"{where}: {volume} is not written at {dst} by a one-shot service it waits for "
        "(depends_on: condition: service_completed_successfully)"
    )


def start_order(services: dict) -> list[str]:
    """Services in depends_on order (what compose starts first)."""
    order: list[str] = []
    while len(order) < len(services):
        ready = [
            n
            for n in sorted(services)
            if n not in order and all(d in order for d in depends_on(services[n]))
        ]
        assert ready, "depends_on has a cycle"
        order += ready
    return order


class ComposeRun:
    """The services of one compose document on a `NetLab`: ``up()``, then the processes."""

    def __init__(
        self,
        lab: NetLab,
        doc: dict,
        tmp: Path,
        *,
        subnet: str,
        profiles: Iterable[str] = (),
    ) -> None:
        self.lab, self.doc, self.tmp = lab, doc, tmp
        wanted = set(profiles)
        self.services = {
            n: s
            for n, s in doc["services"].items()
            if not s.get("profiles") or wanted & set(s["profiles"])
        }
        self.order = start_order(self.services)
        self.logs_dir = tmp / "logs"
        self.volumes = {v: tmp / "volumes" / v for v in doc["volumes"]}
        for path in self.volumes.values():
            path.mkdir(parents=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.hosts: dict[str, Host] = {}
        self._subnet = subnet
        self._addresses: dict[str, str] = {}
        self._next_address = 10

    # -- the network ---------------------------------------------------------------------
    def _address(self, name: str) -> str:
        if name not in self._addresses:
            self._addresses[name] = f"{self._subnet}.{self._next_address}"
            self._next_address += 1
        return self._addresses[name]

    def _networked(self) -> dict[str, list[str]]:
        return {n: s["networks"] for n, s in self.services.items() if "networks" in s}

    def build_network(self) -> None:
        for net in self.doc["networks"]:
            self.lab.bridge(net)
        networked = self._networked()
        for name in self.order:
            nets = networked.get(name, [])
            members = {
                n: self._address(n) for n in self.order if set(networked.get(n, [])) & set(nets)
            }
            legs = [(net, f"{self._address(name)}/24") for net in nets]
            self.hosts[name] = self.lab.host(name, legs, members)

    def guest(self, name: str, networks: Sequence[str]) -> Host:
        """A namespace that is no service, on the compose `networks`, resolving the services
        there: a stranger in the deployment's network (for tests of what it can do)."""
        networked = self._networked()
        members = {
            n: self._address(n) for n in self.order if set(networked.get(n, [])) & set(networks)
        }
        members[name] = self._address(name)
        legs = [(net, f"{members[name]}/24") for net in networks]
        return self.lab.host(name, legs, members)

    # -- the file system -------------------------------------------------------------------
    def host_path(self, service: str, container_path: str) -> Path | None:
        """Where `container_path` of `service` is here; None when no volume is involved."""
        own = mounts(self.services[service])
        under = [d for d in own if container_path == d or container_path.startswith(d + "/")]
        if under:
            dst = max(under, key=len)
            return self.volumes[own[dst][0]] / container_path[len(dst) :].lstrip("/")
        parent = container_path.rstrip("/") + "/"
        if any(d.startswith(parent) for d in own):
            root = self.tmp / "roots" / service
            for dst, (vol, _ro) in own.items():
                link = root / dst.lstrip("/")
                if not link.is_symlink():
                    link.parent.mkdir(parents=True, exist_ok=True)
                    link.symlink_to(self.volumes[vol], target_is_directory=True)
            return root / container_path.lstrip("/")
        return None

    def argv(self, service: str, cmd: Sequence[str]) -> list[str]:
        """`cmd` as it runs here: the image's programs are the venv's, volume paths mapped."""
        programs = {
            "swarm": [str(SWARM_BIN)]
            if SWARM_BIN.exists()
            else [sys.executable, "-m", "launcher.cli"],
            "python": [sys.executable],
        }
        out = list(programs.get(cmd[0], [cmd[0]]))
        for arg in cmd[1:]:
            mapped = self.host_path(service, arg) if arg.startswith("/") else None
            out.append(str(mapped) if mapped is not None else arg)
        return out

    # -- the services ------------------------------------------------------------------------
    def log(self, name: str) -> Path:
        return self.logs_dir / f"{name}.log"

    def all_logs(self) -> list[Path]:
        return [self.log(n) for n in self.order]

    def up(self, deadline_s: float = ONE_SHOT_WALL_S) -> None:
        """Network, then every service in depends_on order once its dependencies are ready."""
        self.build_network()
        for name in self.order:
            for dep, condition in depends_on(self.services[name]).items():
                self._wait_condition(dep, condition, deadline_s)
            svc = self.services[name]
            self.procs[name] = self.lab.popen(
                self.hosts[name],
                self.argv(name, svc["command"]),
                self.log(name),
                svc.get("environment"),
            )

    def _wait_condition(self, dep: str, condition: str, deadline_s: float) -> None:
        proc = self.procs[dep]
        if condition == "service_completed_successfully":
            code = wait_exit(proc, deadline_s, f"the one-shot {dep}", [self.log(dep)])
            assert code == 0, f"{dep} exited {code}\n{tails([self.log(dep)])}"
        elif condition == "service_healthy":
            self._wait_healthy(dep)
        else:
            assert proc.poll() is None or proc.returncode == 0, f"{dep} exited {proc.returncode}"

    def _wait_healthy(self, name: str) -> None:
        hc = self.services[name]["healthcheck"]
        interval = seconds(hc.get("interval", "30s"), f"{name}.healthcheck.interval")
        timeout = seconds(hc.get("timeout", "30s"), f"{name}.healthcheck.timeout")
        retries = hc.get("retries", 3)
        argv = ["ip", "netns", "exec", self.hosts[name].ns, *self.argv(name, hc["test"][1:])]
        for _attempt in range(retries):
            assert self.procs[name].poll() is None, (
                f"{name} exited {self.procs[name].returncode} before it was healthy\n"
                + tails([self.log(name)])
            )
            try:
                done = subprocess.run(argv, capture_output=True, timeout=timeout, cwd=ROOT)
                if done.returncode == 0:
                    return
            except subprocess.TimeoutExpired:
                pass
            time.sleep(interval)  # the healthcheck's own period, as Docker runs it
        raise AssertionError(
            f"{name} not healthy after {retries} checks\n{tails([self.log(name)])}"
        )

    def stop(self, names: Iterable[str]) -> dict[str, int | None]:
        """End `names` (SIGTERM, by the PIDs held); their exit codes."""
        return {n: self.lab.end(self.procs[n]) for n in names}
