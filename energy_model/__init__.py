"""Power consumption of an electric vehicle estimated from inaccurate positioning (GNSS).

Public names are imported lazily from their modules, so ``import energy_model`` stays cheap
(cvxpy, pyproj and matplotlib load only when a function that needs them is used).
"""

from __future__ import annotations

import importlib

# name -> module (relative to this package). Each module owns its own lines.
_EXPORTS = {
    # tractive model
    "TractiveModel": "tractive",
    "GRAVITY_MPS2": "tractive",
    # velocity estimation
    "optimal_weights": "velocity",
    "weights_variance_factor": "velocity",
    "queue_size": "velocity",
    "AIR_DENSITY_KGPM3": "tractive",
    "aerodynamic_coefficient": "tractive",
    "traction_coefficient": "tractive",
    "copper_loss_coefficient": "tractive",
    "tractive_power": "tractive",
    "difference_matrix": "velocity",
    "weights_kkt": "velocity",
    "weights_qp": "velocity",
    "least_squares_slope_weights": "velocity",
    "velocity_std": "velocity",
    "queue_size_loop": "velocity",
    "velocity_series": "velocity",
    "velocity_series_times": "velocity",
    "two_point_velocity": "velocity",
    # estimator statistics
    "power_bias": "statistics",
    "power_variance": "statistics",
    "unbiased_power": "statistics",
    "power_polynomial": "statistics",
    # from positions to power
    "PowerEstimate": "consumption",
    "ipc_series": "consumption",
    "average_power": "consumption",
    "power_from_positions": "consumption",
    "accuracy_pct": "consumption",
    # parameter identification
    "IdentificationError": "identification",
    "IdentificationResult": "identification",
    "identify_parameters": "identification",
    "identify_with_fallback": "identification",
    "fit_at_fixed_km": "identification",
    "FallbackIdentification": "identification",
    # the vehicle (one definition) and its battery
    "Vehicle": "vehicle",
    "Battery": "vehicle",
    "VehicleError": "vehicle",
    "UnknownTerrainError": "vehicle",
    "parse_vehicle": "vehicle",
    "read_vehicle_file": "vehicle",
    # battery power of the vehicle in motion (the one physics), grade
    "battery_power": "power",
    "drive_force": "power",
    "electrical_power": "power",
    "unbiased_battery_power": "power",
    "terrain_force": "power",
    "grade_from_elevation": "grade",
    # calibration, trip energy, validation on real trips
    "CalibrationResult": "calibration",
    "calibrate": "calibration",
    "TripEstimate": "trip_energy",
    "estimate_trip_energy": "trip_energy",
    "acceleration_variance_target": "trip_energy",
    "sample_intervals": "trip_energy",
    "validate_motives": "studies.validation",
    # GNSS kinematics pipeline: one projection, along-track distance, speed and acceleration
    "LocalTrack": "kinematics",
    "AlongTrack": "kinematics",
    "GnssKinematics": "kinematics",
    "project_trace": "kinematics",
    "along_track": "kinematics",
    "velocity_queue": "kinematics",
    "gnss_kinematics": "kinematics",
    "can_kinematics": "kinematics",
    "rescale_kinematics": "kinematics",
    "gnss_distance_m": "kinematics",
    # GNSS preprocessing, noise from the trace, trial simulator, chapter-5 reproduction
    "geodetic_to_enu": "gnss",
    "enu_to_geodetic": "gnss",
    "trim_stages": "gnss",
    "resample": "gnss",
    "synchronise": "gnss",
    "principal_direction": "gnss",
    "project_principal": "gnss",
    "planar_velocity": "gnss",
    "ground_speed": "gnss",
    "PositionNoise": "noise",
    "estimate_position_noise": "noise",
    "auto_queue_size": "noise",
    "reference_queue_size": "noise",
    "predicted_velocity_mse": "noise",
    "motion_power": "noise",
    "derivative_weights": "noise",
    "Trial": "studies.simulation",
    "simulate_trial": "studies.simulation",
    "simulate_campaign": "studies.simulation",
    "gauss_markov": "studies.simulation",
    "Reproduction": "studies.reproduce",
    "run_reproduction": "studies.reproduce",
    # readers (energy_model.io): MOTIVES files, generic CSV / GPX / NMEA traces
    "LabTest": "io.motives",
    "read_motives_trip": "io.motives",
    "read_motives_lab": "io.motives",
    "read_motives_manifest": "io.motives",
    "list_motives_trips": "io.motives",
    "list_motives_lab": "io.motives",
    "read_lab_tests": "io.motives",
    "CsvColumns": "io.csv_trace",
    "read_csv_trace": "io.csv_trace",
    "write_csv_trace": "io.csv_trace",
    "read_gpx": "io.gpx",
    "write_gpx": "io.gpx",
    "read_nmea": "io.nmea",
    "read_trace": "io",
    # acceleration from positions (minimum-variance second-derivative filter)
    "acceleration_weights": "acceleration",
    "acceleration_weights_kkt": "acceleration",
    "acceleration_weights_qp": "acceleration",
    "acceleration_variance_factor": "acceleration",
    "acceleration_std": "acceleration",
    "acceleration_series": "acceleration",
    "acceleration_series_times": "acceleration",
    # studies: GSDC check, speed error against the SPAN reference
    "speed_error_study": "studies.gsdc",
    "run_gsdc_check": "studies.gsdc",
    "list_gsdc_pairs": "studies.gsdc",
    # trace type
    "Trace": "trace",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'energy_model' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = sorted(_EXPORTS)
