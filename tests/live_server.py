"""``evplan serve`` in a subprocess on loopback, for the tests that need a real server."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 at the time of the call."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServeProcess:
    """``evplan serve --db DB`` on a free loopback port, ready once ``/healthz`` answers 200.

    Parameters
    ----------
    db : path
        Database location given to ``--db``.
    env : dict
        Environment of the server process.
    deadline_s : float
        How long to wait for ``/healthz`` before giving up [s].
    """

    def __init__(self, db: Path, env: dict, deadline_s: float = 60.0):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1"]
        cmd += ["--port", str(self.port), "--db", str(db), "--log-level", "warning"]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + deadline_s
        while True:
            if self.proc.poll() is not None:
                out = self.proc.stdout.read().decode(errors="replace")
                raise RuntimeError(f"evplan serve exited with {self.proc.returncode}:\n{out}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"evplan serve did not answer /healthz within {deadline_s:g} s")
            time.sleep(0.1)

    def stop(self) -> None:
        """End the server (terminate, then kill) and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.proc.stdout.close()
