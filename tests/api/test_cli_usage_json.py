"""Usage errors of ``evplan`` follow the ``--json`` contract (one JSON object on stdout, exit
2, the usage and message on stderr), and a directory given for a file is called a directory."""

from __future__ import annotations

import json

import pytest

from api.cli import main
from tests.api.test_cli_route import NETWORK, VEHICLE, _query


@pytest.fixture
def files(tmp_path):
    (tmp_path / "net.json").write_text(json.dumps(NETWORK))
    (tmp_path / "vehicle.json").write_text(json.dumps(VEHICLE))
    (tmp_path / "q.json").write_text(json.dumps(_query()))
    (tmp_path / "inline.json").write_text(json.dumps({**_query(), "network": "folder"}))
    (tmp_path / "qs.jsonl").write_text(json.dumps(_query()) + "\n")
    (tmp_path / "folder").mkdir()
    return tmp_path


def _json_error(capsys) -> tuple[dict, str]:
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert len(lines) == 1, out.out  # one JSON object, nothing else on stdout
    body = json.loads(lines[0])
    assert set(body) == {"error", "command", "exit_code"} and body["exit_code"] == 2
    return body, out.err


@pytest.mark.parametrize(
    "argv, command, needle",
    [
        (["route", "--json"], "route", "the following arguments are required: QUERY.json"),
        (["route", "{q}", "--json", "--bogus"], "route", "unrecognized arguments: --bogus"),
        (["route", "--bogus", "{q}", "--json"], "route", "unrecognized arguments: --bogus"),
        (["route", "{q}", "--jso", "--bogus"], "route", "--bogus"),  # --json abbreviated
        (["route", "{q}", "--json", "--network"], "route", "expected one argument"),
        (["route-batch", "{qs}", "--json"], "route-batch", "--network, --out"),
        (["estimate", "{q}", "--json"], "estimate", "--vehicle"),
        (["estimate", "{q}", "--vehicle", "v", "--Q", "x", "--json"], "estimate", "invalid int"),
        (["calibrate", "--json", "--trips", "many"], "calibrate", "invalid int value: 'many'"),
        (["fleet", "--json"], "fleet", "ACTION"),
        (["fleet", "estimate", "--json"], "fleet", "TRACES, --out"),
        (["fleet", "nowhere", "--json"], "fleet", "invalid choice: 'nowhere'"),
        (["scenario", "run", "--json"], "scenario", "FILE"),
        (["serve", "--port", "port", "--json"], "serve", "--port"),
        (["bogus", "--json"], None, "invalid choice: 'bogus'"),
        (["--json"], None, "unrecognized arguments: --json"),
    ],
)
def test_usage_errors_with_json_are_one_json_object_and_exit_2(
    files, capsys, argv, command, needle
):
    argv = [a.format(q=files / "q.json", qs=files / "qs.jsonl") for a in argv]
    assert main(argv) == 2
    body, err = _json_error(capsys)
    assert body["command"] == command
    assert needle in body["error"]
    # the message for a person stays on stderr, with the usage
    assert err.startswith("usage: evplan") and f"error: {body['error']}" in err
    assert "Traceback" not in err


