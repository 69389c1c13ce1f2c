"""Figures of a scenario's results (matplotlib, Agg backend, PNG files).

``sweep_<axis>.png``, one per sweep axis with more than one value: energy drawn [kWh], total
time [min], final SoC [%] (or, with many queries, medians and charging stops) and the feasible
share of the queries against the axis, in the display units of
:class:`scenarios.loading.SweepAxis`. ``soc_along_route.png``: the state of charge against
distance along the route of one query, from :func:`scenarios.replay.soc_profile` (the
planner's own walk simulation, so the plotted SoC is the planner's).
"""

from __future__ import annotations

import math
from pathlib import Path

from .loading import SweepAxis
from .replay import soc_profile

__all__ = ["write_plots"]


def write_plots(result, out) -> dict[str, Path]:
    """Draw the figures of a computed scenario as PNG files into ``out``.

    One figure per sweep axis with more than one value (``sweep_<axis>.png``: energy, total
    time, final SoC or charging stops, and the feasible share against the axis) and the state
    of charge along the route of the ``[plots] soc_query`` query (``soc_along_route.png``,
    replayed by :func:`scenarios.replay.soc_profile`).

    Parameters
    ----------
    result : scenarios.sweep.ScenarioResult
        The computed scenario.
    out : pathlib.Path
        Existing output directory.

    Returns
    -------
    dict of str to pathlib.Path
        Plot name -> file.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib import pyplot

    out = Path(out)
    files: dict[str, Path] = {}
    scenario = result.scenario
    axes = [a for a in scenario.axes if len(a.values) > 1]
    for axis in axes:
        fig = _axis_figure(pyplot, result, axis, [a for a in axes if a is not axis])
        if fig is None:
            continue
        name = f"sweep_{axis.key.replace('.', '_')}"
        p = out / f"{name}.png"
        fig.savefig(p, dpi=100)
        pyplot.close(fig)
        files[name] = p
    fig = _soc_figure(pyplot, result)
    if fig is not None:
        p = out / "soc_along_route.png"
        fig.savefig(p, dpi=100)
        pyplot.close(fig)
        files["soc_along_route"] = p
    return files


def _axis_figure(pyplot, result, axis: SweepAxis, others: list[SweepAxis]):
    rows = [r for r in result.rows if axis.key in r["_params"]]
    if not rows:
        return None
    queries = list(dict.fromkeys(r["query"] for r in rows))
    others = [o for o in others if any(o.key in r["_params"] for r in rows)]

    def other_key(r):
        return tuple(r["_params"].get(o.key) for o in others)

    def other_label(k):
        return ", ".join(o.describe(v) for o, v in zip(others, k, strict=False) if v is not None)

    per_series = len({(r["query"], other_key(r)) for r in rows}) <= 12

    def group_label(k, rs):
        return other_label(k) or ", ".join(dict.fromkeys(r["query"] for r in rs))

    fig, ax = pyplot.subplots(2, 2, figsize=(13, 7.5))
    (a_e, a_t), (a_s, a_f) = ax
    xs_all = sorted(axis.values)
    if per_series:
        series: dict = {}
        for r in rows:
            series.setdefault((r["query"], other_key(r)), []).append(r)
        others_seen: dict = {}
        for (qn, ok), rs in series.items():
            rs = sorted(rs, key=lambda r: r["_params"][axis.key])
            x = [axis.display(r["_params"][axis.key]) for r in rs]
            label = qn + (f" ({other_label(ok)})" if other_label(ok) else "")

            def col(name, scale, rs=rs):
                return [
                    r[name] * scale if r["feasible"] and r[name] is not None else math.nan
                    for r in rs
                ]

            color = f"C{queries.index(qn) % 10}"
            k = others_seen.setdefault(ok, len(others_seen))
            style = {
                "color": color,
                "ls": ("-", "--", ":", "-.")[k % 4],
                "marker": ("o", "s", "^", "D", "v")[k % 5],
            }
            a_e.plot(x, col("energy_wh", 1e-3), label=label, **style)
            a_t.plot(x, col("total_time_s", 1 / 60), **style)
            a_s.plot(x, col("soc_final", 100), **style)
            infeasible = [xi for xi, r in zip(x, rs, strict=True) if not r["feasible"]]
            if infeasible:
                a_e.plot(infeasible, [0] * len(infeasible), "x", color=color, ms=9)
        a_e.set_title("energy drawn (x: infeasible)")
        a_t.set_title("total time (drive + charge)")
        a_s.set_title("final state of charge")
    else:
        groups: dict = {}
        for r in rows:
            groups.setdefault(other_key(r), []).append(r)
        common_counts = []
        for ok, rs in groups.items():
            # medians over the queries feasible at every value where any is feasible, so
            # that the curves compare the same trips
            by_v = {v: [r for r in rs if r["_params"][axis.key] == v] for v in xs_all}
            live = [v for v in xs_all if any(r["feasible"] for r in by_v[v])]
            common = set(r["query"] for r in rs)
            for v in live:
                common &= {r["query"] for r in by_v[v] if r["feasible"]}
            common_counts.append(len(common))
            x, e, t, st = [], [], [], []
            for v in xs_all:
                sel = [r for r in by_v[v] if r["feasible"] and r["query"] in common]
                x.append(axis.display(v))
                e.append(_median([r["energy_wh"] * 1e-3 for r in sel]))
                t.append(_median([r["total_time_s"] / 60 for r in sel]))
                st.append(_median([r["n_charging_stops"] for r in sel]))
            label = group_label(ok, rs)
            line = a_e.plot(x, e, marker="o", label=label)[0]
            a_t.plot(x, t, marker="o", color=line.get_color())
            a_s.plot(x, st, marker="o", color=line.get_color())
        n_c = min(common_counts) if common_counts else 0
        what = f"median over the {n_c} queries feasible at each value shown"
        a_e.set_title(f"energy drawn\n{what}", fontsize=10)
        a_t.set_title(f"total time (drive + charge)\n{what}", fontsize=10)
        a_s.set_title(f"charging stops\n{what}", fontsize=10)
    # feasible share over queries
    groups2: dict = {}
    for r in rows:
        groups2.setdefault(other_key(r), []).append(r)
    for ok, rs in groups2.items():
        x, f = [], []
        for v in xs_all:
            sel = [r for r in rs if r["_params"][axis.key] == v]
            if sel:
                x.append(axis.display(v))
                f.append(100.0 * sum(r["feasible"] for r in sel) / len(sel))
        a_f.plot(x, f, marker="o", label=group_label(ok, rs))
    a_f.set_title(f"feasible share of {len(queries)} queries")
    a_f.set_ylim(-5, 105)
    a_e.set_ylabel("energy [kWh]")
    a_t.set_ylabel("time [min]")
    a_s.set_ylabel("final SoC [%]" if per_series else "stops")
    a_f.set_ylabel("feasible [%]")
    for a in (a_e, a_t, a_s, a_f):
        a.set_xlabel(axis.label)
        a.grid(True, alpha=0.3)
    handles, labels = a_e.get_legend_handles_labels()
    if len(groups2) > 1 and per_series:
        a_f.legend(fontsize=8)
    fig.suptitle(f"{result.scenario.name}: sweep of {axis.label}")
    if labels:
        fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    # fixed margins: tight_layout costs more than drawing the figure
    fig.subplots_adjust(
        left=0.06, right=0.78 if labels else 0.98, bottom=0.08, top=0.88, hspace=0.45, wspace=0.22
    )
    return fig


def _median(values):
    values = sorted(v for v in values if v is not None)
    if not values:
        return math.nan
    m = len(values) // 2
    return values[m] if len(values) % 2 else 0.5 * (values[m - 1] + values[m])


def _soc_figure(pyplot, result):
    scenario = result.scenario
    rows = [r for r in result.rows if r["query"] == scenario.soc_query]
    if not rows:
        return None
    swept = [a for a in scenario.axes if a.key in rows[0]["_params"] and len(a.values) > 1]
    lead = swept[0] if swept else None
    fixed = {}
    for a in swept[1:]:  # other axes at the value with the most feasible routes
        counts = [
            sum(r["feasible"] for r in rows if r["_params"].get(a.key) == v) for v in a.values
        ]
        fixed[a.key] = a.values[counts.index(max(counts))]
    chosen = [r for r in rows if all(r["_params"].get(k) == v for k, v in fixed.items())]
    chosen = chosen[:8]
    networks = result.networks
    fig, ax = pyplot.subplots(figsize=(9, 5))
    drawn = 0
    soc_min = None
    for r in chosen:
        if not r["feasible"] or not r["path"]:
            continue
        network = networks[r["_network_key"]]
        prof = soc_profile(network, r["_vehicle"], r["_battery"], r["payload_kg"], r["_answer"])
        label = lead.describe(r["_params"][lead.key]) if lead else r["query"]
        ax.plot(prof["distance_km"], [100 * s for s in prof["soc"]], marker=".", label=label)
        soc_min = r["_battery"].soc_min
        drawn += 1
    if not drawn:
        pyplot.close(fig)
        return None
    if soc_min is not None:
        ax.axhline(100 * soc_min, color="k", ls="--", lw=1, label="reserve (soc_min)")
    q = next(q for q in scenario.queries if q.name == scenario.soc_query)
    by_key = {a.key: a for a in swept}
    extra = ", ".join(by_key[k].describe(v) for k, v in fixed.items())
    ax.set_title(
        f"{scenario.name}: SoC along route {q.name} ({q.origin} \u2192 {q.destination})"
        + (f"\n{extra}" if extra else "")
    )
    ax.set_xlabel("distance along route [km]")
    ax.set_ylabel("state of charge [%]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.09, right=0.97, bottom=0.11, top=0.86)
    return fig
