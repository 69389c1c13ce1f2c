"""Readers: MOTIVES files against the manifest, generic CSV / GPX / NMEA round trips."""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from energy_model.io import read_trace
from energy_model.io.csv_trace import CsvColumns, read_csv_trace, write_csv_trace
from energy_model.io.gpx import read_gpx, write_gpx
from energy_model.io.motives import (
    LabTest,
    list_motives_lab,
    list_motives_trips,
    read_motives_lab,
    read_motives_manifest,
    read_motives_trip,
)
from energy_model.io.nmea import read_nmea
from energy_model.trace import Trace

# --------------------------------------------------------------------------------------
# MOTIVES


@pytest.fixture(scope="module")
def manifest(motives_dir):
    return read_motives_manifest(motives_dir / "manifest.csv")


def test_manifest_ids_and_kinds(manifest):
    road = [k for k, r in manifest.items() if r["kind"] == "road"]
    lab = [k for k, r in manifest.items() if r["kind"] == "lab"]
    assert len(road) == 104 and len(lab) == 46
    assert "001" in manifest and "086" not in manifest and "093" not in manifest
    assert manifest["001"]["id"] == "001"
    assert isinstance(manifest["001"]["n_rows_1hz"], int)
    assert manifest["001"]["lab_set"] is None


def test_trip_001_against_manifest(motives_dir, manifest):
    trip = read_motives_trip(motives_dir / "trips" / "001.csv.gz")
    row = manifest["001"]
    assert isinstance(trip, Trace)
    assert trip.name == "001"
    assert len(trip) == row["n_rows_1hz"]
    assert set(trip.channels) == {
        "speed_mps",
        "power_w",
        "voltage_v",
        "current_a",
        "gnss_new",
        "temp_c",
    }
    # Energy: sum of power over 1 s bins; distance: sum of CAN speed over 1 s bins.
    assert_allclose(trip.channels["power_w"].sum() / 3600.0, row["energy_wh_vi"], atol=0.05)
    assert_allclose(trip.channels["speed_mps"].sum(), row["distance_m_can"], atol=0.05)
    assert int(trip.channels["gnss_new"].sum()) == row["n_gnss_new_bins"]
    assert_allclose(trip.channels["temp_c"].mean(), row["temp_mean_c"], atol=0.05)
    assert (
        trip.elevation_m.min() >= row["elev_min_m"] and trip.elevation_m.max() <= row["elev_max_m"]
    )
    # Independent GNSS distance: haversine over rows with a new fix (manifest R).
    new = trip.channels["gnss_new"] == 1
    lat = np.radians(trip.lat_deg[new])
    lon = np.radians(trip.lon_deg[new])
    h = (
        np.sin(np.diff(lat) / 2) ** 2
        + np.cos(lat[1:]) * np.cos(lat[:-1]) * np.sin(np.diff(lon) / 2) ** 2
    )
    dist = (2 * 6371008.8 * np.arcsin(np.sqrt(h))).sum()
    assert_allclose(dist, row["distance_m_gnss_1hz"], rtol=1e-4)
    # Reading from bytes and from a binary file object gives the same trace.
    raw = (motives_dir / "trips" / "001.csv.gz").read_bytes()
    from_bytes = read_motives_trip(raw)
    assert_allclose(from_bytes.lat_deg, trip.lat_deg)
    assert_allclose(read_motives_trip(io.BytesIO(gzip.decompress(raw))).time_s, trip.time_s)


def test_list_trips_and_lab(motives_dir):
    trips = list_motives_trips(motives_dir)
    assert len(trips) == 104 and list(trips)[0] == "001"
    assert list(trips) == sorted(trips)
    lab = list_motives_lab(motives_dir)
    assert len(lab) == 46


def test_lab_test_against_manifest(motives_dir, manifest):
    lab = list_motives_lab(motives_dir)
    name = "CLTC_CSS__01_CLTC_01"
    test = read_motives_lab(lab[name])
    row = manifest[name]
    assert isinstance(test, LabTest)
    assert test.name == name and len(test) == row["n_rows_1hz"]
    assert_allclose(test.power_w.sum() / 3600.0, row["energy_wh_vi"], atol=0.05)
    assert_allclose(test.power_ch2_w.sum() / 3600.0, row["energy_wh_ch2"], atol=0.05)
    assert_allclose(test.speed_mps.sum(), row["distance_m_can"], atol=0.05)


