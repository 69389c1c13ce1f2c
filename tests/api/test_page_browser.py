"""The dispatch page end to end: a real headless Chromium (the system's ``chromium``, driven by
Playwright) against a real ``evplan serve`` on loopback.

Every figure the page shows is checked against the service's own answer to the same query
over HTTP. Screenshots go to ``test-artifacts/page/`` (ignored by git). Without the
``chromium`` binary or the ``playwright`` package the tests skip, except under CI
(``CI=true``), where they fail: there the browser is installed by ``.ci/run``.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import httpx
import numpy as np
import pytest

from tests.live_server import ServeProcess

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts" / "page"
FARM = ROOT / "scenarios" / "examples" / "farm_network.json"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
]
VIEWPORT = {"width": 1400, "height": 900}
TIMEOUT_MS = 60_000

TRACTOR = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"yard": 738.4, "farm_track": 1661.4, "paddock": 3322.8},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
    "battery": {"capacity_wh": 22000.0, "soc_initial": 0.8, "soc_min": 0.1, "soc_max": 1.0},
}
#: The job of the issue's link: low on charge, so the tractor detours to the shed charger.
JOB = (
    "network=farm&vehicle=tractor&origin=home_paddock&destination=far_paddock&soc=0.15&payload=500"
)


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _chromium() -> str:
    """The chromium binary; skip without it (or without playwright), fail under CI."""
    path = shutil.which("chromium")
    problem = None
    if path is None:
        problem = "no chromium on PATH (apt-get install chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            problem = "the playwright package is not installed (pip install -e '.[test]')"
    if problem is not None:
        if _in_ci():
            pytest.fail(f"browser tests cannot run under CI: {problem}")
        pytest.skip(problem)
    return path


class Server(ServeProcess):
    """``evplan serve`` on loopback in a subprocess, with a SQLite file."""

    def __init__(self, db: Path):
        super().__init__(db, deadline_s=90.0)


@pytest.fixture(scope="module")
def chromium_path() -> str:
    return _chromium()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("page-db") / "evplan.sqlite")
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            assert c.put("/v1/networks/farm", content=FARM.read_bytes(), headers=_JSON).is_success
            assert c.put("/v1/vehicles/tractor", json=TRACTOR).is_success
            # a plan warms the compiled planner up before the browser waits on one
            assert c.post("/v1/routes", json=_query()).is_success
        yield srv
    finally:
        srv.stop()


_JSON = {"Content-Type": "application/json"}


@pytest.fixture(scope="module")
def browser(chromium_path, tmp_path_factory):
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")  # a fresh user-data dir
    with sync_playwright() as p:
        try:
            context = p.chromium.launch_persistent_context(
                str(profile),
                executable_path=chromium_path,
                headless=True,
                args=CHROMIUM_ARGS,
                viewport=VIEWPORT,
                timeout=60_000,
            )
        except Exception as exc:  # the binary is there but does not start: a failure
            pytest.fail(f"chromium at {chromium_path} did not start: {exc}")
        context.set_default_timeout(TIMEOUT_MS)
        yield context
        context.close()


class Tab:
    """A page with its console errors, uncaught exceptions and every URL it requested."""

    def __init__(self, context, base_url: str):
        self.base_url = base_url
        self.page = context.new_page()
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page.on(
            "console",
            lambda m: (
                self.errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None
            ),
        )
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.on("requestfailed", lambda r: self.errors.append(f"request failed: {r.url}"))
        self.page.on("request", lambda r: self.requests.append(r.url))

    def open(self, query: str = "") -> None:
        self.page.goto(f"{self.base_url}/{'?' + query if query else ''}")

    def wait_status(self, text: str) -> None:
        """Wait for the status line to read ``text``; fail with what the page shows."""
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        try:
            self.page.wait_for_function(
                "t => document.getElementById('status').textContent === t", arg=text
            )
        except PlaywrightTimeout:
            shown = self.page.locator("#status").text_content()
            error = self.page.locator("#error").text_content()
            pytest.fail(f"status {shown!r} (error {error!r}), expected {text!r}; {self.errors}")

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        return path

    def check_clean(self) -> None:
        """No console error, no uncaught exception, nothing asked of another host."""
        assert self.errors == []
        foreign = [u for u in self.requests if not u.startswith(self.base_url + "/")]
        assert foreign == []

    def close(self) -> None:
        self.page.close()


@pytest.fixture
def tab(browser, server):
    t = Tab(browser, server.url)
    yield t
    t.close()


def _query(**changes) -> dict:
    query = {
        "network_id": "farm",
        "vehicle_id": "tractor",
        "battery": {**TRACTOR["battery"], "soc_initial": 0.15},
        "origin": "home_paddock",
        "destination": "far_paddock",
        "objective": "time",
        "payload_kg": 500.0,
    }
    query.update(changes)
    return query


def _answer(server, query: dict) -> dict:
    r = httpx.post(server.url + "/v1/routes", json=query, timeout=30)
    assert r.status_code == 200, r.text
    return r.json()


def _route_points(tab) -> list[tuple[float, float]]:
    pts = tab.page.get_attribute("#route-line", "points")
    return [tuple(float(v) for v in p.split(",")) for p in pts.split()]


def _click_node(tab, node: str) -> None:
    """A real mouse click on the node's position on the map."""
    x, y = tab.page.evaluate("id => window.evplan.map.screenOf(id)", node)
    box = tab.page.locator("#map").bounding_box()
    tab.page.mouse.click(box["x"] + x, box["y"] + y)


