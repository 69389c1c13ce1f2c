"""Reproduction of the thesis's chapter-5 results on simulated trials.

Pipeline per trial (thesis chapter 4.4):

1. trim the acceleration and deceleration stages on the 200 Hz reference speed; the threshold
   is ``min(0.4, 0.75 * target)`` m/s (the thesis's fixed 0.4 m/s would drop everything of the
   0.4 m/s trials, whose mean speed is 0.39 m/s);
2. GNSS latitude/longitude -> local ENU, first fix as origin, altitude dropped;
3. GNSS and reference synchronised to the slowest rate (GNSS, 5 Hz);
4. GNSS positions projected onto their first principal component;
5. ground truth: mean over the trimmed window of the summed voltage x current of the motors;
6. ``Km``, ``Kv`` shared and ``Kt`` per terrain identified on (mean reference speed, mean
   electrical power) of the 54 trials;
7. mean power per trial by each method, with the identified model of the trial's terrain:

   - ``gnss_proposed``: optimal weights with Q from Algorithm 1 fed with the Table 5.3 std and
     the thesis's target of 1 (m/s)^2 (what the thesis did);
   - ``gnss_two_point``: the two-point baseline (Q = 1);
   - ``gnss_unbiased``: as proposed, with the Hermite-corrected power for the speed-estimate
     std predicted by the noise estimated on the trace;
   - ``gnss_auto_q``: Q chosen from the trace's own noise
     (:func:`~energy_model.noise.auto_queue_size`) for a target velocity variance of
     ``AUTO_TARGET_VELOCITY_VARIANCE``;
   - ``reference_speed``: the model at the reference (EKF) speed.

   The first Q samples of each velocity series (no full queue) are left out of its mean.

Accuracy is Eq. 5.1 on the mean over the 9 trials of a terrain and speed, as Tables 5.4 and
5.5 report it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .simulation import (
    SPEEDS_MPS,
    TABLE_5_1,
    TABLE_5_3,
    TERRAINS,
    TRUE_KM,
    TRUE_KV,
    simulate_campaign,
)

METHODS = (
    "electrical",
    "gnss_proposed",
    "gnss_two_point",
    "gnss_unbiased",
    "gnss_auto_q",
    "reference_speed",
)
METHOD_LABELS = {
    "electrical": "EL MON",
    "gnss_proposed": "GNSS proposed",
    "gnss_two_point": "GNSS two-point",
    "gnss_unbiased": "GNSS unbiased",
    "gnss_auto_q": "GNSS auto-Q",
    "reference_speed": "REF speed",
}
AUTO_TARGET_VELOCITY_VARIANCE = 0.01  # [(m/s)^2]: 0.1 m/s std, a few tenths of a watt of bias

# Thesis Tables 5.4 and 5.5 (accuracy %, per terrain and target speed).
THESIS_ACCURACY = {
    # (terrain, speed): (GNSS proposed, EKF velocity, two-point baseline)
    ("grass", 0.4): (98.22, 96.83, 99.12),
    ("grass", 1.0): (91.15, 97.86, 89.72),
    ("gravel", 0.4): (94.27, 98.45, 89.58),
    ("gravel", 1.0): (85.48, 99.18, 78.30),
    ("asphalt", 0.4): (74.73, 92.97, 38.21),
    ("asphalt", 1.0): (83.84, 96.37, 76.00),
}
THESIS_MEAN_IMPROVEMENT_PTS = 9.46

# Km of the least-squares fit of Eq. 3.2 to the six means of Table 5.1 (Kt per terrain); used
# as a fixed value when Km is not identifiable from the trials (see run_reproduction).
TABLE_FIT_KM = TRUE_KM  # [W/N^2]


@dataclass(frozen=True)
class TrialResult:
    """Per-trial measures of the reproduction (SI units, powers in W)."""

    terrain: str
    target_speed_mps: float
    index: int
    mean_speed_mps: float
    distance_m: float
    n_gnss: int
    q_proposed: int
    q_auto: int
    sigma_white_m: float
    random_walk_m2ps: float
    error_mean_m: float
    error_std_m: float
    electrical_w: float
    speeds: dict = field(repr=False)  # method -> speed series used [m/s]
    sigma_v_mps: float = 0.0


@dataclass(frozen=True)
class Reproduction:
    """Result of :func:`run_reproduction`: tables shaped like the thesis's, figures, summary."""

    seed: int
    error_model: str
    tables: dict
    summary: dict
    figures: dict
    queue_study: dict
    trials: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain JSON-serialisable dict."""
        return {
            "seed": self.seed,
            "error_model": self.error_model,
            "tables": self.tables,
            "summary": self.summary,
            "queue_study": self.queue_study,
            "trials": self.trials,
            "figures": {k: str(v) for k, v in self.figures.items()},
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def format_text(self) -> str:
        """The tables as readable text."""
        return format_reproduction(self)


# --------------------------------------------------------------------------- per trial


def _process_trial(trial):
    from ..gnss import geodetic_to_enu, project_principal, synchronise, trim_stages
    from ..noise import auto_queue_size
    from ..velocity import queue_size, two_point_velocity, velocity_series

    target = trial.target_speed_mps
    sl = trim_stages(trial.ref_speed_mps, min(0.4, 0.75 * target))
    t_ref = trial.ref_time_s[sl]
    t0, t1 = float(t_ref[0]), float(t_ref[-1])
    ref_v = trial.ref_speed_mps[sl]
    from scipy.integrate import trapezoid

    distance = float(trapezoid(ref_v, t_ref))
    m_el = (trial.elec_time_s >= t0) & (trial.elec_time_s <= t1)
    electrical = float(np.mean(trial.electrical_power_w[m_el]))

    e, n, _ = geodetic_to_enu(trial.lat_deg, trial.lon_deg, trial.height_m)
    m_g = (trial.gnss_time_s >= t0) & (trial.gnss_time_s <= t1)
    t_g = trial.gnss_time_s[m_g]
    gnss_en = np.column_stack([e[m_g], n[m_g]])
    t_s, synced = synchronise(
        {
            "gnss": (t_g, gnss_en),
            "ref_speed": (t_ref, ref_v),
            "ref_pos": (t_ref, trial.ref_position_enu_m[sl]),
        }
    )
    dt = float(np.median(np.diff(t_s)))
    s = project_principal(synced["gnss"])

    # GNSS error against the reference, along the direction of motion (Table 5.3); both in the
    # site frame for this check only (the estimate itself uses the first fix as origin).
    es, ns, _ = geodetic_to_enu(
        trial.lat_deg[m_g], trial.lon_deg[m_g], trial.height_m[m_g], origin=trial.origin
    )
    gnss_site = np.column_stack([es, ns])
    ref_pos = synced["ref_pos"]
    gnss_site = np.column_stack(
        [np.interp(t_s, t_g, gnss_site[:, 0]), np.interp(t_s, t_g, gnss_site[:, 1])]
    )
    u = ref_pos[-1] - ref_pos[0]
    u = u / np.linalg.norm(u)
    err = (gnss_site - ref_pos) @ u

    mean_std = TABLE_5_3[(trial.terrain, target)][1]
    q_prop = queue_size(mean_std, dt)
    q_auto, noise = auto_queue_size(
        s, dt, AUTO_TARGET_VELOCITY_VARIANCE, strict=False, criterion="variance"
    )
    v_prop = velocity_series(s, dt, q_prop)[q_prop:]
    v_tp = two_point_velocity(s, dt)[1:]
    v_auto = velocity_series(s, dt, q_auto)[q_auto:]
    return TrialResult(
        terrain=trial.terrain,
        target_speed_mps=target,
        index=trial.index,
        mean_speed_mps=float(np.mean(ref_v)),
        distance_m=distance,
        n_gnss=int(t_s.size),
        q_proposed=q_prop,
        q_auto=q_auto,
        sigma_white_m=noise.sigma_white_m,
        random_walk_m2ps=noise.random_walk_m2ps,
        error_mean_m=float(err.mean()),
        error_std_m=float(err.std()),
        electrical_w=electrical,
        speeds={
            "gnss_proposed": v_prop,
            "gnss_two_point": v_tp,
            "gnss_auto_q": v_auto,
            "reference_speed": synced["ref_speed"],
        },
        sigma_v_mps=float(np.sqrt(noise.velocity_variance(q_prop))),
    )


def _trial_powers(res: TrialResult, model) -> dict:
    from ..statistics import unbiased_power

    out = {"electrical": res.electrical_w}
    for name in ("gnss_proposed", "gnss_two_point", "gnss_auto_q", "reference_speed"):
        out[name] = float(np.mean(model.power(res.speeds[name])))
    out["gnss_unbiased"] = float(
        np.mean(unbiased_power(model, res.speeds["gnss_proposed"], res.sigma_v_mps))
    )
    return out


# --------------------------------------------------------------------------- queue study


def queue_choice_study(
    seeds=range(8), target_velocity_variance=0.01, *, sigma_white_m=0.1, sigma_gm_m=1.1
):
    """Automatic Q against Algorithm 1 fed with the total std, on a varying-speed track.

    Speed ``0.7 + 0.3 sin(2 pi t / 20 s)`` m/s for 300 s at 5 Hz; error Gauss-Markov
    (``sigma_gm_m``, 300 s) plus white (``sigma_white_m``). Per seed: Q, speed RMSE against the
    truth at the newest sample, and realised velocity-noise variance (the filter applied to the
    error alone), for

    - ``auto``: :func:`~energy_model.noise.auto_queue_size` with ``criterion="variance"`` at
      the target;
    - ``auto_mse``: the same with ``criterion="mse", reference="newest"`` (no target: the
      least predicted mean squared error at the newest sample, where the RMSE is scored);
    - ``total_std``: Algorithm 1 fed with the total std ``hypot(sigma_white, sigma_gm)``;
    - ``best``: the Q of ``1..80`` with the least RMSE against the truth (an oracle, for
      scale).

    Returns
    -------
    dict
        ``{"target_velocity_variance": .., "seeds": .., "auto": {...}, "auto_mse": {...},
        "total_std": {...}, "best": {...}}`` with means over the seeds.
    """
    from ..noise import auto_queue_size
    from ..velocity import queue_size, velocity_series
    from .simulation import gauss_markov

    dt, n = 0.2, 1500
    rows = {"auto": [], "auto_mse": [], "total_std": [], "best": []}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        t = np.arange(n) * dt
        w = 2 * np.pi / 20.0
        speed = 0.7 + 0.3 * np.sin(w * t)
        dist = 0.7 * t + 0.3 / w * (1 - np.cos(w * t))
        err = gauss_markov(n, dt, sigma_gm_m, 300.0, rng) + rng.normal(0.0, sigma_white_m, n)
        x = dist + err
        q_auto, _ = auto_queue_size(x, dt, target_velocity_variance, criterion="variance")
        q_mse, _ = auto_queue_size(x, dt, criterion="mse", reference="newest")
        q_tot = queue_size(np.hypot(sigma_white_m, sigma_gm_m), dt, target_velocity_variance)
        rmse = {
            Q: float(np.sqrt(np.mean((velocity_series(x, dt, Q)[40:] - speed[40:]) ** 2)))
            for Q in range(1, 81)
        }
        q_best = min(rmse, key=rmse.get)
        choices = (("auto", q_auto), ("auto_mse", q_mse), ("total_std", q_tot), ("best", q_best))
        for name, Q in choices:
            v = velocity_series(dist + err, dt, Q)
            rows[name].append(
                (
                    Q,
                    float(np.sqrt(np.mean((v[40:] - speed[40:]) ** 2))),
                    float(np.var(velocity_series(err, dt, Q)[40:])),
                )
            )
    out = {"target_velocity_variance": target_velocity_variance, "seeds": len(rows["auto"])}
    for name, r in rows.items():
        a = np.array(r)
        out[name] = {
            "Q_mean": float(a[:, 0].mean()),
            "speed_rmse_mps": float(a[:, 1].mean()),
            "speed_rmse_max_mps": float(a[:, 1].max()),
            "noise_variance_mps2": float(a[:, 2].mean()),
        }
    return out


# --------------------------------------------------------------------------- main


def run_reproduction(
    seed: int = 0,
    out_dir=None,
    *,
    error_model: str = "correlated",
    trials_per_condition: int = 9,
) -> Reproduction:
    """Run the chapter-5 pipeline on a simulated campaign.

    Parameters
    ----------
    seed : int
        Campaign seed.
    out_dir : str or pathlib.Path, optional
        Where to write ``fig_5_6_fit.png``, ``fig_5_8_estimates.png`` and
        ``reproduction.json``; nothing is written when omitted.
    error_model : str
        GNSS error model of the simulator (see :mod:`energy_model.studies.simulation`).
    trials_per_condition : int
        Trials per terrain and speed (9 in the thesis).

    Returns
    -------
    Reproduction
    """
    from ..identification import identify_with_fallback
    from .simulation import true_kt

    trials = simulate_campaign(
        seed, error_model=error_model, trials_per_condition=trials_per_condition
    )
    results = [_process_trial(t) for t in trials]
    v_mean = [r.mean_speed_mps for r in results]
    p_mean = [r.electrical_w for r in results]
    labels = [r.terrain for r in results]
    # Two speeds per terrain leave Km practically unidentifiable: the residual changes by
    # hundredths of a watt along a ridge Km -> large, Kv, Kt -> small, and the optimiser
    # crawls along it until its evaluation budget runs out. identify_with_fallback then
    # retries from the fit at the Table 5.1 Km and, if that fails too, fixes Km there, fits
    # Kv and Kt per terrain and reports the ridge (profile RMSE at Km and at 10 Km).
    outcome = identify_with_fallback(
        v_mean, p_mean, labels, km_fallback=TABLE_FIT_KM, km_fallback_source="fit of Table 5.1"
    )
    fit = outcome.fit
    fit_note = outcome.note or "Km, Kv, Kt per terrain fitted (identify_parameters)"
    powers = [_trial_powers(r, fit.model(r.terrain)) for r in results]

    conditions = [(t, s) for t in TERRAINS for s in SPEEDS_MPS]
    by_cond = {
        c: [i for i, r in enumerate(results) if (r.terrain, r.target_speed_mps) == c]
        for c in conditions
    }

    def stat(values):
        a = np.asarray(values, dtype=float)
        return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0

    t51, t53, t54, t55 = [], [], [], []
    for c in conditions:
        idx = by_cond[c]
        rs = [results[i] for i in idx]
        ps = [powers[i] for i in idx]
        th = TABLE_5_1[c]
        v_m, v_s = stat([r.mean_speed_mps for r in rs])
        d_m, d_s = stat([r.distance_m for r in rs])
        p_m, p_s = stat([p["electrical"] for p in ps])
        t51.append(
            {
                "terrain": c[0],
                "speed_target_mps": c[1],
                "speed_mps": [v_m, v_s],
                "distance_m": [d_m, d_s],
                "power_w": [p_m, p_s],
                "thesis_speed_mps": [th[0], th[1]],
                "thesis_distance_m": [th[2], th[3]],
                "thesis_power_w": [th[4], th[5]],
            }
        )
        t53.append(
            {
                "terrain": c[0],
                "speed_target_mps": c[1],
                "error_mean_m": stat([r.error_mean_m for r in rs])[0],
                "error_std_m": float(
                    np.sqrt(
                        np.mean([r.error_std_m**2 + r.error_mean_m**2 for r in rs])
                        - np.mean([r.error_mean_m for r in rs]) ** 2
                    )
                ),
                "thesis_error_mean_m": TABLE_5_3[c][0],
                "thesis_error_std_m": TABLE_5_3[c][1],
                "sigma_white_m": stat([r.sigma_white_m for r in rs])[0],
                "random_walk_m2ps": stat([r.random_walk_m2ps for r in rs])[0],
                "q_proposed": int(rs[0].q_proposed),
                "q_auto_mean": stat([r.q_auto for r in rs])[0],
            }
        )
        truth = np.mean([p["electrical"] for p in ps])
        row = {"terrain": c[0], "speed_target_mps": c[1]}
        for mth in METHODS:
            mean, std = stat([p[mth] for p in ps])
            acc = (1.0 - abs(mean - truth) / abs(truth)) * 100.0
            row[mth] = {"power_w": mean, "std_w": std, "accuracy_pct": float(acc)}
        th_pm, th_ekf, th_bl = THESIS_ACCURACY[c]
        row["thesis_accuracy_pct"] = {
            "gnss_proposed": th_pm,
            "reference_speed": th_ekf,
            "gnss_two_point": th_bl,
        }
        t54.append(row)
        t55.append(
            {
                "terrain": c[0],
                "speed_target_mps": c[1],
                "baseline_accuracy_pct": row["gnss_two_point"]["accuracy_pct"],
                "proposed_accuracy_pct": row["gnss_proposed"]["accuracy_pct"],
                "variation_pts": row["gnss_proposed"]["accuracy_pct"]
                - row["gnss_two_point"]["accuracy_pct"],
                "thesis_baseline_accuracy_pct": th_bl,
                "thesis_proposed_accuracy_pct": th_pm,
                "thesis_variation_pts": round(th_pm - th_bl, 2),
            }
        )

    t52 = {
        "Km": fit.Km,
        "Kv": fit.Kv,
        "Kt": dict(fit.Kt),
        "confidence_intervals": {k: list(v) for k, v in fit.confidence_intervals.items()},
        "rmse_w": fit.rmse_w,
        "fit": fit_note,
        "true_Km": TRUE_KM,
        "true_Kv": TRUE_KV,
        "true_Kt": {t: [true_kt(t, s) for s in SPEEDS_MPS] for t in TERRAINS},
    }
    summary = {}
    for mth in METHODS[1:]:
        accs = [row[mth]["accuracy_pct"] for row in t54]
        summary[mth] = {
            "min_accuracy_pct": float(min(accs)),
            "max_accuracy_pct": float(max(accs)),
            "mean_accuracy_pct": float(np.mean(accs)),
        }
    summary["mean_improvement_pts"] = float(np.mean([r["variation_pts"] for r in t55]))
    summary["thesis"] = {
        "gnss_proposed": [74.73, 98.22],
        "gnss_two_point": [38.21, 99.12],
        "reference_speed": [92.97, 99.18],
        "mean_improvement_pts": THESIS_MEAN_IMPROVEMENT_PTS,
    }
    tables = {"5.1": t51, "5.2": t52, "5.3": t53, "5.4": t54, "5.5": t55}
    study = queue_choice_study()
    figures = {}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        figures["fig_5_6"] = _plot_fit(out / "fig_5_6_fit.png", results, powers, fit)
        figures["fig_5_8"] = _plot_estimates(out / "fig_5_8_estimates.png", t54, error_model)
    per_trial = [
        {
            "terrain": r.terrain,
            "speed_target_mps": r.target_speed_mps,
            "index": r.index,
            "mean_speed_mps": r.mean_speed_mps,
            "distance_m": r.distance_m,
            "q_proposed": r.q_proposed,
            "q_auto": r.q_auto,
            "sigma_white_m": r.sigma_white_m,
            "random_walk_m2ps": r.random_walk_m2ps,
            "power_w": p,
        }
        for r, p in zip(results, powers, strict=True)
    ]
    rep = Reproduction(
        seed=int(seed),
        error_model=error_model,
        tables=tables,
        summary=summary,
        figures=figures,
        queue_study=study,
        trials=per_trial,
    )
    if out_dir is not None:
        path = Path(out_dir) / "reproduction.json"
        path.write_text(rep.to_json())
        figures["json"] = path
    return rep


# --------------------------------------------------------------------------- figures

_COLOURS = {"grass": "tab:green", "gravel": "tab:brown", "asphalt": "tab:gray"}


def _plot_fit(path: Path, results, powers, fit) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    v = np.linspace(0.3, 1.1, 200)
    for terrain in TERRAINS:
        rs = [(r, p) for r, p in zip(results, powers, strict=True) if r.terrain == terrain]
        ax.scatter(
            [r.mean_speed_mps for r, _ in rs],
            [p["electrical"] for _, p in rs],
            s=18,
            color=_COLOURS[terrain],
            alpha=0.75,
            label=f"{terrain}: trials (electrical)",
        )
        ax.plot(
            v,
            fit.model(terrain).power(v),
            color=_COLOURS[terrain],
            lw=1.8,
            label=f"{terrain}: fit, Kt = {fit.Kt[terrain]:.2f} N",
        )
    for row in TABLE_5_1.values():
        ax.errorbar(row[0], row[4], yerr=row[5], fmt="x", color="k", ms=6, capsize=3)
    ax.plot([], [], "kx", label="thesis Table 5.1 (mean +- std)")
    ax.set_xlabel("mean speed [m/s]")
    ax.set_ylabel("mean electrical power [W]")
    ax.set_title(
        f"Achieved fit (cf. Fig. 5.6): Km = {fit.Km:.3f} W/N$^2$, Kv = {fit.Kv:.3f} N s$^2$/m$^2$, "
        f"RMSE {fit.rmse_w:.2f} W",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_estimates(path: Path, t54, error_model: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [
        "gnss_proposed",
        "gnss_two_point",
        "gnss_unbiased",
        "gnss_auto_q",
        "reference_speed",
        "electrical",
    ]
    colours = ["tab:blue", "tab:red", "tab:purple", "tab:cyan", "tab:orange", "gold"]
    fig, ax = plt.subplots(figsize=(9, 5), dpi=120)
    x = np.arange(len(t54))
    width = 0.8 / len(methods)
    # axis limit from the electrical truth: estimates far off it are clipped and labelled
    top = 1.6 * max(row["electrical"]["power_w"] + row["electrical"]["std_w"] for row in t54)
    for k, (mth, col) in enumerate(zip(methods, colours, strict=True)):
        means = [row[mth]["power_w"] for row in t54]
        stds = [row[mth]["std_w"] for row in t54]
        ax.bar(
            x - 0.4 + (k + 0.5) * width,
            means,
            width,
            yerr=stds,
            color=col,
            capsize=2,
            label=METHOD_LABELS[mth],
            edgecolor="k",
            linewidth=0.3,
        )
        for xi, m in zip(x - 0.4 + (k + 0.5) * width, means, strict=True):
            if m > top:
                ax.text(xi, top * 0.97, f"{m:.3g}", rotation=90, ha="center", va="top", fontsize=6)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{r['terrain'].capitalize()}\n{r['speed_target_mps']:g} m/s" for r in t54])
    ax.set_ylabel("mean power [W] (bar: mean over trials, whisker: std)")
    ax.set_title(
        f"Power estimate statistics (cf. Fig. 5.8), simulated trials, GNSS error '{error_model}'",
        fontsize=10,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=6, loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)
    low = min(row[m]["power_w"] for row in t54 for m in methods)
    ax.set_ylim(max(min(0.0, low), -0.3 * top), top)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- text


def _pm(pair, fmt="{:.2f}"):
    return f"{fmt.format(pair[0])} +- {fmt.format(pair[1])}"


def format_reproduction(rep: Reproduction) -> str:
    """Tables 5.1-5.5 as aligned text, with the thesis's figures alongside."""
    lines = []
    T = rep.tables
    lines.append(
        f"Reproduction of the thesis, chapter 5, on simulated trials "
        f"(seed {rep.seed}, GNSS error model '{rep.error_model}')"
    )
    lines.append("")
    lines.append(
        "Table 5.1  Speed, distance and electrical power per group of trials (ours | thesis)"
    )
    lines.append(
        f"{'terrain':8} {'v*':>4}  {'speed [m/s]':>13} {'distance [m]':>15} "
        f"{'power [W]':>15} | {'thesis power [W]':>16}"
    )
    for r in T["5.1"]:
        lines.append(
            f"{r['terrain']:8} {r['speed_target_mps']:4.1f}  {_pm(r['speed_mps']):>13} "
            f"{_pm(r['distance_m']):>15} {_pm(r['power_w']):>15} | {_pm(r['thesis_power_w']):>16}"
        )
    lines.append("")
    p = T["5.2"]
    ci = p["confidence_intervals"]
    lines.append(
        "Table 5.2  Model parameters identified on (mean reference speed, mean electrical power)"
    )
    lines.append(
        f"  Km = {p['Km']:.4f} W/N^2   95% CI [{ci['Km'][0]:.4f}, {ci['Km'][1]:.4f}]"
        f"   (simulation truth {p['true_Km']:.4f})"
    )
    lines.append(
        f"  Kv = {p['Kv']:.4f} N s^2/m^2 95% CI [{ci['Kv'][0]:.4f}, {ci['Kv'][1]:.4f}]"
        f"   (simulation truth {p['true_Kv']:.4f})"
    )
    for t, kt in p["Kt"].items():
        c = ci[f"Kt[{t}]"]
        tr = p["true_Kt"][t]
        lines.append(
            f"  Kt[{t:7}] = {kt:.3f} N  95% CI [{c[0]:.3f}, {c[1]:.3f}]"
            f"   (truth {tr[0]:.3f} at 0.4 m/s, {tr[1]:.3f} at 1 m/s)"
        )
    lines.append(f"  fit RMSE over trials: {p['rmse_w']:.2f} W")
    lines.append(f"  fit: {p['fit']}")
    lines.append("")
    lines.append(
        "Table 5.3  GNSS error along the motion vs the reference (ours | thesis), noise from the\n"
        "           trace, queue sizes (Q alg.1: Table 5.3 std, target 1 (m/s)^2, as the thesis;\n"
        f"           Q auto: trace noise, target {AUTO_TARGET_VELOCITY_VARIANCE} (m/s)^2)"
    )
    lines.append(
        f"{'terrain':8} {'v*':>4} {'mean [m]':>9} {'std [m]':>8} | {'mean':>5} {'std':>5}"
        f"  {'white [m]':>9} {'q [m2/s]':>9} {'Q alg.1':>7} {'Q auto':>7}"
    )
    for r in T["5.3"]:
        lines.append(
            f"{r['terrain']:8} {r['speed_target_mps']:4.1f} {r['error_mean_m']:9.2f} "
            f"{r['error_std_m']:8.2f} | {r['thesis_error_mean_m']:5.2f} "
            f"{r['thesis_error_std_m']:5.2f}"
            f"  {r['sigma_white_m']:9.3f} {r['random_walk_m2ps']:9.4f} {r['q_proposed']:7d}"
            f" {r['q_auto_mean']:7.1f}"
        )
    lines.append("")
    lines.append("Table 5.4  Mean power [W] and accuracy (Eq. 5.1) [%] per terrain and speed")
    head = f"{'terrain':8} {'v*':>4} {'EL MON':>7}"
    for m in METHODS[1:]:
        head += f" {METHOD_LABELS[m]:>20}"
    lines.append(head)
    for r in T["5.4"]:
        s = f"{r['terrain']:8} {r['speed_target_mps']:4.1f} {r['electrical']['power_w']:7.2f}"
        for m in METHODS[1:]:
            s += f" {r[m]['power_w']:9.2f} ({r[m]['accuracy_pct']:6.2f} %)"
        lines.append(s)
    lines.append("  thesis accuracy [%]: GNSS proposed / EKF velocity / two-point")
    for r in T["5.4"]:
        th = r["thesis_accuracy_pct"]
        lines.append(
            f"  {r['terrain']:8} {r['speed_target_mps']:3.1f}  {th['gnss_proposed']:6.2f}"
            f" / {th['reference_speed']:6.2f} / {th['gnss_two_point']:6.2f}"
        )
    lines.append("")
    lines.append(
        "Table 5.5  Accuracy of baseline (BL, two-point) and proposed method (PM) [%] "
        "(ours | thesis)"
    )
    lines.append(
        f"{'terrain':8} {'v*':>4} {'BL':>7} {'PM':>7} {'var.':>7} | {'BL':>6} {'PM':>6} {'var.':>6}"
    )
    for r in T["5.5"]:
        lines.append(
            f"{r['terrain']:8} {r['speed_target_mps']:4.1f} {r['baseline_accuracy_pct']:7.2f} "
            f"{r['proposed_accuracy_pct']:7.2f} {r['variation_pts']:7.2f} | "
            f"{r['thesis_baseline_accuracy_pct']:6.2f} {r['thesis_proposed_accuracy_pct']:6.2f} "
            f"{r['thesis_variation_pts']:6.2f}"
        )
    s = rep.summary
    lines.append("")
    lines.append("Summary: accuracy range over the six groups [%] (ours | thesis)")
    th = s["thesis"]
    for m in ("gnss_proposed", "gnss_two_point", "gnss_unbiased", "gnss_auto_q", "reference_speed"):
        ours = f"{s[m]['min_accuracy_pct']:6.2f} - {s[m]['max_accuracy_pct']:6.2f}"
        theirs = f"{th[m][0]:.2f} - {th[m][1]:.2f}" if m in th else "(not in thesis)"
        lines.append(f"  {METHOD_LABELS[m]:15} {ours} | {theirs}")
    lines.append(
        f"  mean improvement of proposed over two-point: {s['mean_improvement_pts']:.2f} points"
        f" | {th['mean_improvement_pts']:.2f}"
    )
    q = rep.queue_study
    lines.append("")
    lines.append(
        f"Automatic Q vs Algorithm 1 on the total std (varying speed, Gauss-Markov + white error,"
        f" target {q['target_velocity_variance']} (m/s)^2, {q['seeds']} seeds):"
    )
    labels = (
        ("auto", "auto Q, variance"),
        ("auto_mse", "auto Q, least MSE"),
        ("total_std", "Alg. 1, total std"),
        ("best", "best Q (oracle)"),
    )
    for name, label in labels:
        if name not in q:
            continue
        r = q[name]
        lines.append(
            f"  {label:19} mean Q {r['Q_mean']:5.1f}  speed RMSE {r['speed_rmse_mps']:.3f} m/s "
            f"(worst {r['speed_rmse_max_mps']:.3f})  velocity-noise variance "
            f"{r['noise_variance_mps2']:.4f} (m/s)^2"
        )
    if rep.figures:
        lines.append("")
        lines.append("Figures:")
        for k, v in rep.figures.items():
            lines.append(f"  {k}: {v}")
    return "\n".join(lines)
