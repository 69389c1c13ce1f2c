"""The README's examples beyond "Dispatch over HTTP", run as written with the files shipped
in the repository: the ```python block, the command-line, what-if and fleet-scale shell
blocks, the abridged scenario file and the network format.

They run in a temporary directory where ``examples/`` and ``scenarios/`` are links to the
checkout, so that what they write (``mine_results/``, ``trips.parquet``, ...) does not land
in it; the ``evplan`` lines run in this process (``api.cli.main`` on the same argv, which
saves an interpreter start and the imports per line), ``curl`` in bash against a real
``evplan serve``, the Python block through ``exec``. A ``# -> ...`` line after a command is
what the command prints: in the Python block each printed line must equal it (up to the
parenthesised remark), in a shell block every ``name value`` pair must be a line of the
output and every other number shown must be one of the output's numbers, to the digits
shown.

Not run here: the Quick start (the install, ``evplan reproduce`` at about 35 s, and the test
suite itself), "Dispatch over HTTP" (``tests/api/test_readme.py``), "PostgreSQL" (needs
Debian's PostgreSQL binaries and a user other than root; ``tests/api/test_store.py`` and
``tests/api/test_postgres_*.py`` start their own server) and "A cluster of your own" (a
scheduler on other machines and storage every node mounts).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pyarrow.parquet as pq
import pytest

from api.cli import main
from tests.live_server import ServeProcess

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
NUMBER = r"\d+(?::\d+)+|-?\d+(?:\.\d+)?(?:e[-+]?\d+)?"


def _section(title: str) -> str:
    text = README.read_text()
    start = text.index(f"### {title}\n")
    ends = [i for i in (text.find("\n### ", start + 5), text.find("\n## ", start + 5)) if i > 0]
    return text[start : min(ends)]


def _blocks(title: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", _section(title), flags=re.S)


def _commands(block: str) -> list[tuple[str, list[str]]]:
    """``(command, claims)`` per command of a shell block; claims are its ``# ->`` lines."""
    out: list[tuple[str, list[str]]] = []
    pending = ""
    for line in block.splitlines():
        stripped = line.strip()
        if not pending and stripped.startswith("#"):
            claim = re.match(r"#\s*->\s*(.*)", stripped)
            if claim and out:
                out[-1][1].append(claim[1])
            continue
        if not stripped:
            continue
        pending += line + "\n"
        if not line.rstrip().endswith("\\"):
            out.append((pending, []))
            pending = ""
    return out


def _numbers(text: str) -> list[str]:
    return re.findall(NUMBER, text)


def _same_number(shown: str, printed: str) -> bool:
    if ":" in shown or ":" in printed:
        return shown == printed
    decimals = len(shown.split(".")[1]) if "." in shown and "e" not in shown else 0
    return abs(float(printed) - float(shown)) <= 0.5 * 10.0**-decimals * (1 + 1e-9)


def _check_claim(claim: str, output: str) -> None:
    """Every ``name value`` item of ``claim`` is an output line, every other number shown is
    one the output printed (to the digits shown)."""
    lines = {ln.split()[0]: ln.split()[1:] for ln in output.splitlines() if len(ln.split()) > 1}
    printed = _numbers(output)
    for item in claim.split(","):
        pair = re.fullmatch(rf"\s*(\w+) ({NUMBER})\s*", item)
        if pair and pair[1] in lines:
            values = lines[pair[1]]
            assert values and _same_number(pair[2], values[0]), (pair[0], output)
            continue
        for shown in _numbers(item):
            assert any(_same_number(shown, p) for p in printed), (shown, claim, output)


