"""Fleet trip energy: trips split at gaps, one row per trip, serial and on a Dask cluster."""

from __future__ import annotations

import gzip
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from energy_model.fleet import (
    TRIP_COLUMNS,
    TraceSource,
    estimate_trips,
    read_table,
    split_trips,
    trace_sources,
    write_table,
)
from energy_model.io import read_trace, write_csv_trace, write_gpx
from energy_model.studies.fleet_simulation import synthetic_vehicle_day
from energy_model.trace import Trace
from energy_model.trip_energy import estimate_trip_energy

from ..dask_support import TIMEOUT_S, two_worker_cluster, worker_killer

VEHICLE = {
    "Km": 2.78e-5,
    "Kv": 1.946,
    "Kt": {"farm_track": 1661.4},
    "mass_kg": 3200.0,
    "drivetrain_efficiency": 0.85,
    "regen_efficiency": 0.5,
    "auxiliary_power_w": 800.0,
    "cruise_speed_mps": 5.0,
}
SMALL_DAY = {"day_s": 1500.0, "trip_s": (150, 300), "gap_s": (120, 240)}


def _day(seed: int, name: str = "") -> Trace:
    return synthetic_vehicle_day(seed, name=name, **SMALL_DAY)


@pytest.fixture(scope="module")
def client():
    with two_worker_cluster() as (c, _cluster):
        yield c


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    """Six vehicles as CSV, gzip CSV and GPX files, plus one unreadable file."""
    root = tmp_path_factory.mktemp("fleet")
    for i in range(6):
        tr = _day(i, f"v{i}")
        if i % 3 == 0:
            write_csv_trace(tr, root / f"v{i}.csv")
        elif i % 3 == 1:
            (root / f"v{i}.csv.gz").write_bytes(gzip.compress(write_csv_trace(tr).encode()))
        else:
            epoch = Trace(
                time_s=tr.time_s + 1.7e9,  # GPX holds UTC times
                lat_deg=tr.lat_deg,
                lon_deg=tr.lon_deg,
                elevation_m=tr.elevation_m,
            )
            (root / f"v{i}.gpx").write_text(write_gpx(epoch))
    (root / "broken.csv").write_text("time_s,lat_deg\n1,2\n")
    return root


@pytest.fixture(scope="module")
def serial_rows(fleet_dir):
    return estimate_trips(fleet_dir, VEHICLE)


@pytest.fixture(scope="module")
def parquet_root(tmp_path_factory):
    return _parquet_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def parquet_rows(parquet_root):
    return estimate_trips(parquet_root, VEHICLE)


def _independent_split(t: np.ndarray, gap_s: float) -> list[np.ndarray]:
    """Brute force: walk the samples and start a new trip after every long step."""
    trips, cur = [], [0]
    for i in range(1, t.size):
        if t[i] - t[i - 1] > gap_s:
            trips.append(np.array(cur))
            cur = []
        cur.append(i)
    trips.append(np.array(cur))
    return trips


# ------------------------------------------------------------------ splitting


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.floats(0.1, 500.0, allow_nan=False), min_size=1, max_size=80),
    gap=st.floats(1.0, 300.0),
)
def test_split_covers_every_sample_once_and_cuts_only_at_gaps(steps, gap):
    t = np.r_[0.0, np.cumsum(steps)]
    t = t[np.r_[True, np.diff(t) > 0]]
    tr = Trace(time_s=t, lat_deg=np.zeros(t.size), lon_deg=np.zeros(t.size), name="x")
    trips = split_trips(tr, gap)
    np.testing.assert_array_equal(np.concatenate([p.time_s for p in trips]), t)
    expected = _independent_split(t, gap)
    assert [len(p) for p in trips] == [len(e) for e in expected]
    for p in trips:
        assert np.all(np.diff(p.time_s) <= gap)
    for a, b in zip(trips[:-1], trips[1:], strict=True):
        assert b.time_s[0] - a.time_s[-1] > gap
    assert [p.name for p in trips] == [f"x#{k}" for k in range(len(trips))]


def test_split_of_a_synthetic_day_finds_its_trips():
    tr = _day(3)
    trips = split_trips(tr, 60.0)
    starts = np.flatnonzero(np.diff(tr.time_s) > 60.0).size + 1
    assert len(trips) == starts >= 3
    assert all(SMALL_DAY["trip_s"][0] <= len(p) <= SMALL_DAY["trip_s"][1] for p in trips)


@pytest.mark.parametrize("gap", [0.0, -1.0, float("nan")])
def test_bad_gap_is_named(gap):
    with pytest.raises(ValueError, match="gap_s"):
        split_trips(_day(0), gap)


# ------------------------------------------------------------------ rows