def _series_points(tab, chart: str) -> int:
    d = tab.page.get_attribute(f"#{chart} path.series", "d")
    return d.count("M") + d.count("L")


def _shown_route(tab, answer: dict) -> None:
    """The map and the panel show ``answer`` (a feasible JSON answer of the service)."""
    page = tab.page
    # the route: one map point per node of the path, at the nodes' positions
    points = _route_points(tab)
    assert len(points) == len(answer["path"])
    for (x, y), node in zip(points, answer["path"], strict=True):
        sx, sy = page.evaluate("id => window.evplan.map.screenOf(id)", node)
        assert abs(x - sx) < 0.06 and abs(y - sy) < 0.06
    # each charging stop: marked on the map with its energy and minutes, and in the table
    stops = answer["charging_stops"]
    assert stops, "the job is meant to need a charging stop"
    labels = page.locator("#map .stop-label").all_text_contents()
    rows = page.locator("#stops tbody tr").all()
    assert len(labels) == len(rows) == len(stops)
    for label, row, stop in zip(labels, rows, stops, strict=True):
        assert f"+{stop['energy_wh'] / 1000:.2f} kWh" in label
        assert f"{stop['duration_s'] / 60:.0f} min" in label
        cells = row.locator("td").all_text_contents()
        assert cells[0] == stop["node"]
        assert float(cells[1]) == pytest.approx(stop["energy_wh"] / 1000, abs=0.006)
        assert float(cells[2]) == pytest.approx(stop["duration_s"] / 60, abs=0.06)
    assert page.locator(f'#map g.stop[data-node="{stops[0]["node"]}"]').is_visible()
    # the summary
    summary = page.locator("#summary").inner_text()
    assert f"{answer['energy_wh'] / 1000:.2f} kWh" in summary
    assert f"{answer['soc_final'] * 100:.1f} %" in summary
    assert f"{answer['total_time_s'] / 60:.1f} min" in summary
    # the SoC chart: a point per node, one more per stop (the charge), and the reserve line
    assert page.locator("#soc-chart svg").is_visible()
    assert _series_points(tab, "soc-chart") == len(answer["path"]) + len(stops)
    assert page.locator("#soc-chart line.hline").count() == 2
    assert "reserve 10 %" in page.locator("#soc-chart svg").inner_html()
    assert _series_points(tab, "elev-chart") == len(answer["path"])


