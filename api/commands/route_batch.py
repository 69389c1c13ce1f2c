"""``evplan route-batch``: a file of route queries answered on one network, on Dask."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import file_problem
from .dask_options import add_cluster_arguments, cluster_client, progress_callback

HELP = "answer a JSON-lines file of route queries on one network (Dask)"
DESCRIPTION = """\
Plan every route query of QUERIES.jsonl (one JSON object a line, as `evplan route` takes it,
without the network; an optional "id" is echoed) on the network NET, and write one answer a
line to ANSWERS.jsonl, in the order of the queries. The network is sent to each worker once.
A line that is not a valid query is answered by {"line", "feasible": false, "error",
"field"} in its own place; an infeasible query is an answer (feasible false, reason).

  evplan route-batch shift.jsonl --network mine.json --out answers.jsonl
  evplan route-batch shift.jsonl --network mine.json --out answers.jsonl \\
      --scheduler tcp://10.0.0.5:8786

Runs on a local cluster by default (--workers N; --workers 0 plans in this process), or on
the cluster of --scheduler / DASK_SCHEDULER_ADDRESS.
"""


def add_arguments(parser) -> None:
    parser.add_argument("queries", metavar="QUERIES.jsonl", help="one route query a line")
    parser.add_argument("--network", metavar="NET", required=True, help="network file")
    parser.add_argument("--out", metavar="ANSWERS.jsonl", required=True, help="answers file")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_cluster_arguments(parser)


def read_queries(path) -> list:
    """The queries of a JSON-lines file; a line that is not a JSON object stays as the error
    entry it will be answered with (blank lines are skipped)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (FileNotFoundError, IsADirectoryError):
        raise ValueError(f"QUERIES: {file_problem(path)}: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"QUERIES: cannot read {path}: {exc}") from None
    out = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            q = json.loads(line)
        except json.JSONDecodeError as exc:
            q = _bad(k, f"line {k}: not valid JSON: {exc.msg}")
        else:
            if not isinstance(q, dict):
                q = _bad(k, f"line {k}: expected a JSON object, got {type(q).__name__}")
        out.append((k, q))
    return out


def _bad(line: int, msg: str) -> dict:
    return {"_error": {"line": line, "feasible": False, "error": msg, "field": "query"}}


def run(args) -> int:
    from planner.batch import plan_many
    from planner.network import load_network

    net_path = Path(args.network)
    if not net_path.is_file():
        raise ValueError(f"--network: {file_problem(net_path)}: {net_path}")
    out_path = Path(args.out)
    if out_path.is_dir():  # found before the queries are planned, not after
        raise ValueError(f"--out: is a directory, not a file: {out_path}")
    network = load_network(net_path)
    lines = read_queries(args.queries)
    good = [(k, q) for k, q in lines if "_error" not in q]
    queries = [q for _k, q in good]
    on_done, close = progress_callback(not args.quiet and not args.json, "query")
    try:
        with cluster_client(args) as client:
            answers = plan_many(queries, network, client=client, on_done=on_done)
    finally:
        close()
    by_line = {}
    for (k, q), a in zip(good, answers, strict=True):
        by_line[k] = a if "id" in q else {"line": k, **a}
    if out_path.parent and not out_path.parent.exists():
        out_path.parent.mkdir(parents=True, exist_ok=True)
    counts = {"feasible": 0, "infeasible": 0, "errors": 0}
    with out_path.open("w", encoding="utf-8") as fh:
        for k, q in lines:
            entry = q["_error"] if "_error" in q else by_line[k]
            key = (
                "errors"
                if "error" in entry
                else ("feasible" if entry["feasible"] else "infeasible")
            )
            counts[key] += 1
            fh.write(json.dumps(entry, allow_nan=False) + "\n")
    summary = {"out": str(out_path), "queries": len(lines), **counts}
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"{len(lines)} queries: {counts['feasible']} feasible, {counts['infeasible']} "
            f"infeasible, {counts['errors']} errors; wrote {out_path}"
        )
    return 0