def test_rows_equal_the_trip_estimator_on_each_trip(serial_rows):
    rows = serial_rows
    assert list(rows[0]) == TRIP_COLUMNS
    good = [r for r in rows if not r["error"]]
    assert len(good) >= 18
    by_file = {}
    for r in good:
        by_file.setdefault(r["file"], []).append(r)
    for i in (0, 1, 5):  # CSV, gzip CSV and GPX, split independently of split_trips
        f = next(k for k in by_file if f"v{i}." in k)
        tr = read_trace(f)
        t_true = _day(i).time_s
        np.testing.assert_allclose(tr.time_s - tr.time_s[0], t_true - t_true[0], atol=1e-3)
        parts = _independent_split(tr.time_s, 60.0)
        assert [r["trip"] for r in by_file[f]] == list(range(len(parts)))
        for r, idx in zip(by_file[f], parts, strict=True):
            sub = Trace(
                time_s=tr.time_s[idx],
                lat_deg=tr.lat_deg[idx],
                lon_deg=tr.lon_deg[idx],
                elevation_m=None if tr.elevation_m is None else tr.elevation_m[idx],
            )
            est = estimate_trip_energy(sub, VEHICLE)
            np.testing.assert_allclose(r["energy_wh"], est.energy_wh, rtol=1e-12)
            np.testing.assert_allclose(r["distance_m"], est.distance_m, rtol=1e-12)
            assert r["start_time_s"] == tr.time_s[idx[0]]
            assert r["end_time_s"] == tr.time_s[idx[-1]]
            assert r["n_samples"] == idx.size
            assert r["Q"] == est.Q and r["q_rule"] == est.q_rule
            np.testing.assert_allclose(
                r["average_power_w"], r["energy_wh"] * 3600 / r["duration_s"], rtol=1e-12
            )


def test_bad_file_and_short_trip_are_rows_not_failures(serial_rows, tmp_path):
    rows = serial_rows
    broken = [r for r in rows if r["vehicle_id"] == "broken"]
    assert len(broken) == 1 and broken[0]["trip"] is None
    assert "broken.csv" in broken[0]["error"] and broken[0]["energy_wh"] is None
    # a trip of 10 samples after a long gap: reported in its own row, the others estimated
    tr = _day(1)
    t = np.r_[tr.time_s, tr.time_s[-1] + 1000 + np.arange(10.0)]
    lat = np.r_[tr.lat_deg, np.full(10, tr.lat_deg[-1])]
    lon = np.r_[tr.lon_deg, np.full(10, tr.lon_deg[-1])]
    write_csv_trace(Trace(time_s=t, lat_deg=lat, lon_deg=lon), tmp_path / "short.csv")
    rows = estimate_trips(tmp_path, VEHICLE, min_samples=30)
    assert rows[-1]["n_samples"] == 10 and "at least 30" in rows[-1]["error"]
    assert all(not r["error"] and r["energy_wh"] > 0 for r in rows[:-1])


def test_vehicle_per_id_is_used(fleet_dir):
    heavy = dict(VEHICLE, mass_kg=9000.0, Kt={"farm_track": 4000.0})
    files = [fleet_dir / "v0.csv", fleet_dir / "v3.csv"]
    rows = estimate_trips(files, VEHICLE, vehicles={"v0": heavy})
    alone = estimate_trips([fleet_dir / "v0.csv"], heavy)
    got = [r["energy_wh"] for r in rows if r["vehicle_id"] == "v0"]
    np.testing.assert_allclose(got, [r["energy_wh"] for r in alone], rtol=1e-12)
    light = estimate_trips([fleet_dir / "v0.csv"], VEHICLE)
    assert all(a > b for a, b in zip(got, [r["energy_wh"] for r in light], strict=True))
    with pytest.raises(ValueError, match="vehicle"):
        estimate_trips(fleet_dir)


def _parquet_dataset(root, n_vehicles=4, seed=0):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("vehicle_id", "time_s", "lat_deg", "lon_deg", "elevation_m")}
    for i in range(n_vehicles):
        tr = _day(10 + i)
        cols["vehicle_id"] += [f"truck_{i}"] * len(tr)
        cols["time_s"] += list(tr.time_s)
        cols["lat_deg"] += list(tr.lat_deg)
        cols["lon_deg"] += list(tr.lon_deg)
        cols["elevation_m"] += list(tr.elevation_m)
    order = rng.permutation(len(cols["time_s"]))  # rows shuffled over two files
    table = pa.table({k: np.asarray(v)[order] for k, v in cols.items()})
    root.mkdir(parents=True, exist_ok=True)
    half = table.num_rows // 2
    pq.write_table(table.slice(0, half), root / "part-0.parquet")
    pq.write_table(table.slice(half), root / "part-1.parquet")
    return root


