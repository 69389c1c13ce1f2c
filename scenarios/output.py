"""Writing a scenario's results: ``results.csv``, ``results.json`` and the PNG plots.

One row per plan, columns in the order of ``ScenarioResult.columns`` (query, swept parameters,
results: ``distance_m`` [m], ``energy_wh`` [Wh], ``drive_time_s``, ``charge_time_s``,
``total_time_s`` [s], ``soc_final`` [-], ``charged_wh`` [Wh], stops, path, reason). In the CSV
lists are joined by ``;`` and missing values are empty; the JSON is :meth:`to_json` of the
result (``allow_nan=False``: every number is finite).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from .plots import write_plots

__all__ = ["write_csv", "write_json", "write_results"]


def write_csv(result, path) -> Path:
    """Write the results table as CSV.

    Parameters
    ----------
    result : scenarios.sweep.ScenarioResult
        The computed scenario.
    path : str or pathlib.Path
        The CSV file.

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=result.columns)
        writer.writeheader()
        for row in result.rows:
            flat = {}
            for k in result.columns:
                v = row.get(k)
                if isinstance(v, list):
                    v = ";".join(map(str, v))
                elif v is None:
                    v = ""
                flat[k] = v
            writer.writerow(flat)
    return path


def write_json(result, path) -> Path:
    """Write the results table as JSON (:meth:`ScenarioResult.to_json`).

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    path.write_text(json.dumps(result.to_json(), indent=1, allow_nan=False))
    return path


def write_results(result, out_dir) -> dict[str, Path]:
    """Write ``results.csv``, ``results.json`` and the PNG plots into ``out_dir``.

    Parameters
    ----------
    result : scenarios.sweep.ScenarioResult
        The computed scenario; its ``out_dir`` and ``files`` are set.
    out_dir : str or pathlib.Path
        Output directory, created if needed.

    Returns
    -------
    dict of str to pathlib.Path
        ``"csv"``, ``"json"`` and one entry per plot.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {
        "csv": write_csv(result, out / "results.csv"),
        "json": write_json(result, out / "results.json"),
    }
    files.update(write_plots(result, out))
    result.out_dir = out
    result.files = files
    return files
