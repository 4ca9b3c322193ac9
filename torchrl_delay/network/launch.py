"""Starting a plant and a proxy on the loopback interface: as processes, or as threads.

The demo and the fault tests start them as processes (``python -m ...``), the way a user
runs them on two machines; the deterministic tests as threads of the test process, which
start in milliseconds.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from torchrl_delay.network.plant import Plant, PlantConfig
from torchrl_delay.network.proxy import DelayProxy, ProxyConfig
from torchrl_delay.network.sockets import LOOPBACK, free_port

__all__ = ["LocalLink", "ThreadLink", "spawn", "start_child"]


#: lines of each of a child's streams kept after it started (for an error report)
TAIL_LINES = 200


def spawn(module: str, args: Sequence[str], timeout: float = 120.0) -> subprocess.Popen:
    """``python -m torchrl_delay.network.<module> args``, once it has bound its socket."""
    return start_child([sys.executable, "-m", f"torchrl_delay.network.{module}",
                        *map(str, args)], module, timeout)


def start_child(command: Sequence[str], name: str, timeout: float) -> subprocess.Popen:
    """Starts ``command``, waits for its first stdout line (a JSON object: it is ready), then
    drains both of its pipes for as long as it lives, so that a chatty child never blocks on
    a full pipe; the last `TAIL_LINES` lines of each are on ``process.tail``."""
    process = subprocess.Popen(list(command), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    process.tail = {"stdout": deque(maxlen=TAIL_LINES), "stderr": deque(maxlen=TAIL_LINES)}
    ready: list[str] = []
    reader = threading.Thread(target=lambda: ready.append(process.stdout.readline()),
                              daemon=True)
    reader.start()
    reader.join(timeout)
    if not ready or not ready[0].startswith("{"):
        process.kill()
        error = process.stderr.read()[-2000:]
        raise RuntimeError(f"{name} did not start within {timeout} s: {error}")
    process.tail["stdout"].append(ready[0])
    for stream in ("stdout", "stderr"):
        threading.Thread(target=_drain, args=(getattr(process, stream), process.tail[stream]),
                         daemon=True).start()
    return process


def _drain(pipe, tail: deque) -> None:
    for line in pipe:
        tail.append(line)
    pipe.close()


@dataclass
class LocalLink:
    """A plant and a proxy on loopback, and the address a
    [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv] binds.

    ``plant_args`` / ``proxy_args`` are the command-line options of each module (``--env``,
    ``--state-delay``, ...) beyond the addresses, which this class picks (free ports).
    """

    plant_args: list[str]
    proxy_args: list[str] = field(default_factory=list)
    use_proxy: bool = True
    host: str = LOOPBACK

    def __post_init__(self):
        self.agent_port = free_port(self.host)
        self.plant_port = free_port(self.host)
        self.proxy_port = free_port(self.host) if self.use_proxy else None
        self.processes: dict[str, subprocess.Popen] = {}

    @property
    def link(self) -> tuple[str, int]:
        """Where the agent sends: the proxy, or the plant where there is none."""
        return self.host, self.proxy_port if self.use_proxy else self.plant_port

    def _plant_command(self) -> list[str]:
        return ["--host", self.host, "--port", self.plant_port, "--to",
                f"{self.host}:{self.link[1] if self.use_proxy else self.agent_port}",
                *self.plant_args]

    def _proxy_command(self) -> list[str]:
        return ["--host", self.host, "--port", self.proxy_port,
                "--plant", f"{self.host}:{self.plant_port}",
                "--agent", f"{self.host}:{self.agent_port}", *self.proxy_args]

    def start(self) -> LocalLink:
        if self.use_proxy:
            self.start_proxy()
        self.processes["plant"] = spawn("plant", self._plant_command())
        return self

    def start_proxy(self) -> None:
        self.processes["proxy"] = spawn("proxy", self._proxy_command())

    def kill(self, name: str) -> None:
        process = self.processes.pop(name)
        process.kill()
        process.wait(10)

    def stop(self) -> None:
        for name in list(self.processes):
            process = self.processes.pop(name)
            process.terminate()
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()

    def __enter__(self) -> LocalLink:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class ThreadLink:
    """A plant and (optionally) a proxy as threads of this process; ``stop()`` ends both."""

    def __init__(self, plant: PlantConfig, proxy: ProxyConfig | None = None,
                 host: str = LOOPBACK):
        self.agent_port = free_port(host)
        self.proxy = None
        if proxy is not None:
            proxy.agent = (host, self.agent_port)
            self.proxy = DelayProxy(proxy)
            plant.to = (host, self.proxy.port)
        else:
            plant.to = (host, self.agent_port)
        self.plant = Plant(plant)
        if self.proxy is not None:
            self.proxy.config.plant = (host, self.plant.port)
        self.link = (host, self.proxy.port if self.proxy is not None else self.plant.port)
        self.results: dict[str, dict] = {}
        self.threads = [threading.Thread(target=self._run, args=(name, part), daemon=True)
                        for name, part in (("plant", self.plant), ("proxy", self.proxy))
                        if part is not None]
        for thread in self.threads:
            thread.start()

    def _run(self, name, part) -> None:
        self.results[name] = part.run()

    def stop(self) -> dict[str, dict]:
        """Stops both, closes their sockets; their summaries by name."""
        for part in (self.plant, self.proxy):
            if part is not None:
                part.stop()
        for thread in self.threads:
            thread.join(10)
        for part in (self.plant, self.proxy):
            if part is not None:
                part.close()
        return self.results