def test_motives_trip_bad_input():
    with pytest.raises(ValueError, match="missing column"):
        read_motives_trip(b"t_s,lat_deg\n0,1\n")
    text = (
        "t_s,lat_deg,lon_deg,gnss_new,elevation_m,speed_mps,voltage_v,current_a,power_w,temp_c\n"
        "0,43.0,125.0,1,200,0.0,380,1,400,18\n"
        "1,43.0,abc,0,200,0.0,380,1,400,18\n"
    )
    with pytest.raises(ValueError, match=r"'lon_deg', line 3"):
        read_motives_trip(text.encode())
    with pytest.raises(ValueError, match="no such file"):
        read_motives_trip("does-not-exist.csv.gz")


# --------------------------------------------------------------------------------------
# generic readers

DATA = Path(__file__).parent / "data"


def _random_trace(seed: int, n: int = 50, elevation: bool = True) -> Trace:
    rng = np.random.default_rng(seed)
    t = 1.5e9 + np.cumsum(rng.uniform(0.1, 2.0, n))
    return Trace(
        time_s=t,
        lat_deg=rng.uniform(-89.0, 89.0) + np.cumsum(rng.normal(0, 1e-5, n)),
        lon_deg=rng.uniform(-179.0, 179.0) + np.cumsum(rng.normal(0, 1e-5, n)),
        elevation_m=rng.normal(100, 20, n) if elevation else None,
        channels={"speed_mps": rng.uniform(0, 30, n), "power_w": rng.normal(5e3, 2e3, n)},
        name="random",
    )


