"""Route network: loading, validation, and the compact arrays the search runs on.

A network is loaded once (:func:`load_network`) from the planner's network JSON (the fields of
:class:`~planner.models.NetworkSpec`; ``scenarios/examples/farm_network.json`` is one), a GeoJSON
FeatureCollection of LineString features, GraphML, a dict, a :class:`~planner.models.NetworkSpec`
or a :class:`networkx.DiGraph`. The :class:`Network` keeps the networkx graph as the public model
and builds, once, the arrays the search needs: node and edge index, CSR adjacency in both
directions, edge lengths, elevation differences, terrains, speeds, charger table.

Geodetic positions (``lat_deg``/``lon_deg``) are projected to local metres with an azimuthal
equidistant projection centred on the network (pyproj). An edge without ``length_m`` takes the
3-D straight-line length between its end nodes (JSON, GraphML, graphs) or the length of its
projected LineString geometry combined with the elevation change (GeoJSON):
``length_m = sqrt(horizontal_m**2 + dz_m**2)``.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np
from pydantic import ValidationError

from .errors import NetworkFormatError, UnknownNode
from .models import ChargerSpec, EdgeSpec, NetworkSpec, NodeSpec

__all__ = ["Network", "load_network", "ChargerInfo", "local_projection", "NetworkCache"]

#: What a network's cache may hold, roughly [bytes]: its entries are per-edge tables (edge
#: energies per vehicle and payload, the search's bounds, charger tables) of about 64 bytes
#: per edge at most, so it keeps ``CACHE_BYTES // (64 * edges)`` of them (16 to 10,000).
CACHE_BYTES = 256 * 2**20


class NetworkCache(OrderedDict):
    """A network's cache: a mapping that forgets its least recently used entries.

    Every distinct vehicle and payload adds a table of the network's size; the cache keeps
    at most ``max_entries`` (:data:`CACHE_BYTES` over the table size), so that no stream of
    queries can grow it without bound. Lookups that race with an eviction in another thread
    find nothing, as if the entry had never been cached.
    """

    def __init__(self, n_edges: int = 0):
        super().__init__()
        self.n_edges = int(n_edges)
        self.max_entries = int(min(10_000, max(16, CACHE_BYTES // (64 * (self.n_edges + 1)))))

    def __reduce__(self):
        # a pickled network (sent to another process) travels without its cache
        return (type(self), (self.n_edges,))

    def __getitem__(self, key):
        value = super().__getitem__(key)
        try:
            self.move_to_end(key)
        except KeyError:  # evicted meanwhile by another thread
            pass
        return value

    def get(self, key, default=None):
        try:
            return self[key]
        except KeyError:
            return default

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        while len(self) > self.max_entries:
            try:
                self.popitem(last=False)
            except KeyError:
                break

    def setdefault(self, key, default=None):
        try:
            return self[key]
        except KeyError:
            self[key] = default
            return default


class UnknownEdgeNode(NetworkFormatError, UnknownNode):
    """An edge or charger names a node that is not in the network (both a ValueError and a
    KeyError)."""

    def __init__(self, node, *, field: str):
        self.node = node
        NetworkFormatError.__init__(self, f"{field}: unknown node {node!r}", field=field)


@dataclass(frozen=True)
class ChargerInfo:
    """A charger at a node.

    Attributes
    ----------
    node : str
        Node id.
    power_w : float
        Rated power [W]; with a curve, the power is ``min(power_w, curve(soc))``.
    curve : tuple of (soc, power_w) or None
        Piecewise-linear charging power against state of charge (fraction 0-1), power
        non-increasing; constant extension outside the given SoC range.
    """

    node: str
    power_w: float
    curve: tuple[tuple[float, float], ...] | None = None


def _field_from_loc(prefix: str, loc) -> str:
    out = prefix
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _raise_validation(err: ValidationError, prefix: str = "") -> None:
    first = err.errors()[0]
    field = _field_from_loc(prefix, first.get("loc", ()))
    msg = first.get("msg", "invalid value")
    n = len(err.errors())
    more = f" (and {n - 1} more problem{'s' if n > 2 else ''})" if n > 1 else ""
    raise NetworkFormatError(f"{field or 'network'}: {msg}{more}", field=field or None) from None


def local_projection(lat: np.ndarray, lon: np.ndarray):
    """Azimuthal equidistant projection centred on the mean position [deg -> m].

    Parameters
    ----------
    lat, lon : numpy.ndarray
        Geodetic latitudes and longitudes of the network's nodes [deg].

    Returns
    -------
    pyproj.Transformer
        From ``(lon_deg, lat_deg)`` (EPSG:4326, ``always_xy``) to local ``(x_m, y_m)`` [m];
        the centre is the mean latitude and the circular mean longitude.
    """
    from pyproj import CRS, Transformer

    lat0 = float(np.mean(lat))
    # circular mean of longitudes keeps networks across the antimeridian together
    lon0 = float(
        np.degrees(np.arctan2(np.mean(np.sin(np.radians(lon))), np.mean(np.cos(np.radians(lon)))))
    )
    crs = CRS.from_proj4(f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m +no_defs")
    return Transformer.from_crs("EPSG:4326", crs, always_xy=True)


# The former private name, for planner/observations.py until it imports local_projection;
# new code uses local_projection.
_local_projection = local_projection


class Network:
    """A loaded, validated route network.

    Attributes
    ----------
    graph : networkx.DiGraph
        The public model. Node attributes ``x_m``, ``y_m``, ``elevation_m`` (and ``lat_deg``,
        ``lon_deg`` when given), ``charger`` (a :class:`ChargerInfo` or None); edge attributes
        ``length_m``, ``terrain``, ``speed_mps`` (None when absent), ``index``.
    node_ids : list of str
        Node ids in internal order.
    edge_keys : list of (str, str)
        ``(source_id, target_id)`` in internal edge order; per-edge arrays use this order.
    chargers : dict of str -> ChargerInfo
        Chargers by node id.
    """

    def __init__(self, graph: nx.DiGraph, chargers: dict[str, ChargerInfo]):
        self.graph = graph
        self.chargers = dict(chargers)
        self.node_ids: list[str] = list(graph.nodes)
        self.node_index: dict[str, int] = {n: i for i, n in enumerate(self.node_ids)}
        n = len(self.node_ids)
        edges = list(graph.edges(data=True))
        m = len(edges)
        self.edge_keys: list[tuple[str, str]] = [(u, v) for u, v, _ in edges]
        self.edge_index: dict[tuple[str, str], int] = {k: i for i, k in enumerate(self.edge_keys)}
        for i, (_u, _v, d) in enumerate(edges):
            d["index"] = i
        nattr = graph.nodes
        self.x_m = np.array([nattr[k]["x_m"] for k in self.node_ids], dtype=float)
        self.y_m = np.array([nattr[k]["y_m"] for k in self.node_ids], dtype=float)
        self.elevation_m = np.array([nattr[k]["elevation_m"] for k in self.node_ids], dtype=float)
        idx = self.node_index
        self.edge_source = np.array([idx[u] for u, _, _ in edges], dtype=np.int64)
        self.edge_target = np.array([idx[v] for _, v, _ in edges], dtype=np.int64)
        self.length_m = np.array([d["length_m"] for _, _, d in edges], dtype=float)
        self.speed_mps = np.array(
            [np.nan if d.get("speed_mps") is None else d["speed_mps"] for _, _, d in edges],
            dtype=float,
        )
        terrains = [d["terrain"] for _, _, d in edges]
        self.terrain_names: list[str] = sorted(set(terrains))
        tindex = {t: i for i, t in enumerate(self.terrain_names)}
        self.terrain_code = np.array([tindex[t] for t in terrains], dtype=np.int64)
        if m:
            self.dz_m = self.elevation_m[self.edge_target] - self.elevation_m[self.edge_source]
        else:
            self.dz_m = np.zeros(0)
        # CSR, forward (out-edges) and reverse (in-edges)
        order = np.argsort(self.edge_source, kind="stable")
        self.out_indptr = np.zeros(n + 1, dtype=np.int64)
        np.add.at(self.out_indptr, self.edge_source + 1, 1)
        self.out_indptr = np.cumsum(self.out_indptr)
        self.out_edges = order.astype(np.int64)
        order = np.argsort(self.edge_target, kind="stable")
        self.in_indptr = np.zeros(n + 1, dtype=np.int64)
        np.add.at(self.in_indptr, self.edge_target + 1, 1)
        self.in_indptr = np.cumsum(self.in_indptr)
        self.in_edges = order.astype(np.int64)
        # chargers, per node
        self.charger_power_w = np.zeros(n)
        self.charger_nodes = np.array(sorted(idx[c] for c in self.chargers), dtype=np.int64)
        for c in self.chargers.values():
            self.charger_power_w[idx[c.node]] = c.power_w
        self._cache = NetworkCache(len(self.edge_keys))

    # ------------------------------------------------------------------ helpers
    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    @property
    def n_edges(self) -> int:
        return len(self.edge_keys)

    def index_of(self, node, field: str = "node") -> int:
        """Internal index of a node id; :class:`UnknownNode` naming ``field`` otherwise."""
        try:
            return self.node_index[str(node)]
        except KeyError:
            raise UnknownNode(node, field=field) from None

    def cache(self):
        """Per-network cache (edge energies per vehicle and payload, charger tables), least
        recently used entries forgotten past its bound (:class:`NetworkCache`)."""
        return self._cache

    def __repr__(self) -> str:
        return f"Network({self.n_nodes} nodes, {self.n_edges} edges, {len(self.chargers)} chargers)"


# ---------------------------------------------------------------------- building
def _build(
    nodes: list[dict], edges: list[dict], chargers: list[dict], *, where: str = ""
) -> Network:
    """Validate plain node/edge/charger records and build the Network."""
    g = nx.DiGraph()
    has_geo = [n.get("lat_deg") is not None for n in nodes]
    if any(has_geo) and not all(has_geo):
        i = has_geo.index(not has_geo[0])
        raise NetworkFormatError(
            f"nodes[{i}]: mix of lat_deg/lon_deg and x_m/y_m positions; use one kind for all",
            field=f"nodes[{i}]",
        )
    for i, n in enumerate(nodes):
        nid = n["id"]
        if nid in g:
            raise NetworkFormatError(
                f"nodes[{i}].id: duplicate node id {nid!r}", field=f"nodes[{i}].id"
            )
        g.add_node(nid, elevation_m=float(n.get("elevation_m") or 0.0))
    ids = list(g.nodes)
    if all(has_geo) and nodes:
        lat = np.array([n["lat_deg"] for n in nodes], dtype=float)
        lon = np.array([n["lon_deg"] for n in nodes], dtype=float)
        tr = local_projection(lat, lon)
        x, y = tr.transform(lon, lat)
        for nid, xi, yi, la, lo in zip(
            ids, np.atleast_1d(x), np.atleast_1d(y), lat, lon, strict=False
        ):
            g.nodes[nid].update(x_m=float(xi), y_m=float(yi), lat_deg=float(la), lon_deg=float(lo))
    else:
        for i, (nid, n) in enumerate(zip(ids, nodes, strict=False)):
            if n.get("x_m") is None or n.get("y_m") is None:
                raise NetworkFormatError(
                    f"nodes[{i}]: needs lat_deg/lon_deg or x_m/y_m", field=f"nodes[{i}]"
                )
            g.nodes[nid].update(x_m=float(n["x_m"]), y_m=float(n["y_m"]))
    for i, e in enumerate(edges):
        s, t = e["source"], e["target"]
        if s not in g:
            raise UnknownEdgeNode(s, field=f"{where}edges[{i}].source")
        if t not in g:
            raise UnknownEdgeNode(t, field=f"{where}edges[{i}].target")
        if s == t:
            raise NetworkFormatError(f"edges[{i}]: self-loop at node {s!r}", field=f"edges[{i}]")
        if g.has_edge(s, t):
            raise NetworkFormatError(
                f"edges[{i}]: duplicate edge {s!r} -> {t!r}", field=f"edges[{i}]"
            )
        a, b = g.nodes[s], g.nodes[t]
        dz = b["elevation_m"] - a["elevation_m"]
        length = e.get("length_m")
        if length is None:
            horiz = e.get("_horizontal_m")
            if horiz is None:
                horiz = math.hypot(b["x_m"] - a["x_m"], b["y_m"] - a["y_m"])
            length = math.hypot(horiz, dz)
            if not length > 0:
                raise NetworkFormatError(
                    f"edges[{i}].length_m: absent and the end nodes coincide, give length_m",
                    field=f"edges[{i}].length_m",
                )
        length = float(length)
        if not (math.isfinite(length) and length > 0):
            raise NetworkFormatError(
                f"edges[{i}].length_m: must be positive and finite, got {length!r}",
                field=f"edges[{i}].length_m",
            )
        if abs(dz) > length * (1 + 1e-9):
            raise NetworkFormatError(
                f"edges[{i}].length_m: {length} m is shorter than the elevation change "
                f"{abs(dz):.3f} m between {s!r} and {t!r}",
                field=f"edges[{i}].length_m",
            )
        speed = e.get("speed_mps")
        if speed is not None:
            speed = float(speed)
            if not (math.isfinite(speed) and speed > 0):
                raise NetworkFormatError(
                    f"edges[{i}].speed_mps: must be positive, got {speed!r}",
                    field=f"edges[{i}].speed_mps",
                )
        terrain = e.get("terrain")
        if not terrain:
            raise NetworkFormatError(f"edges[{i}].terrain: missing", field=f"edges[{i}].terrain")
        g.add_edge(s, t, length_m=length, terrain=str(terrain), speed_mps=speed)
    charger_map: dict[str, ChargerInfo] = {}
    for i, c in enumerate(chargers):
        node = c["node"]
        if node not in g:
            raise UnknownEdgeNode(node, field=f"{where}chargers[{i}].node")
        if node in charger_map:
            raise NetworkFormatError(
                f"chargers[{i}].node: second charger at node {node!r}", field=f"chargers[{i}].node"
            )
        curve = c.get("curve")
        info = ChargerInfo(
            node=node,
            power_w=float(c["power_w"]),
            curve=None if curve is None else tuple((float(a), float(b)) for a, b in curve),
        )
        charger_map[node] = info
    for nid in g.nodes:
        g.nodes[nid]["charger"] = charger_map.get(nid)
    return Network(g, charger_map)


def _from_spec(spec: NetworkSpec) -> Network:
    nodes = [n.model_dump() for n in spec.nodes]
    edges = [e.model_dump() for e in spec.edges]
    chargers = [c.model_dump() for c in spec.chargers]
    return _build(nodes, edges, chargers)


def _from_dict(data: dict) -> Network:
    if not isinstance(data, dict):
        raise NetworkFormatError(
            f"network: expected an object, got {type(data).__name__}", field="network"
        )
    if data.get("type") == "FeatureCollection":
        return _from_geojson(data)
    try:
        spec = NetworkSpec.model_validate(data)
    except ValidationError as err:
        _raise_validation(err)
    return _from_spec(spec)


def _geojson_node_key(coord) -> str:
    return f"{float(coord[0]):.7f},{float(coord[1]):.7f}"


def _from_geojson(data: dict) -> Network:
    """FeatureCollection: LineString edges (properties source/target/terrain/speed_mps/length_m,
    optional), optional Point nodes (properties id, elevation_m). Coordinates are lon, lat[, z]."""
    feats = data.get("features")
    if not isinstance(feats, list):
        raise NetworkFormatError("features: missing or not a list", field="features")
    points: dict[str, dict] = {}
    point_at: dict[str, str] = {}
    lines = []
    chargers = []
    for i, f in enumerate(feats):
        geom = (f or {}).get("geometry") or {}
        props = dict((f or {}).get("properties") or {})
        gtype = geom.get("type")
        coords = geom.get("coordinates")
        if gtype == "Point":
            if not isinstance(coords, (list, tuple)) or len(coords) < 2:
                raise NetworkFormatError(
                    f"features[{i}].geometry.coordinates: need [lon, lat]",
                    field=f"features[{i}].geometry.coordinates",
                )
            nid = str(props.get("id", f.get("id", _geojson_node_key(coords))))
            elev = props.get("elevation_m", coords[2] if len(coords) > 2 else 0.0)
            points[nid] = {
                "id": nid,
                "lon_deg": float(coords[0]),
                "lat_deg": float(coords[1]),
                "elevation_m": float(elev),
            }
            point_at[_geojson_node_key(coords)] = nid
            if props.get("charger_power_w") is not None:
                chargers.append(
                    {
                        "node": nid,
                        "power_w": props["charger_power_w"],
                        "curve": props.get("charger_curve"),
                    }
                )
        elif gtype == "LineString":
            if not isinstance(coords, (list, tuple)) or len(coords) < 2:
                raise NetworkFormatError(
                    f"features[{i}].geometry.coordinates: a LineString needs two positions",
                    field=f"features[{i}].geometry.coordinates",
                )
            lines.append((i, coords, props))
        else:
            raise NetworkFormatError(
                f"features[{i}].geometry.type: expected LineString or Point, got {gtype!r}",
                field=f"features[{i}].geometry.type",
            )
    # nodes from line ends where no Point names them
    for _i, coords, props in lines:
        for end, key in ((coords[0], "source"), (coords[-1], "target")):
            ck = _geojson_node_key(end)
            nid = props.get(key)
            nid = str(nid) if nid is not None else point_at.get(ck, ck)
            if nid not in points:
                points[nid] = {
                    "id": nid,
                    "lon_deg": float(end[0]),
                    "lat_deg": float(end[1]),
                    "elevation_m": float(end[2]) if len(end) > 2 else 0.0,
                }
                point_at.setdefault(ck, nid)
            props[key] = nid
    nodes = list(points.values())
    for k, n in enumerate(nodes):
        if not (-90 <= n["lat_deg"] <= 90 and -180 <= n["lon_deg"] <= 180):
            raise NetworkFormatError(
                f"node {n['id']!r}: latitude/longitude out of range", field=f"nodes[{k}]"
            )
    lat = np.array([n["lat_deg"] for n in nodes])
    lon = np.array([n["lon_deg"] for n in nodes])
    tr = local_projection(lat, lon) if nodes else None
    edges = []
    for i, coords, props in lines:
        c = np.asarray([[p[0], p[1]] for p in coords], dtype=float)
        x, y = tr.transform(c[:, 0], c[:, 1])
        horiz = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
        try:
            spec = EdgeSpec.model_validate(
                {
                    k: props.get(k)
                    for k in ("source", "target", "length_m", "terrain", "speed_mps")
                    if props.get(k) is not None
                }
            )
        except ValidationError as err:
            _raise_validation(err, prefix=f"features[{i}].properties")
        d = spec.model_dump()
        d["_horizontal_m"] = horiz
        edges.append(d)
    try:
        nspec = [NodeSpec.model_validate(n).model_dump() for n in nodes]
        cspec = [
            ChargerSpec.model_validate({k: v for k, v in c.items() if v is not None}).model_dump()
            for c in chargers
        ]
    except ValidationError as err:
        _raise_validation(err, prefix="features")
    if not nspec:
        raise NetworkFormatError("features: no nodes", field="features")
    return _build(nspec, edges, cspec)


def _from_graph(graph) -> Network:
    if not isinstance(graph, nx.DiGraph):
        if isinstance(graph, nx.Graph):
            graph = graph.to_directed()
        else:
            raise NetworkFormatError(
                f"network: unsupported type {type(graph).__name__}", field="network"
            )
    if isinstance(graph, nx.MultiDiGraph):
        raise NetworkFormatError(
            "network: multigraphs are not supported (parallel edges)", field="network"
        )
    nodes, chargers = [], []
    for nid, d in graph.nodes(data=True):
        rec = {"id": str(nid)}
        for k in ("lat_deg", "lon_deg", "x_m", "y_m", "elevation_m"):
            if d.get(k) is not None:
                rec[k] = float(d[k])
        nodes.append(rec)
        ch = d.get("charger")
        if isinstance(ch, ChargerInfo):
            chargers.append({"node": str(nid), "power_w": ch.power_w, "curve": ch.curve})
        elif isinstance(ch, dict):
            chargers.append({"node": str(nid), **ch})
        elif d.get("charger_power_w") is not None:
            curve = d.get("charger_curve")
            if isinstance(curve, str):
                try:
                    curve = json.loads(curve)
                except json.JSONDecodeError:
                    raise NetworkFormatError(
                        f"node {nid!r}.charger_curve: not valid JSON",
                        field=f"nodes[{len(nodes) - 1}].charger_curve",
                    ) from None
            chargers.append(
                {"node": str(nid), "power_w": float(d["charger_power_w"]), "curve": curve}
            )
    edges = []
    for s, t, d in graph.edges(data=True):
        rec = {"source": str(s), "target": str(t)}
        for k in ("length_m", "terrain", "speed_mps"):
            if d.get(k) is not None:
                rec[k] = d[k]
        edges.append(rec)
    return _from_dict(
        {
            "nodes": nodes,
            "edges": edges,
            "chargers": [{k: v for k, v in c.items() if v is not None} for c in chargers],
        }
    )


def load_network(source) -> Network:
    """Load and validate a route network.

    Parameters
    ----------
    source : str, pathlib.Path, dict, NetworkSpec, networkx.DiGraph or Network
        A path to a JSON file (the planner format; unknown keys are refused), a GeoJSON
        FeatureCollection (``.geojson`` or a JSON object with ``"type": "FeatureCollection"``),
        a GraphML file (``.graphml``; chargers as node attributes ``charger_power_w`` and
        optional ``charger_curve`` as a JSON string), or the same content in memory.

    Returns
    -------
    Network
        The validated network with its search arrays built.

    Raises
    ------
    NetworkFormatError
        A field is missing or malformed; the message and ``.field`` name it.
    UnknownNode
        An edge or charger names a node not in the network.
    """
    if isinstance(source, Network):
        return source
    if isinstance(source, NetworkSpec):
        return _from_spec(source)
    if isinstance(source, dict):
        return _from_dict(source)
    if isinstance(source, nx.Graph):
        return _from_graph(source)
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.exists():
            raise NetworkFormatError(f"network: file not found: {path}", field="network")
        if path.suffix.lower() in (".graphml", ".xml"):
            try:
                graph = nx.read_graphml(path)
            except Exception as exc:  # parser errors of several kinds
                raise NetworkFormatError(
                    f"network: cannot read GraphML {path.name}: {exc}", field="network"
                ) from None
            return _from_graph(graph)
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise NetworkFormatError(
                f"network: {path.name} is not valid JSON: {exc}", field="network"
            ) from None
        return _from_dict(data)
    raise NetworkFormatError(f"network: unsupported type {type(source).__name__}", field="network")
