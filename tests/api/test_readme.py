"""The README's "Dispatch over HTTP" shell examples, run as written against a real
``evplan serve`` on loopback (only the port is changed), with the files shipped in the
repository; every curl must succeed (``--fail-with-body``) and answer JSON, and every figure
the README shows after ``# ->`` must be in one of the answers, to the digits shown."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


def _dispatch_blocks() -> list[str]:
    text = README.read_text()
    start = text.index("### Dispatch over HTTP")
    end = text.index("\n### ", start + 10)
    return re.findall(r"```bash\n(.*?)```", text[start:end], flags=re.S)


def _claims(script: str) -> list[dict]:
    """The ``"key": value`` pairs (numbers, booleans) of every ``# -> {...}`` line."""
    out = []
    for line in re.findall(r"#\s*->\s*(\{.*)", script):
        pairs = re.findall(r'"(\w+)":\s*(-?\d+(?:\.\d+)?(?:e-?\d+)?|true|false)', line)
        if pairs:
            out.append({k: json.loads(v) if v in ("true", "false") else v for k, v in pairs})
    return out


def _matches(answer: dict, claim: dict) -> bool:
    """``answer`` has every value of ``claim``, numbers to the digits the claim shows."""
    for key, shown in claim.items():
        if key not in answer:
            return False
        if isinstance(shown, bool):
            if answer[key] is not shown:
                return False
            continue
        decimals = len(shown.split(".")[1]) if "." in shown else 0
        if not isinstance(answer[key], (int, float)) or isinstance(answer[key], bool):
            return False
        if abs(answer[key] - float(shown)) > 0.5 * 10.0**-decimals + 1e-12:
            return False
    return True


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    port = _free_port()
    cmd = [sys.executable, "-m", "api.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--db", str(tmp_path / "evplan.sqlite3"), "--api-key", "KEY", "--log-level", "warning"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    try:
        while True:
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("evplan serve did not start")
            time.sleep(0.05)
        yield port
    finally:
        proc.terminate()
        proc.wait(20)


def test_the_readme_shows_the_serve_command_and_shipped_files():
    blocks = _dispatch_blocks()
    assert blocks and blocks[0].lstrip().startswith("evplan serve")
    for name in re.findall(r"@([\w./-]+\.(?:csv|json))", "".join(blocks)):
        if name != "trace.json":  # written by the example itself
            assert (ROOT / name).is_file(), name


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_readme_dispatch_examples_run_as_written(server, tmp_path):
    script = "\n".join(_dispatch_blocks())
    lines = [ln for ln in script.splitlines() if not ln.lstrip().startswith("evplan serve")]
    script = "\n".join(lines).replace("localhost:8000", f"127.0.0.1:{server}")
    # every curl must succeed, and its answer goes on its own line to be checked
    head = 'set -euo pipefail\ncurl() { command curl --fail-with-body "$@"; echo; }\n'
    script = head + script
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    # run where the files the examples write (trace.json) do not land in the checkout
    for name in ("examples", "scenarios"):
        (tmp_path / name).symlink_to(ROOT / name)
    run = subprocess.run(
        ["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    answers = [json.loads(line) for line in run.stdout.splitlines() if line.strip()]
    assert len(answers) >= 10
    route = next(a for a in answers if "feasible" in a)
    assert route["feasible"] is True and route["charging_stops"]  # detours to the shed charger
    estimates = [a for a in answers if "average_power_w" in a]
    assert len(estimates) == 2 and all(a["energy_wh"] > 0 for a in estimates)
    calibration = next(a for a in answers if a.get("method") == "means")
    assert set(calibration["Kt"]) == {"yard", "farm_track", "paddock"}
    assert any(a.get("status") == "ok" and a.get("version") for a in answers)
    # every figure shown after "# ->" is what the service answered
    claims = _claims(script)
    assert len(claims) >= 3
    for claim in claims:
        assert any(_matches(a, claim) for a in answers), (claim, answers)
    _check_learned_route(answers)


def _check_learned_route(answers: list[dict]) -> None:
    """The observations of examples/traversals.json reach the route on farm_geo: its energy
    is the library's with the same observations, and not the model's alone."""
    import planner
    from energy_model.trace import Trace
    from planner.observations import ObservationStore, observations_from_trace

    body = json.loads((ROOT / "examples" / "traversals.json").read_text())
    recorded = next(a for a in answers if a.get("network_id") == "farm_geo" and "traversals" in a)
    assert recorded["traversals"] == 7 * len(body["traces"]) and recorded["edges_updated"] == 7
    stored = next(a for a in answers if a.get("network_id") == "farm_geo" and "records" in a)
    assert sum(r["count"] for r in stored["records"]) == recorded["traversals"]
    route = [a for a in answers if "feasible" in a][-1]
    net = planner.load_network(ROOT / "examples" / "farm_geodetic.json")
    vehicle = json.loads((ROOT / "examples" / "tractor.json").read_text())
    obs = ObservationStore()
    for t in body["traces"]:
        trace = Trace(t["time_s"], t["lat_deg"], t["lon_deg"])
        obs.record_many(observations_from_trace(net, trace, vehicle, body["payload_kg"]))
    query = {"vehicle": vehicle, "origin": "home_paddock", "destination": "far_paddock"}
    query |= {"objective": "energy", "payload_kg": body["payload_kg"]}
    learned = planner.plan(query, net, observations=obs)
    model = planner.plan(query, net)
    assert route["feasible"] and route["path"] == learned.path
    assert route["energy_wh"] == pytest.approx(learned.energy_wh, rel=1e-9)
    assert abs(route["energy_wh"] - model.energy_wh) > 1.0  # the observations moved it
    shown = re.search(r"([\d.]+) Wh here against ([\d.]+) from the model alone", README.read_text())
    assert shown, "the README states the learned and the model energy of the farm_geo route"
    assert (float(shown[1]), float(shown[2])) == (
        round(learned.energy_wh, 1),
        round(model.energy_wh, 1),
    )