@pytest.fixture
def workdir(tmp_path):
    for name in ("examples", "scenarios"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def _env(**extra) -> dict:
    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    return {**os.environ, "PATH": path, **extra}


def _run(command: str, cwd: Path, env: dict) -> str:
    run = subprocess.run(
        ["bash", "-c", "set -euo pipefail\n" + command],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, (command, run.stdout[-2000:], run.stderr[-2000:])
    return run.stdout


def _evplan(command: str, capsys) -> str:
    """Run an ``evplan ...`` line of the README in this process (``api.cli.main`` on the
    same argv, in the current directory): exit status 0, and what it printed."""
    argv = shlex.split(command.replace("\\\n", " "), comments=True)
    assert argv[0] == "evplan", command
    capsys.readouterr()
    status = main(argv[1:])
    out, err = capsys.readouterr()
    assert status == 0, (command, out[-2000:], err[-2000:])
    return out


# ------------------------------------------------------------------ Python


def test_the_python_example_prints_what_the_readme_shows(workdir, capsys, monkeypatch):
    (code,) = _blocks("From Python", "python")
    shown = [re.split(r"\s{2,}\(", c)[0].strip() for c in re.findall(r"#\s*->\s*(.*)", code)]
    assert len(shown) == code.count("print(") == 2
    monkeypatch.chdir(workdir)
    capsys.readouterr()
    exec(compile(code, "README.md (From Python)", "exec"), {"__name__": "__main__"})
    assert capsys.readouterr().out.splitlines() == shown


# ------------------------------------------------------------------ command line


def test_the_command_line_examples_run_as_written(workdir, capsys, monkeypatch):
    (block,) = _blocks("From the command line", "bash")
    commands = _commands(block)
    assert len(commands) >= 3 and all(c.startswith("evplan ") for c, _ in commands)
    monkeypatch.chdir(workdir)
    for command, claims in commands:
        output = _evplan(command, capsys)
        for claim in claims:
            _check_claim(claim, output)
        if "--json" in command:
            answer = json.loads(output)
            assert answer["feasible"] is True and answer["charging_stops"]
    assert sum(len(c) for _, c in commands) >= 2


def test_the_scenario_example_runs_and_its_file_is_the_shipped_one(workdir, capsys, monkeypatch):
    (toml,) = _blocks("A what-if range study", "toml")
    source = toml.splitlines()[0].lstrip("# ").split()[0]
    shipped = {ln.split("#")[0].strip() for ln in (ROOT / source).read_text().splitlines()}
    for line in toml.splitlines():
        content = line.split("#")[0].strip()
        assert not content or content in shipped, f"{source} has no line {content!r}"
    (block,) = _blocks("A what-if range study", "bash")
    ((command, _),) = _commands(block)
    monkeypatch.chdir(workdir)
    _evplan(command, capsys)
    out = workdir / command.split("--out")[1].split()[0]
    rows = list(csv.DictReader((out / "results.csv").open()))
    soc = re.search(r"^soc_initial = \[(.*)\]", toml, flags=re.M)[1].split(",")
    payload = re.search(r"^values = \[(.*)\]", toml, flags=re.M)[1].split(",")
    # the two loaded queries sweep payload x SoC, the empty return SoC alone
    assert len(rows) == 2 * len(soc) * len(payload) + len(soc)
    assert (out / "results.json").is_file() and list(out.glob("*.png"))
    assert any(r["feasible"] == "True" for r in rows)


# ------------------------------------------------------------------ fleet scale


@pytest.fixture
def server(tmp_path):
    serve = ServeProcess(tmp_path / "evplan.sqlite3", _env(EVPLAN_API_KEY="KEY"))
    try:
        yield serve
    finally:
        serve.stop()


@pytest.fixture
def scheduler(monkeypatch):
    """One local cluster (one single-threaded worker) for every command of the block, through
    ``DASK_SCHEDULER_ADDRESS`` as the README offers, instead of one cluster a command."""
    from energy_model.cluster import dask_client

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    with dask_client(n_workers=1) as client:
        yield client.scheduler.address


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_fleet_examples_run_as_written(workdir, server, scheduler, capsys, monkeypatch):
    (block,) = _blocks("Fleet scale", "bash")[:1]
    commands = _commands(block)
    headers = {"X-API-Key": "KEY"}
    # the network the Dispatch over HTTP example stored
    network = json.loads((ROOT / "examples" / "farm_geodetic.json").read_text())
    httpx.put(
        f"{server.url}/v1/networks/farm_geo", json=network, headers=headers
    ).raise_for_status()
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", scheduler)
    monkeypatch.chdir(workdir)
    for command, claims in commands:
        if command.startswith("curl"):
            command = command.replace("localhost:8000", f"127.0.0.1:{server.port}")
            command = command.replace("curl -s", "curl -s --fail-with-body", 1)
            output = _run(command, workdir, _env())
        else:
            output = _evplan(command, capsys)
        for claim in claims:
            _check_claim(claim, output)
    assert sum(len(c) for _, c in commands) >= 2
    table = pq.read_table(workdir / "trips.parquet")
    prose = _section("Fleet scale").split("writes one row per trip:")[1].split("(a file")[0]
    assert table.column_names == re.findall(r"`(\w+)`", prose)  # the columns the README lists
    for trips in table.to_pylist():
        assert trips["error"] in (None, "") and trips["energy_wh"] > 0, trips
    answers = [json.loads(ln) for ln in (workdir / "answers.jsonl").read_text().splitlines()]
    queries = (ROOT / "examples" / "shift.jsonl").read_text().splitlines()
    assert [a["id"] for a in answers] == [json.loads(q)["id"] for q in queries]
    assert all(a["feasible"] for a in answers)
    stored = httpx.get(f"{server.url}/v1/networks/farm_geo/observations").json()
    assert sum(r["count"] for r in stored["records"]) == 21  # the 3 drives x 7 edges of obs.json
    assert list((workdir / "farm_results").glob("*.csv"))


# ------------------------------------------------------------------ formats


def test_the_network_format_example_loads():
    import planner

    (block,) = re.findall(r"```json\n(.*?)```", README.read_text(), flags=re.S)
    net = planner.load_network(json.loads(block))
    assert list(net.node_ids) == ["a", "b"] and len(net.edge_keys) == 1
    # b is 500 m east of a, as the edge's length says
    xy = [(net.graph.nodes[k]["x_m"], net.graph.nodes[k]["y_m"]) for k in ("a", "b")]
    assert abs(abs(xy[1][0] - xy[0][0]) - 500.0) < 2.0 and abs(xy[1][1] - xy[0][1]) < 1.0


def test_the_shipped_example_files_are_those_their_generator_writes(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_geodetic", ROOT / "examples" / "make_geodetic.py"
    )
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    generator.main(tmp_path)
    written = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert len(written) >= 7
    for path in written:
        shipped = ROOT / "examples" / path.relative_to(tmp_path)
        if path.suffix == ".parquet":  # the bytes depend on the pyarrow version, not the rows
            assert pq.read_table(path).equals(pq.read_table(shipped)), shipped.name
        else:
            assert path.read_bytes() == shipped.read_bytes(), shipped.name


def test_the_commands_table_names_only_existing_options(capsys):
    text = README.read_text()
    table = text[text.index("## Commands") : text.index("## Examples")]
    usages = re.findall(r"`(evplan [^`]+)`", table)
    assert len(usages) >= 12
    for usage in usages:
        words = usage.split()[1:]
        sub = [w for w in words[:2] if re.fullmatch(r"[a-z][a-z-]*", w)]
        with pytest.raises(SystemExit) as exit_:
            main([*sub, "--help"])
        assert exit_.value.code == 0, usage
        helptext = capsys.readouterr().out
        for option in re.findall(r"--[a-z][\w-]*", usage):
            assert re.search(rf"{option}\b", helptext), (usage, option)


def test_the_environment_variables_the_readme_names_are_settings():
    from api.core.config import Settings

    names = {Settings.environment_name(field) for field in Settings.model_fields}
    named = set(re.findall(r"EVPLAN_[A-Z_]+", README.read_text())) - {"EVPLAN_SHARED"}
    assert named and named <= names, named - names