def _assert_same_trace(a: Trace, b: Trace, *, atol_deg=0.0, atol_s=0.0, channels=True):
    assert len(a) == len(b)
    assert_allclose(a.time_s, b.time_s, rtol=0, atol=atol_s)
    assert_allclose(a.lat_deg, b.lat_deg, rtol=0, atol=atol_deg)
    assert_allclose(a.lon_deg, b.lon_deg, rtol=0, atol=atol_deg)
    if a.elevation_m is None:
        assert b.elevation_m is None
    else:
        assert_allclose(a.elevation_m, b.elevation_m, rtol=0, atol=1e-9)
    if channels:
        assert set(a.channels) == set(b.channels)
        for k in a.channels:
            assert_allclose(a.channels[k], b.channels[k], rtol=0, atol=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("elevation", [True, False])
def test_csv_round_trip_exact(tmp_path, seed, elevation):
    trace = _random_trace(seed, elevation=elevation)
    text = write_csv_trace(trace)
    # path, gzip path, bytes, text and binary file objects
    plain = tmp_path / "t.csv"
    plain.write_text(text)
    zipped = tmp_path / "t.csv.gz"
    zipped.write_bytes(gzip.compress(text.encode()))
    for src in (plain, str(zipped), text.encode(), io.StringIO(text), io.BytesIO(text.encode())):
        back = read_csv_trace(src)
        _assert_same_trace(trace, back)
    assert read_csv_trace(plain).name == "t"
    assert read_trace(zipped).name == "t"


def test_csv_aliases_iso_west_and_channel_mapping():
    cols = CsvColumns(negate_lon=True, channels={"can_speed": "speed_mps"})
    trace = read_csv_trace(DATA / "iso_west.csv", cols)
    from datetime import datetime, timezone

    t0 = datetime(2020, 5, 14, 22, 10, 46, tzinfo=timezone.utc).timestamp()
    assert_allclose(trace.time_s - t0, [0.0, 1.5, 2.0], atol=1e-6)
    assert_allclose(trace.lon_deg, [-122.0941221, -122.0941, -122.0940900])
    assert_allclose(trace.elevation_m, [-32.83, -32.80, -32.70])
    assert set(trace.channels) == {"speed_mps"}
    assert_allclose(trace.channels["speed_mps"], [0.0, 1.5, 2.0])
    # Default mapping: the numeric extra column is kept under its own name, text dropped;
    # without negate_lon the west longitudes come out positive (east), as written.
    plain = read_csv_trace(DATA / "iso_west.csv")
    assert set(plain.channels) == {"can_speed"}
    assert np.all(plain.lon_deg > 0)


def test_csv_time_kinds():
    text = "t,lat,lon\n1600000000000,10,20\n1600000001500,10,20.001\n"
    ms = read_csv_trace(text.encode(), CsvColumns(time_kind="epoch_ms"))
    assert_allclose(ms.time_s, [1.6e9, 1.6e9 + 1.5])
    s = read_csv_trace(text.encode())
    assert_allclose(s.time_s, [1.6e12, 1.6e12 + 1500])
    assert s.elevation_m is None and s.channels == {}


def test_csv_repeated_times_dropped_or_rejected():
    text = "time_s,lat_deg,lon_deg\n0,1,2\n1,1.1,2\n1,1.2,2\n2,1.3,2\n"
    trace = read_csv_trace(text.encode())
    assert_allclose(trace.time_s, [0, 1, 2])
    assert_allclose(trace.lat_deg, [1, 1.1, 1.3])  # the first of the repeated rows is kept
    with pytest.raises(ValueError, match=r"repeated time 1.0 s at line 4"):
        read_csv_trace(text.encode(), duplicates="error")
    # Repeated positions at distinct times are kept (a receiver holding its fix).
    held = read_csv_trace(b"time_s,lat_deg,lon_deg\n0,1,2\n1,1,2\n2,1,2\n")
    assert len(held) == 3


@pytest.mark.parametrize(
    "text, match",
    [
        ("time_s,lat_deg,lon_deg\n0,1,2\n1,x,2\n", r"column 'lat_deg', line 3: not a number"),
        ("time_s,lat_deg,lon_deg\n0,1,2\n1,nan,2\n", r"column 'lat_deg', line 3: NaN"),
        ("time_s,lat_deg\n0,1\n", r"no longitude column"),
        ("time_s,lat_deg,lon_deg\n0,1,2\n1,2\n", r"line 3 has 2 fields, expected 3"),
        ("time_s,lat_deg,lon_deg\n5,1,2\n4,1,2\n", r"time goes backwards at line 3"),
        ("time_s,lat_deg,lon_deg\n0,95,2\n", r"'lat_deg', line 2: 95.0 outside"),
        ("time,lat,lon\nyesterday,1,2\n", r"column 'time', line 2: not an ISO-8601"),
        ("time_s,lat_deg,lon_deg\n", r"no data rows"),
        ("", r"empty file"),
    ],
)
def test_csv_bad_input_names_the_problem(text, match):
    with pytest.raises(ValueError, match=match):
        read_csv_trace(text.encode())


def test_csv_columns_validation():
    with pytest.raises(ValueError, match="time_kind"):
        CsvColumns(time_kind="hours")
    with pytest.raises(ValueError, match="time column 'clock' not found"):
        read_csv_trace(b"time_s,lat_deg,lon_deg\n0,1,2\n", CsvColumns(time="clock"))


@pytest.mark.parametrize("seed", [3, 4])
def test_gpx_round_trip(seed):
    trace = _random_trace(seed)
    back = read_gpx(write_gpx(trace).encode())
    # GPX stores times to the microsecond (float epoch seconds resolve ~0.2 us at 1.5e9).
    _assert_same_trace(trace, back, atol_s=1e-6, atol_deg=1e-12, channels=False)
    assert back.name == "random" and back.channels == {}


def test_gpx_fixture_segments_offsets_and_repeats():
    trace = read_gpx(DATA / "two_segments.gpx")
    from datetime import datetime, timezone

    t0 = datetime(2021, 3, 1, 8, 0, 0, tzinfo=timezone.utc).timestamp()
    assert trace.name == "farm loop"
    assert_allclose(trace.time_s - t0, [0.0, 1.0, 2.0, 3.5])  # repeated point dropped
    assert_allclose(trace.lat_deg, [-33.86, -33.86009, -33.86018, -33.86027])
    assert_allclose(trace.elevation_m, [12.5, 12.7, 13.0, 13.4])
    with pytest.raises(ValueError, match="repeated time"):
        read_gpx(DATA / "two_segments.gpx", duplicates="error")


def test_gpx_bad_input():
    no_time = (
        b'<gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>'
        b'<trkpt lat="1" lon="2"></trkpt></trkseg></trk></gpx>'
    )
    with pytest.raises(ValueError, match="track 1 segment 1 point 1 has no <time>"):
        read_gpx(no_time)
    with pytest.raises(ValueError, match="not a valid GPX"):
        read_gpx(b"<gpx><trk>")
    with pytest.raises(ValueError, match="no samples"):
        read_gpx(b'<gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1"></gpx>')


def _nmea_sentence(body: str) -> str:
    check = 0
    for ch in body:
        check ^= ord(ch)
    return f"${body}*{check:02X}"


def _ddmm(value: float, deg_digits: int) -> tuple[str, float]:
    a = abs(value)
    d = int(a)
    m = (a - d) * 60.0
    return f"{d:0{deg_digits}d}{m:09.6f}", m


def _nmea_log(trace: Trace, date) -> str:
    """Independent NMEA writer for the round trip: GGA + RMC per epoch (ddmm.mmmmmm)."""
    from datetime import datetime, timedelta, timezone

    lines = []
    for i in range(len(trace)):
        stamp = datetime(date.year, date.month, date.day, tzinfo=timezone.utc) + timedelta(
            seconds=float(trace.time_s[i])
        )
        hms = stamp.strftime("%H%M%S") + f".{stamp.microsecond // 10000:02d}"
        lat, _ = _ddmm(trace.lat_deg[i], 2)
        lon, _ = _ddmm(trace.lon_deg[i], 3)
        ns = "N" if trace.lat_deg[i] >= 0 else "S"
        ew = "E" if trace.lon_deg[i] >= 0 else "W"
        z = trace.elevation_m[i]
        knots = trace.channels["speed_mps"][i] * 3600.0 / 1852.0
        lines.append(
            _nmea_sentence(f"GPGGA,{hms},{lat},{ns},{lon},{ew},1,09,0.8,{z:.2f},M,-30.1,M,,")
        )
        lines.append(
            _nmea_sentence(
                f"GPRMC,{hms},A,{lat},{ns},{lon},{ew},{knots:.2f},90.0,{stamp:%d%m%y},,,A"
            )
        )
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", [5, 6])
def test_nmea_round_trip_over_midnight(seed):
    from datetime import date, datetime, timezone

    rng = np.random.default_rng(seed)
    n = 40
    t = 86400.0 - 20.0 + np.arange(n) * 1.0 + 0.25  # seconds from midnight, crosses 24:00
    trace = Trace(
        time_s=t,
        lat_deg=rng.uniform(-60, 60) + np.cumsum(rng.normal(0, 1e-5, n)),
        lon_deg=rng.uniform(-170, 170) + np.cumsum(rng.normal(0, 1e-5, n)),
        elevation_m=np.round(rng.normal(50, 5, n), 2),
        channels={"speed_mps": np.round(rng.uniform(0, 20, n), 1)},
    )
    day = date(2020, 2, 28)
    back = read_nmea(_nmea_log(trace, day).encode())
    t0 = datetime(2020, 2, 28, tzinfo=timezone.utc).timestamp()
    assert_allclose(back.time_s - t0, t, atol=1e-6)
    # ddmm.mmmmmm quantises to 1e-6 minute = 1.7e-8 deg.
    assert_allclose(back.lat_deg, trace.lat_deg, atol=1e-8)
    assert_allclose(back.lon_deg, trace.lon_deg, atol=1e-8)
    assert_allclose(back.elevation_m, trace.elevation_m, atol=1e-9)
    # knots written to 0.01 kn = 0.005 m/s.
    assert_allclose(back.channels["speed_mps"], trace.channels["speed_mps"], atol=3e-3)
    assert_allclose(back.channels["fix_quality"], 1.0)
    # Without RMC there is no date: times count from midnight of the first day, unwrapped.
    gga_only = "\n".join(line for line in _nmea_log(trace, day).splitlines() if "GGA" in line)
    bare = read_nmea(gga_only.encode())
    assert_allclose(bare.time_s, t, atol=1e-6)
    assert "speed_mps" not in bare.channels


def test_nmea_fixture_rollover_bad_checksums_repeats():
    from datetime import datetime, timezone

    trace = read_nmea(DATA / "midnight.nmea")
    t0 = datetime(2020, 12, 31, 23, 59, 58, tzinfo=timezone.utc).timestamp()
    assert_allclose(trace.time_s - t0, [0.0, 1.0, 2.0, 3.5], atol=1e-6)  # repeat dropped
    lat = 48 + np.array([7.038, 7.048, 7.058, 7.068]) / 60
    lon = 11 + np.array([31.000, 31.010, 31.020, 31.030]) / 60
    assert_allclose(trace.lat_deg, lat * [1, 1, 1, -1], atol=1e-12)
    assert_allclose(trace.lon_deg, lon * [1, 1, 1, -1], atol=1e-12)
    assert_allclose(
        trace.channels["speed_mps"], np.array([10.0, 10.5, 11.0, 11.5]) * 0.514444, rtol=1e-5
    )
    assert_allclose(trace.elevation_m, [545.4, 545.6, 545.8, 546.0])
    with pytest.raises(ValueError, match="line 5: wrong checksum"):
        read_nmea(DATA / "midnight.nmea", checksums="strict")
    with pytest.raises(ValueError, match="repeated time"):
        read_nmea(DATA / "midnight.nmea", duplicates="error")


@pytest.mark.parametrize(
    "text, match",
    [
        ("hello world\n", r"line 1: not an NMEA sentence"),
        ("$GPGGA,123519,48xx07.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,\n", r"line 1"),
        (
            "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,\n"
            "$GPGGA,123518,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,\n",
            r"time goes backwards at line 2",
        ),
        ("$GPGSV,1,1,01,01,40,083,46\n", r"no GGA or RMC"),
        ("$GPGGA,123519,,,,,0,,,,,,,,\n", r"no samples"),
    ],
)
def test_nmea_bad_input(text, match):
    with pytest.raises(ValueError, match=match):
        read_nmea(text.encode())


def test_read_trace_dispatch(tmp_path):
    trace = _random_trace(7)
    gpx_text = write_gpx(trace)
    (tmp_path / "a.gpx.gz").write_bytes(gzip.compress(gpx_text.encode()))
    (tmp_path / "a.txt").write_text(write_csv_trace(trace))
    nmea = (DATA / "midnight.nmea").read_bytes()
    assert len(read_trace(tmp_path / "a.gpx.gz")) == len(trace)
    assert len(read_trace(tmp_path / "a.txt")) == len(trace)
    # Bytes: sniffed from the content.
    assert len(read_trace(gpx_text.encode())) == len(trace)
    assert len(read_trace(nmea)) == 4
    assert len(read_trace(gzip.compress(write_csv_trace(trace).encode()))) == len(trace)
    assert len(read_trace(io.BytesIO(nmea), format="nmea")) == 4
    with pytest.raises(ValueError, match="format must be one of"):
        read_trace(nmea, format="kml")
    with pytest.raises(ValueError, match="source must be a path"):
        read_trace(12345)


def test_generic_csv_reads_a_motives_trip(motives_dir):
    """The generic reader with default aliases gives the same trace as the dedicated one."""
    path = motives_dir / "trips" / "002.csv.gz"
    a = read_motives_trip(path)
    b = read_trace(path)
    _assert_same_trace(a, b)
    assert b.name == "002"


# --------------------------------------------------------------------------------------
# GSDC NMEA files: row counts from the data README

GSDC_FILES = [
    ("2020-05-14-US-MTV-1/Pixel4_chipset.nmea.gz", 1737, "2020-05-14T22:10:46"),
    ("2020-05-14-US-MTV-1/Pixel4XLModded_chipset.nmea.gz", 1743, "2020-05-14T22:10:49"),
    ("2020-05-14-US-MTV-1/SPAN_Pixel4_1Hz.nmea.gz", 2378, None),
    ("2020-06-05-US-MTV-2/Pixel4_chipset.nmea.gz", 1804, "2020-06-05T20:17:53"),
    ("2020-06-05-US-MTV-2/Pixel4XL_chipset.nmea.gz", 1752, "2020-06-05T20:18:43"),
    ("2020-06-05-US-MTV-2/SPAN_Pixel4_10Hz.nmea.gz", 20091, "2020-06-05T20:16:52"),
]


@pytest.mark.parametrize("rel, rows, first", GSDC_FILES)
def test_gsdc_nmea_row_counts(gsdc_dir, rel, rows, first):
    from datetime import datetime, timezone

    trace = read_nmea(gsdc_dir / rel)
    assert len(trace) == rows
    assert {"speed_mps", "fix_quality"} <= set(trace.channels)
    if first is not None:
        t0 = datetime.fromisoformat(first).replace(tzinfo=timezone.utc).timestamp()
        assert_allclose(trace.time_s[0], t0, atol=1e-6)
    # Mountain View area, west longitudes.
    assert np.all((trace.lat_deg > 37.3) & (trace.lat_deg < 37.9))
    assert np.all((trace.lon_deg < -122.0) & (trace.lon_deg > -122.6))
    dt = np.diff(trace.time_s)
    step = 0.1 if "10Hz" in rel else 1.0
    assert_allclose(np.median(dt), step, rtol=1e-5)
    if "Pixel4_chipset" in rel:
        assert np.sum(np.isclose(dt, 2.0)) == 2  # the two 2 s gaps per drive


def test_gsdc_span_bad_rmc_checksums(gsdc_dir):
    """SPAN 10 Hz RMC checksums are all wrong: ignored by default, rejected when strict."""
    path = gsdc_dir / "2020-06-05-US-MTV-2/SPAN_Pixel4_10Hz.nmea.gz"
    with pytest.raises(ValueError, match="line 2: wrong checksum"):
        read_nmea(path, checksums="strict")


@settings(max_examples=40, deadline=None)
@given(
    steps=st.lists(
        st.floats(min_value=1e-3, max_value=1e4, allow_nan=False), min_size=1, max_size=30
    ),
    lat=st.floats(min_value=-90, max_value=90, allow_nan=False),
    lon=st.floats(min_value=-180, max_value=180, allow_nan=False),
    t0=st.floats(min_value=-1e9, max_value=2e9, allow_nan=False),
)
def test_csv_round_trip_property(steps, lat, lon, t0):
    """Any valid trace survives write_csv_trace -> read_trace unchanged (bit for bit)."""
    t = t0 + np.cumsum(steps)
    if np.any(np.diff(t) <= 0):  # rounding of huge offsets can merge steps
        return
    n = t.size
    trace = Trace(
        time_s=t,
        lat_deg=np.full(n, lat),
        lon_deg=np.full(n, lon),
        elevation_m=np.linspace(-10, 10, n),
        channels={"speed_mps": np.asarray(steps)},
    )
    back = read_trace(write_csv_trace(trace).encode())
    _assert_same_trace(trace, back)


_NMEA_ALPHABET = list(b"$GPGGARMC,.0123456789NSEW*\n")
_GPX_ALPHABET = list(b'<>/ gpxtrksegpt lat="1" lon="2" time 2020-01-01T00:00:00Z\n')


@settings(max_examples=150, deadline=None)
@given(
    data=st.one_of(
        st.binary(max_size=200),
        st.lists(st.sampled_from(_NMEA_ALPHABET), max_size=200).map(bytes),
        st.lists(st.sampled_from(_GPX_ALPHABET), max_size=200).map(lambda b: b"<gpx>" + bytes(b)),
        st.text(max_size=200).map(lambda t: ("time_s,lat_deg,lon_deg\n" + t).encode()),
    )
)
def test_any_bytes_give_a_trace_or_a_value_error(data):
    """Uploaded bytes never crash a reader with anything but ValueError."""
    try:
        trace = read_trace(data)
    except ValueError:
        return
    assert isinstance(trace, Trace) and len(trace) >= 1