def test_usage_errors_without_json_stay_text(files, capsys):
    assert main(["route", str(files / "q.json"), "--bogus"]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("usage: evplan route ")
    assert out.err.splitlines()[-1] == "evplan route: error: unrecognized arguments: --bogus"


def test_an_unknown_option_is_reported_with_the_subcommands_usage(files, capsys):
    argv = ["fleet", "estimate", str(files), "--out", "x", "--vehicle", "v", "--bogus"]
    assert main([*argv, "--json"]) == 2
    body, err = _json_error(capsys)
    assert body == {"error": "unrecognized arguments: --bogus", "command": "fleet", "exit_code": 2}
    assert err.startswith("usage: evplan fleet estimate ")
    assert "evplan fleet estimate: error: unrecognized arguments: --bogus" in err


def test_json_after_the_end_of_options_is_no_option(files, capsys):
    # after "--" every argument is a positional one: "--json" is then a file name
    assert main(["route", "--", "--json", "extra"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "unrecognized arguments: extra" in out.err


def test_help_still_prints_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["route", "--help", "--json"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith("usage: evplan route")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["route", "{dir}"], "{dir}: is a directory, not a query file"),
        (["route", "{q}", "--network", "{dir}"], "{dir}: is a directory, not a network file"),
        (["route", "{inline}"], "network: is a directory, not a file: folder"),
        (
            ["route-batch", "{dir}", "--network", "{net}", "--out", "{tmp}/a.jsonl"],
            "QUERIES: is a directory, not a file: {dir}",
        ),
        (
            ["route-batch", "{qs}", "--network", "{dir}", "--out", "{tmp}/a.jsonl"],
            "--network: is a directory, not a file: {dir}",
        ),
        (
            ["route-batch", "{qs}", "--network", "{net}", "--out", "{dir}"],
            "--out: is a directory, not a file: {dir}",
        ),
        (["estimate", "{dir}", "--vehicle", "{vehicle}"], "TRACE: is a directory, not a file"),
        (["estimate", "{q}", "--vehicle", "{dir}"], "--vehicle: {dir}: is a directory"),
        (["calibrate", "--trials", "{dir}"], "--trials: is a directory, not a file: {dir}"),
        (
            ["fleet", "estimate", "{dir}", "--vehicles", "{dir}", "--out", "{tmp}/t.parquet"],
            "--vehicles: is a directory, not a file: {dir}",
        ),
        (
            ["fleet", "estimate", "{dir}", "--vehicle", "{dir}", "--out", "{tmp}/t.parquet"],
            "--vehicle: {dir}: is a directory, not a vehicle file",
        ),
        (
            ["fleet", "observe", "{dir}", "--vehicle", "{vehicle}", "--network", "{dir}"]
            + ["--out", "{tmp}/o.json"],
            "--network: is a directory, not a file: {dir}",
        ),
        (["scenario", "check", "{dir}"], "{dir}: is a directory, not a scenario file"),
        (["scenario", "run", "{dir}"], "{dir}: is a directory, not a scenario file"),
    ],
)
def test_a_directory_given_for_a_file_is_called_a_directory(files, capsys, argv, needle):
    names = {
        "dir": files / "folder",
        "tmp": files,
        "q": files / "q.json",
        "qs": files / "qs.jsonl",
        "net": files / "net.json",
        "vehicle": files / "vehicle.json",
        "inline": files / "inline.json",
    }
    argv = [a.format(**names) for a in argv]
    needle = needle.format(**names)
    assert main([*argv, "--json"]) == 2
    body, err = _json_error(capsys)
    assert body["command"] == argv[0]
    assert needle in body["error"] and "not found" not in body["error"]
    assert needle in err and "Traceback" not in err
    # without --json: the same message, on stderr only
    assert main(argv) == 2
    out = capsys.readouterr()
    assert out.out == "" and needle in out.err


def test_serve_calls_a_database_directory_a_directory(files, capsys, monkeypatch):
    import uvicorn

    def no_server(*args, **kwargs):
        raise AssertionError("the server was started")

    monkeypatch.setattr(uvicorn, "run", no_server)
    assert main(["serve", "--db", str(files / "folder")]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert f"evplan serve: error: --db: is a directory, not a database file: {files}" in out.err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["route", "{tmp}/absent.json"], "absent.json: query file not found"),
        (["route", "{q}", "--network", "{tmp}/absent.json"], "absent.json: network file not found"),
        (["estimate", "{tmp}/absent.csv", "--vehicle", "v"], "TRACE: file not found"),
        (
            ["route-batch", "{tmp}/absent.jsonl", "--network", "{net}", "--out", "{tmp}/a"],
            "QUERIES: file not found",
        ),
    ],
)
def test_a_missing_file_is_still_not_found(files, capsys, argv, needle):
    names = {"tmp": files, "q": files / "q.json", "net": files / "net.json"}
    assert main([a.format(**names) for a in argv] + ["--json"]) == 2
    body, _err = _json_error(capsys)
    assert needle in body["error"]
