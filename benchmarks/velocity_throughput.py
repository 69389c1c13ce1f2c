"""Throughput of power-from-positions: optimal weights + Eq. 3.2 on 10^7 position samples.

Three estimators on the same synthetic GNSS track (straight line, i.i.d. Gaussian noise,
5 Hz), each producing the velocity and the instantaneous power of every sample:

- ours: ``energy_model.velocity_series`` (optimal weights, Eq. 3.37, one convolution) then
  ``TractiveModel.power`` (Eq. 3.2), vectorised numpy, one thread;
- naive: a per-sample Python loop (queue slice, weights dot product, Eq. 3.2 per sample),
  timed on a subset (``--loop-samples``) and scaled linearly to the full size;
- savgol: ``scipy.signal.savgol_filter(x, Q+1, 1, deriv=1, delta=dt)`` (the same linear
  least-squares slope, centred instead of causal) then the same Eq. 3.2.

Each timing is the best of ``--repeat`` runs (the machine may be shared). BLAS threads are
irrelevant here (no matrix products), and the numpy paths run on one core.

Usage: ``python benchmarks/velocity_throughput.py [--samples N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from energy_model.tractive import TractiveModel  # noqa: E402
from energy_model.velocity import optimal_weights, queue_size, velocity_series  # noqa: E402

GOALS = {"vs_loop": 100.0, "vs_savgol": 1.0, "samples_per_s": 50e6}


def _best(fn, repeat):
    best = float("inf")
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def ours(model, x, dt, Q):
    return model.power(velocity_series(x, dt, Q))


def naive(model, x, dt, Q):
    """Per-sample loop: the queue of the newest Q+1 samples, weights, Eq. 3.2."""
    phi = optimal_weights(Q)
    km, kv, kt = model.Km, model.Kv, model.Kt
    n = x.shape[0]
    out = np.empty(n - Q)
    for i in range(Q, n):
        queue = x[i - Q : i + 1][::-1]  # newest first
        v = float(phi @ queue) / dt
        f = kv * v * v + kt
        out[i - Q] = km * f * f + f * v
    return out


def savgol(model, x, dt, Q):
    from scipy.signal import savgol_filter

    return model.power(savgol_filter(x, Q + 1, 1, deriv=1, delta=dt))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10**7, help="position samples")
    parser.add_argument(
        "--loop-samples", type=int, default=200_000, help="samples timed for the naive loop"
    )
    parser.add_argument("--repeat", type=int, default=5, help="best of this many runs")
    parser.add_argument("--dt", type=float, default=0.2, help="sampling interval [s]")
    parser.add_argument("--sigma-x", type=float, default=1.12, help="position noise std [m]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)

    n, dt = int(args.samples), float(args.dt)
    Q = queue_size(args.sigma_x, dt)
    model = TractiveModel(Km=0.848, Kv=1.698, Kt=8.98)
    rng = np.random.default_rng(0)
    speed = 0.96
    x = speed * dt * np.arange(n) + rng.normal(0.0, args.sigma_x, n)

    t_ours, p_ours = _best(lambda: ours(model, x, dt, Q), args.repeat)
    t_savgol, p_savgol = _best(lambda: savgol(model, x, dt, Q), args.repeat)
    # the velocity stage alone, for both
    from scipy.signal import savgol_filter

    t_vel_ours, _ = _best(lambda: velocity_series(x, dt, Q), args.repeat)
    t_vel_savgol, _ = _best(lambda: savgol_filter(x, Q + 1, 1, deriv=1, delta=dt), args.repeat)
    m = min(int(args.loop_samples), n)
    xs = x[:m]
    t_loop_sub, p_loop = _best(lambda: naive(model, xs, dt, Q), max(1, min(args.repeat, 3)))
    t_loop = t_loop_sub * (n - Q) / (m - Q)

    # the three agree: loop equals ours sample by sample; savgol (centred) equals ours
    # shifted by Q/2 samples when Q+1 is odd, and is the same filter family otherwise
    loop_err = float(np.max(np.abs(p_loop - p_ours[Q:m])))
    mean_ours = float(p_ours[Q:].mean())
    mean_savgol = float(p_savgol[Q:-Q].mean())

    result = {
        "samples": n,
        "Q": Q,
        "dt_s": dt,
        "ours_s": t_ours,
        "ours_samples_per_s": n / t_ours,
        "savgol_s": t_savgol,
        "savgol_samples_per_s": n / t_savgol,
        "loop_s_scaled": t_loop,
        "loop_samples_timed": m,
        "loop_samples_per_s": (m - Q) / t_loop_sub,
        "ratio_vs_loop": t_loop / t_ours,
        "ratio_vs_savgol": t_savgol / t_ours,
        "velocity_only_ours_s": t_vel_ours,
        "velocity_only_savgol_s": t_vel_savgol,
        "velocity_only_ratio_vs_savgol": t_vel_savgol / t_vel_ours,
        "goals": GOALS,
        "goals_met": {
            "vs_loop": t_loop / t_ours >= GOALS["vs_loop"],
            "vs_savgol": t_savgol / t_ours >= GOALS["vs_savgol"],
            "samples_per_s": n / t_ours >= GOALS["samples_per_s"],
        },
        "check": {
            "max_abs_diff_loop_vs_ours_w": loop_err,
            "mean_power_ours_w": mean_ours,
            "mean_power_savgol_w": mean_savgol,
            "true_power_w": model.power(speed),
        },
        "repeat": args.repeat,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"power from {n:,} position samples, dt = {dt} s, Q = {Q} (best of {args.repeat})")
    print(
        f"  ours   (velocity_series + Eq. 3.2): {t_ours * 1e3:9.1f} ms  "
        f"{n / t_ours / 1e6:8.1f} M samples/s"
    )
    print(
        f"  savgol (savgol_filter + Eq. 3.2)  : {t_savgol * 1e3:9.1f} ms  "
        f"{n / t_savgol / 1e6:8.1f} M samples/s   ours is {t_savgol / t_ours:6.2f}x faster"
    )
    print(
        f"  loop   (per-sample Python loop)   : {t_loop * 1e3:9.1f} ms  "
        f"{(m - Q) / t_loop_sub / 1e6:8.3f} M samples/s   ours is {t_loop / t_ours:6.0f}x faster"
    )
    print(f"         (loop timed on {m:,} samples and scaled linearly to {n:,})")
    print(
        f"  velocity stage alone: ours {t_vel_ours * 1e3:.1f} ms, "
        f"savgol {t_vel_savgol * 1e3:.1f} ms ({t_vel_savgol / t_vel_ours:.2f}x)"
    )
    print(
        f"  goals: >= {GOALS['vs_loop']:.0f}x loop: {result['goals_met']['vs_loop']}, "
        f">= {GOALS['vs_savgol']:.0f}x savgol: {result['goals_met']['vs_savgol']}, "
        f">= {GOALS['samples_per_s'] / 1e6:.0f} M samples/s: {result['goals_met']['samples_per_s']}"
    )
    print(
        f"  check: loop vs ours max |dP| = {loop_err:.2e} W; mean power ours {mean_ours:.3f} W, "
        f"savgol {mean_savgol:.3f} W, true {model.power(speed):.3f} W"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
