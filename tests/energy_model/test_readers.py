"""Readers: MOTIVES files against the manifest, generic CSV / GPX / NMEA round trips."""

from __future__ import annotations

import gzip
import io

import numpy as np
import pytest
from numpy.testing import assert_allclose

from energy_model.readers import (
    LabTest,
    list_motives_lab,
    list_motives_trips,
    read_motives_lab,
    read_motives_manifest,
    read_motives_trip,
)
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
