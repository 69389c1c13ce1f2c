"""Per-edge consumption observed from GNSS traversals, blended with the model's edge energies.

An :class:`ObservationStore` keeps, per directed edge ``(source, target)`` and payload class,
the running mean of the observed battery energy of a traversal and its count (Welford's
algorithm: count ``n``, mean, ``M2`` = sum of squared deviations).

**Payload classes.** Fixed-width bins of the payload: class ``k = floor(payload_kg / w)`` with
``w = payload_bin_kg`` (default 250 kg), so the empty vehicle is class 0 and a 1.1 t load with
the default width is class 4, covering ``[1000, 1250)`` kg.

**Blend rule (shrinkage).** For an edge with ``n`` observations of mean ``m_obs`` in the query's
payload class and model energy ``e_model``,

    e = w * m_obs + (1 - w) * e_model,   w = n / (n + n0),

with ``n0 = prior_count`` (default 3): one observed traversal moves the edge a quarter of the way
to the observation, twelve observations 80 %; as ``n`` grows the observation takes over. Edges
without observations in that class keep the model's value. ``n0 = 0`` overrides the model with
any observation.

:func:`observations_from_trace` turns a recorded GNSS traversal (an
:class:`energy_model.trace.Trace`) into per-edge observations: samples are mapped to local metres
with the network's own projection, matched to directed edges by a small Viterbi search (nearest
edges, continuity along the network, monotone progress along an edge, which also fixes the
direction of travel), and the energy of each complete traversal is the integral of the battery
power estimated from the positions by :func:`energy_model.kinematics.gnss_kinematics` (optimal
velocity weights, acceleration filter, grade) and the extended model
(:func:`energy_model.power.battery_power`) with the matched edge's terrain.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from energy_model.checks import finite_number

__all__ = ["ObservationStore", "observations_from_trace"]


class ObservationStore:
    """Running means of observed edge energies per (edge, direction, payload class).

    Parameters
    ----------
    payload_bin_kg : float
        Width of the payload classes [kg] (> 0).
    prior_count : float
        Shrinkage strength ``n0`` of the blend rule (>= 0) [-].
    """

    def __init__(self, payload_bin_kg: float = 250.0, prior_count: float = 3.0):
        self.payload_bin_kg = finite_number("payload_bin_kg", payload_bin_kg, positive=True)
        self.prior_count = finite_number("prior_count", prior_count, nonnegative=True)
        self._stats: dict[tuple[str, str, int], list] = {}  # key -> [n, mean, M2]

    # ------------------------------------------------------------------ recording
    def payload_class(self, payload_kg: float) -> int:
        """Class ``floor(payload_kg / payload_bin_kg)`` of a payload [kg]."""
        p = finite_number("payload_kg", payload_kg, nonnegative=True)
        return int(math.floor(p / self.payload_bin_kg))

    def record(self, source, target, payload_kg, energy_wh, count=1) -> None:
        """Add ``count`` traversals of mean energy ``energy_wh`` [Wh] of edge source -> target.

        ``count > 1`` merges a batch whose individual values are unknown (Chan's update with
        the batch's own spread taken as zero).
        """
        if not isinstance(source, str) or not source or not isinstance(target, str) or not target:
            raise ValueError(f"source and target must be node ids, got {source!r}, {target!r}")
        x = finite_number("energy_wh", energy_wh)
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"count must be a positive integer, got {count!r}")
        key = (source, target, self.payload_class(payload_kg))
        st = self._stats.setdefault(key, [0, 0.0, 0.0])
        n_a, mean_a, m2_a = st
        n_b = int(count)
        n = n_a + n_b
        delta = x - mean_a
        st[0] = n
        st[1] = mean_a + delta * n_b / n
        st[2] = m2_a + delta * delta * n_a * n_b / n

    def record_many(self, observations: Iterable[dict]) -> int:
        """Record dicts with ``source``, ``target``, ``payload_kg``, ``energy_wh`` (``count``).

        Returns the number of observations recorded.
        """
        k = 0
        for i, ob in enumerate(observations):
            try:
                self.record(ob["source"], ob["target"], ob.get("payload_kg", 0.0),
                            ob["energy_wh"], ob.get("count", 1))  # fmt: skip
            except KeyError as exc:
                raise ValueError(f"observations[{i}]: missing field {exc.args[0]!r}") from None
            except ValueError as exc:
                raise ValueError(f"observations[{i}]: {exc}") from None
            k += 1
        return k

    def stats(self, source, target, payload_kg=0.0):
        """``(count, mean_wh, variance_wh2)`` of an edge in a payload class (sample variance)."""
        st = self._stats.get((source, target, self.payload_class(payload_kg)))
        if st is None:
            return 0, math.nan, math.nan
        n, mean, m2 = st
        return n, mean, (m2 / (n - 1) if n > 1 else math.nan)

    def __len__(self) -> int:
        return len(self._stats)

    # ------------------------------------------------------------------ blending
    def blend_weight(self, count) -> float:
        """``w = n / (n + n0)`` [-]."""
        n = float(count)
        if n <= 0:
            return 0.0
        return n / (n + self.prior_count)

    def apply(self, network, energy_wh, payload_kg: float) -> np.ndarray:
        """Blend observations into the model's edge energies.

        Parameters
        ----------
        network : planner.network.Network or anything ``load_network`` accepts
            Gives ``edge_keys``, the order of ``energy_wh``.
        energy_wh : array_like
            Model energies per edge in ``network.edge_keys`` order [Wh].
        payload_kg : float
            The query's payload, selecting the payload class [kg].

        Returns
        -------
        numpy.ndarray
            ``w m_obs + (1 - w) e_model`` per edge (the model's value where unobserved) [Wh].
        """
        if not hasattr(network, "edge_keys"):
            from .network import load_network

            network = load_network(network)
        keys = list(network.edge_keys)
        e = np.array(energy_wh, dtype=float, copy=True)
        if e.shape != (len(keys),):
            raise ValueError(
                f"energy_wh must have one value per edge ({len(keys)}), got shape {e.shape}"
            )
        cls = self.payload_class(payload_kg)
        if not self._stats:
            return e
        index = getattr(network, "edge_index", None) or {k: i for i, k in enumerate(keys)}
        for (s, t, c), (n, mean, _m2) in self._stats.items():
            if c != cls:
                continue
            i = index.get((s, t))
            if i is None:
                continue
            w = self.blend_weight(n)
            e[i] = w * mean + (1.0 - w) * e[i]
        return e

    # ------------------------------------------------------------------ persistence
    def to_records(self) -> list[dict]:
        """Plain records (JSON/SQLite-ready), one per (edge, payload class)."""
        return [
            {
                "source": s,
                "target": t,
                "payload_class": c,
                "payload_bin_kg": self.payload_bin_kg,
                "count": int(n),
                "mean_energy_wh": float(mean),
                "m2_wh2": float(m2),
            }
            for (s, t, c), (n, mean, m2) in sorted(self._stats.items())
        ]

    @classmethod
    def from_records(
        cls, records: Iterable[dict], *, prior_count: float = 3.0, payload_bin_kg=None
    ):
        """Rebuild a store from :meth:`to_records` output.

        All records must share one ``payload_bin_kg`` (the store's class width).
        """
        records = list(records)
        widths = {float(r.get("payload_bin_kg", payload_bin_kg or 250.0)) for r in records}
        if payload_bin_kg is not None:
            widths.add(float(payload_bin_kg))
        if len(widths) > 1:
            raise ValueError(f"records mix payload_bin_kg values {sorted(widths)}")
        width = widths.pop() if widths else (payload_bin_kg or 250.0)
        store = cls(payload_bin_kg=width, prior_count=prior_count)
        for i, r in enumerate(records):
            try:
                s, t = r["source"], r["target"]
                c, n = r["payload_class"], r["count"]
                mean, m2 = float(r["mean_energy_wh"]), float(r.get("m2_wh2", 0.0))
            except KeyError as exc:
                raise ValueError(f"records[{i}]: missing field {exc.args[0]!r}") from None
            if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
                raise ValueError(f"records[{i}].count must be a positive integer, got {n!r}")
            if not isinstance(c, (int, np.integer)) or isinstance(c, bool) or c < 0:
                raise ValueError(f"records[{i}].payload_class must be an integer >= 0, got {c!r}")
            if not (math.isfinite(mean) and math.isfinite(m2) and m2 >= 0):
                raise ValueError(f"records[{i}]: mean_energy_wh and m2_wh2 must be finite")
            store._stats[(str(s), str(t), int(c))] = [int(n), mean, m2]
        return store


# --------------------------------------------------------------------------------------------
# From a GNSS trace to per-edge observations
# --------------------------------------------------------------------------------------------


def _trace_local_xy(network, trace):
    """Trace positions in the network's local metres (the network's own projection)."""
    g = network.graph
    nodes = list(network.node_ids)
    lat = [g.nodes[n].get("lat_deg") for n in nodes]
    lon = [g.nodes[n].get("lon_deg") for n in nodes]
    if any(v is None for v in lat) or any(v is None for v in lon):
        raise ValueError(
            "network: nodes need lat_deg/lon_deg to place a GNSS trace (local x_m/y_m only)"
        )
    from .network import local_projection

    tr = local_projection(np.asarray(lat, float), np.asarray(lon, float))
    x, y = tr.transform(trace.lon_deg, trace.lat_deg)
    return np.asarray(x, float), np.asarray(y, float)


def _segment_geometry(network):
    x = np.asarray(network.x_m, float)
    y = np.asarray(network.y_m, float)
    src = np.asarray(network.edge_source)
    dst = np.asarray(network.edge_target)
    ax, ay = x[src], y[src]
    dx, dy = x[dst] - ax, y[dst] - ay
    return ax, ay, dx, dy


def _match(network, px, py, sigma_m, max_distance_m, n_candidates):
    """Viterbi map matching: the most likely directed edge of every sample.

    Emission cost ``d^2 / (2 sigma^2)`` (``d`` the distance to the edge's segment); transition
    cost 0 to stay on an edge while moving forward along it (``6`` if it moves back more than
    ``2 sigma``), 1 to the next edge (target of one = source of the other), ``30`` for a jump
    between unconnected edges (a gap in the trace). Returns per-sample edge index (-1 where no
    edge lies within ``max_distance_m``) and the position along the edge (fraction 0-1).
    """
    ax, ay, dx, dy = _segment_geometry(network)
    n_e = ax.shape[0]
    if n_e == 0:
        raise ValueError("network has no edges to match a trace to")
    L2 = np.maximum(dx * dx + dy * dy, 1e-12)
    L = np.sqrt(L2)
    src = np.asarray(network.edge_source)
    dst = np.asarray(network.edge_target)
    n = px.shape[0]
    k = min(n_candidates, n_e)
    cand = np.empty((n, k), dtype=np.int64)
    cd = np.empty((n, k))
    ct = np.empty((n, k))
    for lo in range(0, n, 512):  # chunks keep the sample x edge arrays small
        hi = min(n, lo + 512)
        rx = px[lo:hi, None] - ax[None, :]
        ry = py[lo:hi, None] - ay[None, :]
        t = np.clip((rx * dx + ry * dy) / L2, 0.0, 1.0)
        d = np.hypot(rx - t * dx, ry - t * dy)
        idx = (
            np.argpartition(d, k - 1, axis=1)[:, :k]
            if k < n_e
            else np.tile(np.arange(n_e), (hi - lo, 1))
        )
        cand[lo:hi] = idx
        cd[lo:hi] = np.take_along_axis(d, idx, axis=1)
        ct[lo:hi] = np.take_along_axis(t, idx, axis=1)
    valid = cd <= max_distance_m
    emit = np.where(valid, cd * cd / (2 * sigma_m * sigma_m), np.inf)
    costs = np.empty((n, k))
    costs[0] = emit[0]
    back = np.full((n, k), -1, dtype=np.int64)
    for i in range(1, n):
        pe, ce = cand[i - 1], cand[i]
        same = pe[:, None] == ce[None, :]
        nxt = dst[pe][:, None] == src[ce][None, :]
        progress = (ct[i][None, :] - ct[i - 1][:, None]) * L[ce][None, :]
        trans = np.where(
            same,
            np.where(progress >= -2 * sigma_m, 0.0, 6.0),
            np.where(nxt, 1.0, 30.0),
        )
        tot = costs[i - 1][:, None] + trans
        best = np.argmin(tot, axis=0)
        c = tot[best, np.arange(k)] + emit[i]
        if np.isfinite(c).any():
            back[i] = best
            costs[i] = c
        else:  # no chain reaches this sample (nothing near it, or nothing before): restart
            costs[i] = emit[i]
    edge = np.full(n, -1, dtype=np.int64)
    frac = np.zeros(n)
    j = int(np.argmin(costs[-1]))
    for i in range(n - 1, -1, -1):
        if valid[i, j]:
            edge[i] = cand[i, j]
            frac[i] = ct[i, j]
        if i > 0:
            j = int(back[i, j]) if back[i, j] >= 0 else int(np.argmin(costs[i - 1]))
    return edge, frac, L


def observations_from_trace(
    network,
    trace,
    vehicle,
    payload_kg: float = 0.0,
    *,
    gnss_sigma_m: float = 5.0,
    max_distance_m: float = 30.0,
    min_coverage: float = 0.9,
    Q: int | None = None,
    target_velocity_variance: float = 0.1,
    acceleration_Q: int = 12,
) -> list[dict]:
    """Per-edge energy observations from one recorded GNSS traversal.

    Steps: (1) positions to the network's local metres with the network's projection; (2) map
    matching (Viterbi over the nearest edges, see :func:`_match`); (3) runs of samples on one
    edge are traversals; a traversal counts when the vehicle entered and left the edge through
    its end nodes, or (first and last runs) covered at least ``min_coverage`` of its length;
    node passage times are interpolated between the last sample on one edge and the first on
    the next from their distances to the shared node; (4) battery power per sample
    ``P = battery_power(v, a, theta)`` of the extended model, with speed and acceleration from
    the positions (optimal weights; queue chosen from the trace's noise, or ``Q``), the grade
    from the trace's elevation when it has one, otherwise the matched edge's grade, and the
    matched edge's terrain ``Kt``; (5) ``energy_wh = int P dt / 3600`` over the traversal
    (trapezoid rule on the samples, the power interpolated at the passage times).

    Parameters
    ----------
    network : planner.network.Network or anything ``load_network`` accepts
        Network with geodetic node positions.
    trace : energy_model.trace.Trace
        The recorded drive (time, lat, lon, optional elevation).
    vehicle : dict or planner.models.Vehicle
        Calibrated vehicle in the planner's JSON form.
    payload_kg : float
        Payload during the drive [kg].
    gnss_sigma_m : float
        Positioning noise assumed by the matcher [m].
    max_distance_m : float
        Samples further than this from every edge are left unmatched [m].
    min_coverage : float
        Share of an edge the first and last runs must cover to count [-].
    Q : int, optional
        Velocity queue size; automatic when omitted (a fixed ``Q = 10`` if the trace is too
        short or noisy for the automatic choice).
    target_velocity_variance : float
        Target of the automatic queue choice [(m/s)^2]. Lower than the trip estimator's
        default: an edge's energy integrates power over tens of seconds, and the regeneration
        split and the copper-loss term turn acceleration noise into a positive energy bias
        (with 1.5 m noise at 1 Hz, the target 1.0 gives ``Q = 3`` and about +40 % on a flat
        edge; 0.1 gives ``Q`` about 19 and a few per cent).
    acceleration_Q : int
        Smallest queue of the acceleration filter (the velocity's ``Q`` when larger) [-]:
        acceleration noise falls steeply with the queue, and over an edge only the change of
        kinetic energy matters.

    Returns
    -------
    list of dict
        ``{"source", "target", "payload_kg", "energy_wh", "time_start_s", "time_end_s",
        "n_samples"}`` per traversal, in driving order; feed them to
        :meth:`ObservationStore.record_many`.
    """
    from energy_model.kinematics import (
        along_track,
        along_track_kinematics,
        project_trace,
        velocity_queue,
    )
    from energy_model.power import battery_power
    from energy_model.trace import Trace
    from energy_model.vehicle import UnknownTerrainError, VehicleError, parse_vehicle

    if not isinstance(trace, Trace):
        raise ValueError(f"trace must be an energy_model.trace.Trace, got {type(trace).__name__}")
    if len(trace) < 4:
        raise ValueError(f"trace has {len(trace)} samples; at least 4 are needed")
    payload = finite_number("payload_kg", payload_kg, nonnegative=True)
    sigma = finite_number("gnss_sigma_m", gnss_sigma_m, positive=True)
    dmax = finite_number("max_distance_m", max_distance_m, positive=True)
    cov = finite_number("min_coverage", min_coverage)
    if not 0 < cov <= 1:
        raise ValueError(f"min_coverage must lie in (0, 1], got {min_coverage!r}")
    try:
        veh = parse_vehicle(vehicle)
    except VehicleError as err:
        from .errors import NetworkFormatError

        raise NetworkFormatError(str(err), field=err.field) from None

    from .network import load_network

    network = load_network(network)
    px, py = _trace_local_xy(network, trace)
    edge, frac, L = _match(network, px, py, sigma, dmax, n_candidates=8)
    # One pass of the GNSS pipeline: the trace is projected and placed on its grid once, the
    # velocity queue chosen on that grid, and the kinematics run with both queues given.
    along = along_track(project_trace(trace))
    try:
        q, _ = velocity_queue(along, Q=Q, target_velocity_variance=target_velocity_variance)
    except ValueError:
        if Q is not None:
            raise
        q, _ = velocity_queue(along, Q=min(10, len(trace) - 2))
    qa = min(max(q, acceleration_Q), len(trace) - 2)
    kin = along_track_kinematics(along, Q=q, acceleration_Q=qa)
    t = trace.time_s
    terr = np.asarray(network.terrain_names)[np.asarray(network.terrain_code)]
    if trace.elevation_m is not None:
        slope = kin.slope_rad
    else:
        dz = np.asarray(network.dz_m, float)
        length = np.asarray(network.length_m, float)
        edge_slope = np.arcsin(np.clip(dz / length, -1, 1))
        slope = np.where(edge >= 0, edge_slope[np.maximum(edge, 0)], 0.0)
    power = np.zeros(len(trace))
    matched = edge >= 0
    if matched.any():
        try:
            power[matched] = battery_power(
                veh,
                kin.speed_mps[matched],
                kin.acceleration_mps2[matched],
                slope[matched],
                payload,
                terrain=terr[edge[matched]],
            )
        except UnknownTerrainError as err:
            from .errors import UnknownTerrain

            raise UnknownTerrain(err.terrain, field="vehicle.Kt", known=veh.Kt) from None

    # runs of one edge
    runs = []
    i = 0
    n = len(trace)
    while i < n:
        j = i
        while j + 1 < n and edge[j + 1] == edge[i]:
            j += 1
        runs.append((int(edge[i]), i, j))
        i = j + 1
    src = np.asarray(network.edge_source)
    dst = np.asarray(network.edge_target)

    def passage_time(r_prev, r_next):
        """Node passage time between two consecutive runs on connected edges [s]."""
        (ka, _ia, ja), (kb, ib, _jb) = r_prev, r_next
        da = (1.0 - frac[ja]) * L[ka]  # distance still to go on edge a
        db = frac[ib] * L[kb]  # distance already done on edge b
        share = da / (da + db) if da + db > 0 else 0.5
        return t[ja] + share * (t[ib] - t[ja])

    def energy_between(ta, tb):
        grid = np.concatenate(([ta], t[(t > ta) & (t < tb)], [tb]))
        p = np.interp(grid, t, power)
        return float(np.trapezoid(p, grid) / 3600.0)

    out = []
    for r, (k, ia, ja) in enumerate(runs):
        if k < 0 or ja - ia + 1 < 2:
            continue
        prev = runs[r - 1] if r > 0 else None
        nxt = runs[r + 1] if r + 1 < len(runs) else None
        entered = prev is not None and prev[0] >= 0 and dst[prev[0]] == src[k]
        left = nxt is not None and nxt[0] >= 0 and src[nxt[0]] == dst[k]
        if entered:
            ta = passage_time(prev, runs[r])
        elif frac[ia] <= 1.0 - cov:
            ta = t[ia]
        else:
            continue
        if left:
            tb = passage_time(runs[r], nxt)
        elif frac[ja] >= cov:
            tb = t[ja]
        else:
            continue
        s_id, t_id = network.edge_keys[k]
        out.append(
            {
                "source": s_id,
                "target": t_id,
                "payload_kg": payload,
                "energy_wh": energy_between(ta, tb),
                "time_start_s": float(ta),
                "time_end_s": float(tb),
                "n_samples": int(ja - ia + 1),
            }
        )
    return out
