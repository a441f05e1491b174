"""A real API server in a child process on loopback, for the tests and the load benchmark.

The same entry point as `duet api` (`python -m server.cli api`), so what is tested is what ships:
uvicorn, worker processes, signals, restarts. Needs httpx (the `test` extra).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_pids(pid: int) -> list[int]:
    """Direct children of `pid` (Linux /proc), e.g. a server's worker processes."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def worker_pids(server_pid: int) -> list[int]:
    """The server's worker processes (not multiprocessing's resource tracker, also a child)."""
    out = []
    for pid in child_pids(server_pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(pid)
    return out


def pid_alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited


class ApiProcess:
    """`duet api` on 127.0.0.1:<free port>; stdout/stderr go to `log_path`."""

    def __init__(
        self,
        data_dir: Path,
        *,
        token: str | None = None,
        workers: int | None = 1,
        queue_size: int | None = None,
        env: dict[str, str] | None = None,
        log_path: Path | None = None,
        extra_args: list[str] | None = None,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.token = token
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        args = [
            sys.executable,
            "-m",
            "server.cli",
            "api",
            "--host",
            "127.0.0.1",
            "--api-port",
            str(self.port),
            "--data-dir",
            str(self.data_dir),
        ]
        if workers is not None:  # None: the server's default (cores − 1)
            args += ["--workers", str(workers)]
        if queue_size is not None:
            args += ["--queue-size", str(queue_size)]
        args += extra_args or []
        child_env = {**os.environ, **(env or {})}
        child_env.pop("DUET_API_TOKEN", None)
        if token:
            child_env["DUET_API_TOKEN"] = token  # exercises the env route for the token
        self.log_path = log_path or self.data_dir.with_suffix(".log")
        self._log = open(self.log_path, "ab")  # open as long as the process runs
        self.proc = subprocess.Popen(
            args, cwd=REPO, env=child_env, stdout=self._log, stderr=subprocess.STDOUT
        )

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def client(self, timeout: float = 10.0) -> httpx.Client:
        # trust_env=False: never route loopback traffic through a proxy from the environment
        return httpx.Client(
            base_url=self.url, headers=self.headers, timeout=timeout, trust_env=False
        )

    def wait_healthy(self, timeout: float = 30.0) -> ApiProcess:
        deadline = time.monotonic() + timeout
        with httpx.Client(base_url=self.url, timeout=1.0, trust_env=False) as c:
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"API server exited ({self.proc.returncode}): {self.log()}")
                try:
                    if c.get("/health").status_code == 200:
                        return self
                except httpx.HTTPError:
                    pass
                time.sleep(0.1)
        raise TimeoutError(f"API server not healthy after {timeout} s: {self.log()}")

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")[-4000:]

    def kill(self) -> None:
        """SIGKILL: no shutdown code runs (what a crash or OOM kill looks like)."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._log.close()

    def stop(self, timeout: float = 15.0) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._log.close()
