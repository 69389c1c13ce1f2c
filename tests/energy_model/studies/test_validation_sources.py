"""The validation study's calibration-source comparison (lab, road, lab + road vehicles)."""

from __future__ import annotations

import numpy as np

from energy_model.io.motives import read_lab_tests
from energy_model.studies.validation import validate_motives
from energy_model.vehicle import Vehicle

IDS = ("001", "016", "050", "074")


def test_source_comparison_reports_each_vehicle_as_its_fields(motives_dir):
    result = validate_motives(
        motives_dir,
        folds=2,
        seed=0,
        trip_ids=IDS,
        q_candidates=(2,),
        qa_candidates=(4,),
        glitch_candidates=(None,),
        speed_scale_candidates=(False,),
        compare_sources=True,
    )
    assert read_lab_tests(motives_dir)
    assert set(result["calibration_sources"]) == {"lab", "road", "both"}
    for summary in result["calibration_sources"].values():
        for method in ("can_speed", "gnss_proposed"):
            assert np.isfinite(summary[method]["median_accuracy_pct"])
    for fold in result["fold_settings"]:
        for key in ("vehicle", "vehicle_both"):
            assert Vehicle(**fold[key]).model_dump() == fold[key]