def test_parquet_dataset_gives_the_trips_of_each_vehicle(parquet_root, parquet_rows):
    sources = trace_sources(parquet_root)
    assert [s.vehicle_id for s in sources] == [f"truck_{i}" for i in range(4)]
    rows = parquet_rows
    for i in range(4):
        tr = _day(10 + i)
        got = [r for r in rows if r["vehicle_id"] == f"truck_{i}"]
        want = [estimate_trip_energy(p, VEHICLE).energy_wh for p in split_trips(tr, 60.0)]
        np.testing.assert_allclose([r["energy_wh"] for r in got], want, rtol=1e-12)


def test_a_parquet_unit_reads_only_the_files_of_its_vehicle(tmp_path):
    """Per-vehicle files: each unit lists the files holding its rows, and reading those gives
    the same trace as filtering the whole dataset."""
    import dataclasses

    import pyarrow as pa
    import pyarrow.parquet as pq

    from energy_model.fleet import read_source

    def part(vehicle, tr, sl):
        return {
            "vehicle_id": [vehicle] * len(tr.time_s[sl]),
            "time_s": tr.time_s[sl],
            "lat_deg": tr.lat_deg[sl],
            "lon_deg": tr.lon_deg[sl],
            "elevation_m": tr.elevation_m[sl],
        }

    a, b, c = _day(20), _day(21), _day(22)
    half = len(a) // 2
    pq.write_table(pa.table(part("a", a, slice(0, half))), tmp_path / "f0.parquet")
    pq.write_table(pa.table(part("a", a, slice(half, None))), tmp_path / "f1.parquet")
    both = {k: np.r_[v1, v2] for (k, v1), v2 in zip(
        part("b", b, slice(None)).items(), part("c", c, slice(None)).values(), strict=True
    )}  # fmt: skip
    pq.write_table(pa.table(both), tmp_path / "f2.parquet")
    sources = trace_sources(tmp_path)
    names = {s.vehicle_id: sorted(Path(p).name for p in s.files) for s in sources}
    assert names == {"a": ["f0.parquet", "f1.parquet"], "b": ["f2.parquet"], "c": ["f2.parquet"]}
    for src, want in zip(sources, (a, b, c), strict=True):
        got = read_source(src)
        whole = read_source(dataclasses.replace(src, files=()))
        np.testing.assert_array_equal(got.time_s, whole.time_s)
        np.testing.assert_array_equal(got.lat_deg, whole.lat_deg)
        np.testing.assert_array_equal(got.time_s, want.time_s)
        np.testing.assert_array_equal(got.lon_deg, want.lon_deg)


def test_parquet_without_positions_is_an_error_naming_the_column(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"vehicle_id": ["a"], "time_s": [0.0]}), tmp_path / "x.parquet")
    with pytest.raises(ValueError, match="lat_deg"):
        trace_sources(tmp_path)
    with pytest.raises(ValueError, match="no trace files"):
        trace_sources(tmp_path / "nothing-*.csv")


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_table_round_trip(serial_rows, tmp_path, suffix):
    rows = serial_rows
    back = read_table(write_table(rows, tmp_path / f"trips{suffix}"))
    assert len(back) == len(rows)
    for a, b in zip(rows, back, strict=True):
        if a["energy_wh"] is None:
            assert b["energy_wh"] is None
        else:
            np.testing.assert_allclose(b["energy_wh"], a["energy_wh"], rtol=1e-12)
        assert (b["error"] or "") == a["error"]


# ------------------------------------------------------------------ on the cluster


def test_cluster_rows_equal_serial_rows(client, fleet_dir, serial_rows, parquet_root, parquet_rows):
    assert estimate_trips(fleet_dir, VEHICLE, client=client) == serial_rows
    assert estimate_trips(parquet_root, VEHICLE, client=client) == parquet_rows


def test_worker_killed_mid_batch_loses_and_duplicates_no_trip(client, tmp_path):
    sources = []
    for i in range(12):
        tr = _day(100 + i, f"k{i}")
        write_csv_trace(tr, tmp_path / f"k{i:02d}.csv")
    sources = trace_sources(tmp_path)
    serial = estimate_trips(sources, VEHICLE)
    on_done, state = worker_killer(client)
    out = {}

    def run():
        out["rows"] = estimate_trips(sources, VEHICLE, client=client, on_done=on_done)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(TIMEOUT_S)
    assert not th.is_alive(), "batch did not finish after a worker was killed"
    assert state["killed"], "no worker was running a task when the first one finished"
    rows = out["rows"]
    keys = [(r["file"], r["trip"]) for r in rows]
    assert len(keys) == len(set(keys)) == len(serial)
    assert rows == serial
    client.wait_for_workers(2, timeout=TIMEOUT_S)


def test_sources_are_units_in_stable_order(fleet_dir):
    sources = trace_sources(fleet_dir)
    assert all(isinstance(s, TraceSource) and s.kind == "file" for s in sources)
    assert [s.path for s in sources] == sorted(s.path for s in sources)
    assert [s.vehicle_id for s in sources] == ["broken"] + [f"v{i}" for i in range(6)]
