"""The command line as a program reads it: ``--json`` errors are one JSON object on stdout
with exit 2, and a reader that goes away (``evplan route ... | head -1``) ends the command
without a traceback."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from api.cli import main
from tests.api.test_cli_route import NETWORK, _query


@pytest.fixture
def files(tmp_path):
    net = tmp_path / "net.json"
    net.write_text(json.dumps(NETWORK))
    return tmp_path, net


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"origin": "nowhere"}, "nowhere"),
        ({"payload_kg": -1.0}, "payload_kg"),
        ({"battery": {"capacity_wh": float("nan"), "soc_initial": 0.5}}, "capacity_wh"),
    ],
)
def test_json_errors_are_json_with_exit_2(files, capsys, change, needle):
    tmp, net = files
    q = tmp / "q.json"
    q.write_text(json.dumps(_query(**change)))
    assert main(["route", str(q), "--network", str(net), "--json"]) == 2
    out = capsys.readouterr()
    body = json.loads(out.out)  # one JSON object, nothing else on stdout
    assert body["exit_code"] == 2 and body["command"] == "route"
    assert needle in body["error"]
    assert "Traceback" not in out.err and needle in out.err


def test_errors_without_json_stay_text(files, capsys):
    tmp, net = files
    q = tmp / "q.json"
    q.write_text(json.dumps(_query(origin="nowhere")))
    assert main(["route", str(q), "--network", str(net)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "nowhere" in out.err


def test_a_closed_pipe_ends_without_a_traceback(files):
    tmp, net = files
    q = tmp / "q.json"
    q.write_text(json.dumps(_query()))
    proc = subprocess.Popen(
        [sys.executable, "-m", "api.cli", "route", str(q), "--network", str(net)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the answer is written
    err = proc.stderr.read().decode()
    rc = proc.wait(120)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert rc == 1
