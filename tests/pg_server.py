"""A throw-away PostgreSQL server for the tests and benchmarks, from the machine's own binaries.

:class:`PgServer` runs ``initdb`` into a fresh temporary folder and ``pg_ctl start`` with the
server listening on 127.0.0.1 at a free port (and on a Unix socket in that folder), trust
authentication for the one role ``evplan``; :meth:`PgServer.stop` stops it (fast shutdown,
then immediate) and removes the folder. The binaries are looked for on ``PATH`` and in
Debian's versioned folders ``/usr/lib/postgresql/*/bin`` (or ``$EVPLAN_PG_BIN``). PostgreSQL
refuses to run as root: under root the server runs as the ``postgres`` system user, which
owns the folder.

Fixtures (imported by ``tests/api/conftest.py``):

- ``pg_server`` (session): one server for the whole run, stopped at the end whatever the
  outcome (also at interpreter exit, should the fixture's finaliser not run);
- ``pg_url``: a fresh, empty database on it for each test.

Without any server binary the tests that need PostgreSQL are skipped, unless
``EVPLAN_REQUIRE_POSTGRES=1`` (set by ``.ci/run``), when they fail instead.
"""

from __future__ import annotations

import atexit
import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest

from tests.live_server import free_port

__all__ = ["PgServer", "find_bin_dir", "pg_server", "pg_url", "require_postgres"]

ROLE = "evplan"


def find_bin_dir() -> Path | None:
    """The folder with ``initdb``, ``pg_ctl`` and ``postgres``, or ``None``."""
    candidates = []
    env = os.environ.get("EVPLAN_PG_BIN")
    if env:
        candidates.append(Path(env))
    found = shutil.which("pg_ctl")
    if found:
        candidates.append(Path(found).resolve().parent)
    versions = glob.glob("/usr/lib/postgresql/*/bin")
    versions.sort(key=lambda p: int(Path(p).parent.name) if Path(p).parent.name.isdigit() else 0)
    candidates += [Path(p) for p in reversed(versions)]
    for folder in candidates:
        if all((folder / name).exists() for name in ("initdb", "pg_ctl", "postgres")):
            return folder
    return None


def require_postgres() -> bool:
    """Whether a missing server must fail the tests (``EVPLAN_REQUIRE_POSTGRES=1``)."""
    return os.environ.get("EVPLAN_REQUIRE_POSTGRES", "") not in ("", "0", "false")


class PgServer:
    """One PostgreSQL cluster in a temporary folder (module docstring).

    Parameters
    ----------
    bin_dir : pathlib.Path
        Folder of the server binaries.
    fsync : bool
        Keep PostgreSQL's durable commits (the default); ``False`` for speed where a crash of
        the machine is not under test.

    Attributes
    ----------
    port : int
        TCP port on 127.0.0.1.
    folder : pathlib.Path
        Temporary folder: ``data/`` (the cluster), the Unix socket and ``server.log``.
    """

    def __init__(self, bin_dir: Path, *, fsync: bool = True):
        self.bin_dir = Path(bin_dir)
        self.fsync = fsync
        self.port = free_port()
        self.folder = Path(tempfile.mkdtemp(prefix="evplan-pg-"))
        self.data = self.folder / "data"
        self.log = self.folder / "server.log"
        self._user = None
        if os.geteuid() == 0:
            try:
                entry = pwd.getpwnam("postgres")
            except KeyError:
                raise RuntimeError(
                    "running as root, but there is no 'postgres' user to run the server as"
                ) from None
            self._user = "postgres"
            os.chown(self.folder, entry.pw_uid, entry.pw_gid)
        self.running = False
        atexit.register(self.stop)

    def _run(self, *args: str, timeout: float = 120, check: bool = True):
        return subprocess.run(
            [str(self.bin_dir / args[0]), *args[1:]],
            user=self._user,
            cwd=self.folder,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=check,
        )

    def start(self) -> PgServer:
        """``initdb`` (first time only) and ``pg_ctl start``; returns when it accepts
        connections."""
        if not self.data.exists():
            try:
                self._run(
                    "initdb",
                    "-D",
                    str(self.data),
                    "-U",
                    ROLE,
                    "--auth=trust",
                    "--encoding=UTF8",
                    "--locale=C",
                    "--no-sync",
                )
            except subprocess.CalledProcessError as exc:
                raise RuntimeError(f"initdb failed:\n{exc.stdout}\n{exc.stderr}") from None
        opts = (
            f"-c listen_addresses=127.0.0.1 -c port={self.port} "
            f"-c unix_socket_directories={self.folder} -c max_connections=100 "
            f"-c fsync={'on' if self.fsync else 'off'} "
            f"-c synchronous_commit={'on' if self.fsync else 'off'}"
        )
        done = self._run(
            "pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", opts, "-w", "-t", "60",
            "start", check=False,
        )  # fmt: skip
        if done.returncode != 0:
            log = self.log.read_text(errors="replace") if self.log.exists() else ""
            raise RuntimeError(f"pg_ctl start failed:\n{done.stdout}\n{done.stderr}\n{log}")
        self.running = True
        self._wait_ready(60)
        return self

    def _wait_ready(self, timeout_s: float) -> None:
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with psycopg.connect(self.url("postgres"), connect_timeout=2):
                    return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def stop(self, mode: str = "fast", *, remove: bool = True) -> None:
        """Stop the server (``pg_ctl stop -m fast``, then ``immediate``); remove the folder
        unless ``remove=False`` (to start it again)."""
        if self.running:
            done = self._run(
                "pg_ctl", "-D", str(self.data), "-m", mode, "-w", "-t", "30", "stop", check=False
            )
            if done.returncode != 0 and mode != "immediate":
                self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "stop", check=False)
            self.running = False
        if remove and self.folder.exists():
            shutil.rmtree(self.folder, ignore_errors=True)

    def url(self, database: str) -> str:
        """``postgresql://evplan@127.0.0.1:PORT/DATABASE``."""
        return f"postgresql://{ROLE}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str | None = None) -> str:
        """A new empty database; its URL."""
        import psycopg

        name = name or f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        """Drop a database made by :meth:`create_database` (its connections ended first)."""
        import psycopg

        name = url.rsplit("/", 1)[1]
        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def __enter__(self) -> PgServer:
        try:
            return self.start()
        except BaseException:
            self.stop(mode="immediate")
            raise

    def __exit__(self, *exc) -> None:
        self.stop()


def server_or_skip(**options) -> PgServer:
    """A started :class:`PgServer`; skip (or fail under ``EVPLAN_REQUIRE_POSTGRES``) when the
    machine has no PostgreSQL server binaries."""
    bin_dir = find_bin_dir()
    if bin_dir is None:
        msg = "no PostgreSQL server binaries (initdb, pg_ctl) on this machine"
        if require_postgres():
            pytest.fail(f"{msg}, and EVPLAN_REQUIRE_POSTGRES is set")
        pytest.skip(msg)
    server = PgServer(bin_dir, **options)
    return server.__enter__()


@pytest.fixture(scope="session")
def pg_server():
    """One PostgreSQL server for the test session, stopped at the end."""
    server = server_or_skip()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def pg_url(pg_server):
    """URL of a fresh empty database, dropped after the test."""
    url = pg_server.create_database()
    try:
        yield url
    finally:
        try:
            pg_server.drop_database(url)
        except Exception:  # the server may have been stopped by the test itself
            pass
