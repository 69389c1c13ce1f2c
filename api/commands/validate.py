"""``evplan validate``: the real-data checks (MOTIVES trip energy, GSDC speed error)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

HELP = "validate on real data: MOTIVES trip energy (k-fold) or GSDC speed error"
DESCRIPTION = """\
  evplan validate motives --data DIR --json [--folds 5] [--seed 0] [--plot PATH]
      k-fold cross-validation of trip energy over the MOTIVES road trips: every trip is
      scored with a vehicle calibrated on the other folds, and the GNSS design settings are
      chosen inside the training folds. Accuracy per trip is Eq. 5.1 against the measured
      energy sum(power_w * 1 s)/3600. Methods: gnss_proposed, gnss_two_point,
      gnss_unbiased, can_speed, wh_per_km. Prints one JSON object
      {"trips", "folds", "methods": {NAME: {"median_accuracy_pct", "mean_accuracy_pct",
      "worst_accuracy_pct", ...}}, ...}; --plot writes predicted vs measured (PNG).
      Takes a few minutes on all 104 trips; --trips N uses the first N.

  evplan validate motives --data DIR --model-study --json
      The same folds for model variants (regeneration fade or cap, a moving-only load,
      trip-energy calibration objectives, an ambient-temperature climate load) with CAN
      speed and GNSS kinematics, plus in-sample fits (calibrated on the scored trips).

  evplan validate gsdc --data DIR --json
      Speed error of the estimators on the GSDC phone drives against the SPAN reference.

--data defaults to $EVPLAN_MOTIVES (motives) or $EVPLAN_GSDC (gsdc).
"""


def add_arguments(parser) -> None:
    parser.add_argument("dataset", choices=("motives", "gsdc"), help="which check to run")
    parser.add_argument("--data", metavar="DIR", default=None, help="data folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--folds", type=int, default=5, help="number of folds (motives)")
    parser.add_argument("--seed", type=int, default=0, help="fold shuffle seed (motives)")
    parser.add_argument(
        "--trips", type=int, default=None, metavar="N", help="use only the first N trips"
    )
    parser.add_argument(
        "--no-source-comparison",
        action="store_true",
        help="skip the lab / road / both calibration comparison (motives)",
    )
    parser.add_argument("--plot", metavar="PATH", default=None, help="PNG of the results")
    parser.add_argument("--full", action="store_true", help="include per-trip rows in JSON")
    parser.add_argument(
        "--model-study",
        action="store_true",
        help="cross-validate model variants instead of the pipeline (motives)",
    )


_ENV = {"motives": "EVPLAN_MOTIVES", "gsdc": "EVPLAN_GSDC"}


def _data_dir(args) -> Path:
    env = _ENV[args.dataset]
    value = args.data or os.environ.get(env)
    if not value:
        raise ValueError(f"--data DIR is required for {args.dataset} (or set {env})")
    d = Path(value)
    if not d.is_dir():
        raise ValueError(f"--data: not a directory: {value}")
    return d


def _progress(msg: str) -> None:
    print(f"evplan validate: {msg}", file=sys.stderr, flush=True)


def _run_motives(args, d: Path) -> int:
    from energy_model.io.motives import list_motives_trips
    from energy_model.studies.validation import plot_validation, validate_motives

    if args.trips is not None and args.trips < args.folds:
        raise ValueError(f"--trips {args.trips} is fewer than --folds {args.folds}")
    ids = None
    if args.trips is not None:
        ids = list(list_motives_trips(d))[: args.trips]
    if args.model_study:
        return _run_model_study(args, d, ids)
    result = validate_motives(
        d,
        folds=args.folds,
        seed=args.seed,
        trip_ids=ids,
        compare_sources=not args.no_source_comparison,
        progress=None if args.json else _progress,
    )
    if args.plot:
        plot_validation(result, args.plot)
    if args.json:
        out = dict(result)
        if not args.full:
            out.pop("per_trip")
            for f in out["fold_settings"]:
                f.pop("training_mean_accuracy_pct", None)
        print(json.dumps(out))
        return 0
    print(f"{result['trips']} trips, {result['folds']} folds (seed {result['seed']})")
    print(f"truth: {result['truth']}")
    print(f"{'method':22s} {'median %':>9s} {'mean %':>8s} {'worst %':>8s}")
    for name, s in result["methods"].items():
        print(
            f"{name:22s} {s['median_accuracy_pct']:9.2f} {s['mean_accuracy_pct']:8.2f} "
            f"{s['worst_accuracy_pct']:8.2f}"
        )
    for src, d_ in result["calibration_sources"].items():
        s = d_["can_speed"]
        g = d_["gnss_proposed"]
        print(
            f"calibrated on {src:5s}: can_speed median {s['median_accuracy_pct']:.2f} % "
            f"(worst {s['worst_accuracy_pct']:.2f}), gnss_proposed median "
            f"{g['median_accuracy_pct']:.2f} % (worst {g['worst_accuracy_pct']:.2f})"
        )
    if args.plot:
        print(f"plot written to {args.plot}")
    return 0


def _run_model_study(args, d: Path, ids) -> int:
    from energy_model.studies.model_study import run_model_study

    result = run_model_study(
        d,
        folds=args.folds,
        seed=args.seed,
        trip_ids=ids,
        progress=None if args.json else _progress,
    )
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['trips']} trips, {result['folds']} folds (seed {result['seed']})")
    print("accuracy median / mean / worst [%], cross-validated")
    print(f"{'variant':26s} {'can_speed':>22s} {'gnss_proposed':>22s}")

    def fmt(s):
        return (
            f"{s['median_accuracy_pct']:6.2f} {s['mean_accuracy_pct']:6.2f} "
            f"{s['worst_accuracy_pct']:6.2f}"
        )

    for name, by_src in result["cross_validated"].items():
        print(f"{name:26s} {fmt(by_src['can_speed']):>22s} {fmt(by_src['gnss_proposed']):>22s}")
    for name, by_src in result["in_sample_fit"].items():
        label = f"in-sample {name}"
        print(f"{label:26s} {fmt(by_src['can_speed']):>22s} {fmt(by_src['gnss_proposed']):>22s}")
    off = result["trip_offset_w"]
    print(
        f"trip-level mean power error of the baseline (CAN speed): std {off['std']:.0f} W, "
        f"10-90 % {off['p10']:.0f} to {off['p90']:.0f} W"
    )
    return 0


def _run_gsdc(args, d: Path) -> int:
    try:
        from energy_model.studies.gsdc import run_gsdc_check
    except ImportError:
        print(
            "evplan validate: error: the GSDC check is unavailable in this installation "
            "(energy_model.studies.gsdc.run_gsdc_check not found)",
            file=sys.stderr,
        )
        return 2
    result = run_gsdc_check(d)
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result.get("summary", result), indent=2))
    return 0


def run(args) -> int:
    if args.folds < 2:
        raise ValueError(f"--folds must be at least 2, got {args.folds}")
    d = _data_dir(args)
    if args.dataset == "motives":
        return _run_motives(args, d)
    return _run_gsdc(args, d)