def test_plan_by_clicking_shows_route_stop_and_soc_chart(tab, server):
    tab.open()
    tab.wait_status("ready: click the origin, then the destination")
    page = tab.page
    assert page.locator("#network").input_value() == "farm"
    assert page.locator("#vehicle").input_value() == "tractor"
    # the network to scale: every undirected edge drawn, coloured by terrain, with a legend
    spec = json.loads(FARM.read_text())
    pairs = {frozenset((e["source"], e["target"])) for e in spec["edges"]}
    assert page.locator("#map line.edge").count() == len(pairs)
    legend = page.locator("#legend").inner_text()
    for terrain in {e["terrain"] for e in spec["edges"]}:
        assert terrain in legend
    assert page.locator("#map g.charger text").text_content() == "shed 22 kW"
    _click_node(tab, "home_paddock")
    _click_node(tab, "far_paddock")
    assert page.locator("#origin").input_value() == "home_paddock"
    assert page.locator("#destination").input_value() == "far_paddock"
    page.fill("#soc", "15")
    page.fill("#payload", "500")
    page.click("#plan")
    tab.wait_status("route planned")
    _shown_route(tab, _answer(server, _query()))
    # the job is in the URL
    params = parse_qs(urlsplit(page.url).query)
    assert params["origin"] == ["home_paddock"] and params["destination"] == ["far_paddock"]
    assert float(params["soc"][0]) == 0.15 and float(params["payload"][0]) == 500
    assert page.locator("#share").input_value() == page.url
    tab.screenshot("planned_route")
    tab.check_clean()


def test_shared_link_reproduces_the_view(tab, browser, server):
    tab.open(JOB)
    tab.wait_status("route planned")
    _shown_route(tab, _answer(server, _query()))
    tab.screenshot("shared_link")
    link = tab.page.locator("#share").input_value()
    again = Tab(browser, server.url)
    try:
        again.page.goto(link)
        again.wait_status("route planned")
        for sel in ("#map", "#summary", "#stops", "#soc-chart"):
            assert again.page.inner_html(sel) == tab.page.inner_html(sel)
        again.check_clean()
    finally:
        again.close()
    tab.check_clean()


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        ("&soc=0.11&capacity_wh=5000", "not enough energy"),
        ("&soc=0.08", "starts below its reserve"),
    ],
)
def test_infeasible_job_shows_reason_and_shortfall(tab, server, extra, expected):
    tab.open(JOB.replace("&soc=0.15", "") + extra)
    tab.wait_status("no feasible route")
    params = parse_qs(urlsplit(tab.page.url).query)
    battery = {**TRACTOR["battery"], "soc_initial": float(params["soc"][0])}
    if "capacity_wh" in params:
        battery["capacity_wh"] = float(params["capacity_wh"][0])
    answer = _answer(server, _query(battery=battery))
    assert answer["feasible"] is False and expected in answer["reason"]
    box = tab.page.locator("#infeasible")
    assert box.is_visible()
    text = box.inner_text()
    assert "No feasible route" in text and answer["reason"] in text
    extra_wh = answer["extra_start_energy_wh"]
    assert extra_wh > 0
    share = extra_wh / battery["capacity_wh"] * 100
    assert f"Needs {extra_wh / 1000:.2f} kWh more at the start ({share:.1f} %" in text
    assert tab.page.locator("#route-line").count() == 0
    assert tab.page.locator("#charts").is_hidden()
    tab.screenshot("infeasible_" + expected.replace(" ", "_"))
    tab.check_clean()


