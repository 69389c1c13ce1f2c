"""``evplan reproduce``: the thesis's chapter-5 results on simulated trials."""

from __future__ import annotations

HELP = "reproduce the thesis's Tables 5.1-5.5 and Figs. 5.6/5.8 on simulated trials"
DESCRIPTION = """\
Simulate the thesis's campaign (3 terrains x 2 speeds x 9 trials; GNSS 5 Hz, electrical
monitoring 1 Hz, reference speed 200 Hz; GNSS error statistics of Table 5.3), run the
chapter-5 pipeline (trim, ENU, synchronise, principal axis, velocity by the optimal weights,
two-point baseline, unbiased estimator, automatic queue size, reference speed, parameter
identification) and print tables shaped like Tables 5.1-5.5 beside the thesis's figures.

With --out, writes fig_5_6_fit.png (achieved fit), fig_5_8_estimates.png (estimate
statistics) and reproduction.json there.

examples:
  evplan reproduce --out results
  evplan reproduce --seed 3 --error-model uniform --json
"""


def add_arguments(parser) -> None:
    parser.add_argument("--out", metavar="DIR", help="directory for the PNG figures and JSON")
    parser.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    parser.add_argument(
        "--error-model",
        default="correlated",
        choices=["gaussian", "biased", "uniform", "correlated"],
        help="GNSS error model of the simulator (default: correlated)",
    )
    parser.add_argument(
        "--trials",
        type=int,
        default=9,
        metavar="N",
        help="trials per terrain and speed (default 9, as in the thesis)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from energy_model.studies.reproduce import run_reproduction

    if args.trials < 1:
        raise ValueError(f"--trials must be a positive integer, got {args.trials}")
    rep = run_reproduction(
        seed=args.seed,
        out_dir=args.out,
        error_model=args.error_model,
        trials_per_condition=args.trials,
    )
    if args.json:
        print(rep.to_json())
    else:
        print(rep.format_text())
    return 0
