"""The service settings: keywords over ``EVPLAN_*`` variables over the defaults, the same object
from ``evplan serve`` flags, ``create_app``'s short forms, errors naming the flag."""

from __future__ import annotations

import argparse

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from api.app import create_app
from api.commands import serve
from api.core.config import Settings


def _serve_args(argv: list[str]):
    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    return parser.parse_args(argv)


def test_precedence_keywords_environment_defaults(monkeypatch):
    monkeypatch.setenv("EVPLAN_PORT", "9001")
    monkeypatch.setenv("EVPLAN_DB", "from-env.sqlite")
    monkeypatch.setenv("EVPLAN_API_KEY", "")  # empty: no key
    s = Settings.from_environment(port=9002)
    assert (s.port, s.db_path, s.api_key) == (9002, "from-env.sqlite", None)
    assert s.max_trace_points == Settings.default("max_trace_points") == 200_000
    # explicit values ignore the environment
    s = Settings.from_values()
    assert (s.port, s.db_path) == (Settings.default("port"), None)


def test_serve_flags_fill_the_same_settings(monkeypatch, tmp_path):
    monkeypatch.setenv("EVPLAN_API_KEY", "k")
    monkeypatch.setenv("EVPLAN_MAX_TRACE_POINTS", "500")
    db = str(tmp_path / "x.sqlite")
    s = serve.settings_from_args(_serve_args(["--db", db, "--max-body-mb", "2", "--no-access-log"]))
    assert s.db_path == db and s.api_key == "k" and s.max_trace_points == 500
    assert s.max_body_bytes == 2 * 1024 * 1024 and s.access_log is False
    assert s.port == Settings.default("port") and s.workers == 1
    # the workers' environment gives the same settings back
    for name, value in s.to_environment().items():
        monkeypatch.setenv(name, value)
    assert Settings.from_environment() == s


def test_serve_pool_flags_over_the_environment(monkeypatch):
    monkeypatch.setenv("EVPLAN_WORK_WORKERS", "3")
    monkeypatch.setenv("EVPLAN_WORK_QUEUE", "7")
    monkeypatch.setenv("EVPLAN_WORK_BUDGET_S", "9.5")
    s = serve.settings_from_args(_serve_args([]))
    assert (s.work_workers, s.work_queue, s.work_budget_s) == (3, 7, 9.5)
    s = serve.settings_from_args(
        _serve_args(["--work-workers", "5", "--work-queue", "0", "--work-budget-s", "2.5"])
    )
    assert (s.work_workers, s.work_queue, s.work_budget_s) == (5, 0, 2.5)
    monkeypatch.delenv("EVPLAN_WORK_WORKERS")
    s = serve.settings_from_args(_serve_args(["--work-queue", "4"]))
    assert s.work_workers == Settings.default("work_workers") and s.work_queue == 4
    assert s.work_budget_s == 9.5
    assert s.work_processes is True
    assert serve.settings_from_args(_serve_args(["--no-work-processes"])).work_processes is False
    monkeypatch.setenv("EVPLAN_WORK_PROCESSES", "false")
    assert serve.settings_from_args(_serve_args([])).work_processes is False
    monkeypatch.delenv("EVPLAN_WORK_PROCESSES")
    # the pool of the application is built from these settings
    app = create_app(s)
    work = app.state.work
    assert (work.workers, work.queue, work.budget_s) == (s.work_workers, 4, 9.5)
    # and the workers' environment carries them
    env = s.to_environment()
    assert (env["EVPLAN_WORK_QUEUE"], env["EVPLAN_WORK_BUDGET_S"]) == ("4", "9.5")


def test_serve_help_lists_the_pool_flags_with_defaults_and_variables():
    parser = argparse.ArgumentParser()
    serve.add_arguments(parser)
    text = " ".join(parser.format_help().split())
    for flag, name in (
        ("--work-workers", "work_workers"),
        ("--work-queue", "work_queue"),
        ("--work-budget-s", "work_budget_s"),
    ):
        assert flag in text
        default = f"default {Settings.default(name)}; ${Settings.environment_name(name)}"
        assert default in text, default


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--work-workers", "0"], "--work-workers (or $EVPLAN_WORK_WORKERS)"),
        (["--work-queue", "-1"], "--work-queue (or $EVPLAN_WORK_QUEUE)"),
        (["--work-budget-s", "0"], "--work-budget-s (or $EVPLAN_WORK_BUDGET_S)"),
        (["--work-budget-s", "nan"], "--work-budget-s (or $EVPLAN_WORK_BUDGET_S)"),
        (["--port", "0"], "--port (or $EVPLAN_PORT)"),
        (["--max-trace-points", "1"], "--max-trace-points"),
        (["--workers", "2"], "workers > 1 needs a database file"),
        (["--max-body-mb", "0"], "--max-body-mb must be positive"),
    ],
)
def test_serve_errors_name_the_flag(monkeypatch, argv, text):
    monkeypatch.delenv("EVPLAN_DB", raising=False)
    with pytest.raises(ValueError) as err:
        serve.settings_from_args(_serve_args(argv))
    assert str(err.value).startswith(text), err.value


def test_create_app_forms(tmp_path, monkeypatch):
    monkeypatch.setenv("EVPLAN_API_KEY", "ignored")
    for app in (
        create_app(None),
        create_app(db_path=":memory:"),
        create_app(Settings.from_values()),
    ):
        assert app.state.settings.api_key is None
        with TestClient(app) as c:
            assert c.get("/healthz").json()["database"] == "memory"
    app = create_app(tmp_path / "db.sqlite", api_key="k", max_trace_points=10)
    assert app.state.settings.db_path == str(tmp_path / "db.sqlite")
    assert app.state.settings.max_trace_points == 10
    with TestClient(app) as c:
        assert c.get("/healthz").json()["database"] == "sqlite"
        assert c.put("/v1/vehicles/v", json={}).status_code == 401
    app = create_app(Settings.from_values(max_trace_points=10), max_trace_points=20)
    assert app.state.settings.max_trace_points == 20
    with pytest.raises(ValidationError, match="max_body_bytes"):
        create_app(None, max_body_bytes=0)
    with pytest.raises(ValidationError, match="colour"):
        create_app(None, colour="red")