def _trace_csv(path: Path, n: int = 120) -> Path:
    """Two minutes at 1 Hz heading north at 5 m/s then east, with 0.5 m of position noise."""
    rng = np.random.default_rng(7)
    t = np.arange(n, dtype=float)
    north = np.minimum(t, 60.0) * 5.0 + rng.normal(0, 0.5, n)
    east = np.maximum(t - 60.0, 0.0) * 4.0 + rng.normal(0, 0.5, n)
    lat = -23.0 + north / 111_320.0
    lon = 120.0 + east / (111_320.0 * np.cos(np.radians(23.0)))
    lines = ["time_s,lat_deg,lon_deg"] + [
        f"{a:.1f},{b:.8f},{c:.8f}" for a, b, c in zip(t, lat, lon, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_trace_upload_shows_speed_and_power(tab, server, tmp_path):
    trace = _trace_csv(tmp_path / "drive.csv")
    with trace.open("rb") as f:
        r = httpx.post(
            server.url + "/v1/estimates",
            files={"file": ("drive.csv", f, "text/csv")},
            data={"vehicle_id": "tractor", "terrain": "farm_track", "include_series": "true"},
            timeout=60,
        )
    assert r.status_code == 200, r.text
    expected = r.json()
    tab.open(JOB)
    tab.wait_status("route planned")
    page = tab.page
    page.select_option("#trace-terrain", "farm_track")
    page.set_input_files("#trace-file", str(trace))
    page.click("#trace-go")
    tab.wait_status("trace estimated")
    summary = page.locator("#trace-summary").inner_text()
    assert f"{expected['energy_wh'] / 1000:.2f} kWh" in summary
    assert f"{expected['average_power_w'] / 1000:.2f} kW" in summary
    assert f"{expected['Q']} ({expected['q_rule']})" in summary
    series = expected["series"]
    for chart, values in (("speed-chart", series["speed_mps"]), ("power-chart", series["power_w"])):
        assert page.locator(f"#{chart} svg").is_visible()
        assert _series_points(tab, chart) == sum(v is not None for v in values)
    # the route view stays as it was
    assert page.locator("#route-line").count() == 1
    tab.screenshot("trace_upload")
    tab.check_clean()


def test_via_stops_follow_the_service(tab, server):
    """Via stops are offered and sent exactly when the route request takes them."""
    schema = httpx.get(server.url + "/openapi.json", timeout=30).json()
    takes_via = "via" in schema["components"]["schemas"]["RouteRequest"]["properties"]
    tab.open(JOB)
    tab.wait_status("route planned")
    page = tab.page
    assert page.locator("#pick-via-label").is_visible() is takes_via
    if not takes_via:
        assert page.evaluate("window.evplan.state.viaSupported") is False
        tab.check_clean()
        return
    page.check("input[name=pick][value=via]")
    _click_node(tab, "hill_paddock")
    page.click("#plan")
    tab.wait_status("route planned")
    answer = _answer(server, _query(via=["hill_paddock"]))
    assert "hill_paddock" in answer["path"]
    assert parse_qs(urlsplit(page.url).query)["via"] == ["hill_paddock"]
    assert len(_route_points(tab)) == len(answer["path"])
    assert page.evaluate("window.evplan.state.result.properties.answer.path") == answer["path"]
    assert page.locator('#map g.via-pin[data-node="hill_paddock"]').count() == 1
    tab.screenshot("via_stop")
    tab.check_clean()


def test_page_and_assets_are_served_from_the_package(server):
    from api.routes.page import ASSETS

    r = httpx.get(server.url + "/", timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "default-src 'self'" in r.headers["content-security-policy"]
    assert {"app.js", "map.js", "charts.js", "style.css", "index.html"} <= set(ASSETS)
    for name, media in ASSETS.items():
        a = httpx.get(f"{server.url}/assets/{name}", timeout=30)
        assert a.status_code == 200 and a.headers["content-type"] == media
        # nothing from another host: the only URL is the SVG namespace
        text = a.content.replace(b"http://www.w3.org/2000/svg", b"")
        assert b"http://" not in text and b"https://" not in text and b"//cdn" not in text
    for bad in ("nope.js", "..%2Fcli.py", "%2E%2E%2Fapp.py"):
        assert httpx.get(f"{server.url}/assets/{bad}", timeout=30).status_code == 404


def test_unknown_node_is_named_before_asking(tab, server):
    tab.open(JOB)
    tab.wait_status("route planned")
    page = tab.page
    asked = len([u for u in tab.requests if "/v1/routes" in u])
    page.fill("#origin", "nowhere")
    page.click("#plan")
    error = page.locator("#error")
    error.wait_for(state="visible")
    assert error.inner_text() == 'origin: no node "nowhere" in network farm'
    assert len([u for u in tab.requests if "/v1/routes" in u]) == asked
    tab.check_clean()
