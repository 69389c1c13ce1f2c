"""``evplan serve`` in a subprocess on loopback, for the tests that need a real server."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 at the time of the call."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_env(**settings: str) -> dict:
    """This process's environment without its ``EVPLAN_*`` settings, plus ``settings``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("EVPLAN_")}
    return {**env, **settings}


def child_pids(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def is_alive(pid: int) -> bool:
    """Whether ``pid`` runs (exists and is not a zombie; from /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


class ServeProcess:
    """``evplan serve --db DB`` on a free loopback port, ready once ``/healthz`` answers 200.

    The server's output goes to a temporary file (a pipe nobody reads could fill and stall
    it); it is shown when the server exits before it answers.

    Parameters
    ----------
    db : path or str
        Database given to ``--db``: a SQLite file or a PostgreSQL URL.
    env : dict, optional
        Environment of the server process; :func:`server_env` without it.
    deadline_s : float
        How long to wait for ``/healthz`` before giving up [s].
    args : sequence of str
        More ``evplan serve`` options (``--workers 2``, ``--no-access-log``).
    """

    def __init__(self, db, env: dict | None = None, deadline_s: float = 60.0, args=()):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1"]
        cmd += ["--port", str(self.port), "--db", str(db), "--log-level", "warning", *args]
        self._output = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            env=server_env() if env is None else env,
            stdout=self._output,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + deadline_s
        while True:
            if self.proc.poll() is not None:
                out = self.output()
                self._output.close()
                raise RuntimeError(f"evplan serve exited with {self.proc.returncode}:\n{out}")
            try:
                if httpx.get(self.url + "/healthz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"evplan serve did not answer /healthz within {deadline_s:g} s")
            time.sleep(0.05)

    def output(self) -> str:
        """What the server has written so far."""
        self._output.flush()
        self._output.seek(0)
        return self._output.read().decode(errors="replace")

    def kill(self) -> None:
        """``kill -9``: no shutdown of any kind."""
        self.proc.kill()
        self.proc.wait(10)

    def stop(self) -> None:
        """End the server (terminate, then kill) and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._output.close()
