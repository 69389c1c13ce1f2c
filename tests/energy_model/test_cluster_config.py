"""The shipped Dask configuration for a cluster of one's own (examples/dask) sets what the
library's local cluster sets (energy_model.cluster.worker_config), so the README's
`DASK_CONFIG=examples/dask dask worker ...` gives workers the measured environment."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_dask_config_equals_the_local_cluster_settings():
    from energy_model.cluster import worker_config

    expected = worker_config()
    code = (
        "import json, sys, dask, distributed\n"
        "keys = json.loads(sys.argv[1])\n"
        "print(json.dumps({k: dask.config.get(k) for k in keys}))\n"
    )
    env = {**os.environ, "DASK_CONFIG": str(ROOT / "examples" / "dask")}
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(list(expected))],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    got = json.loads(out.stdout)
    env_got = {k: str(v) for k, v in got.pop("distributed.nanny.pre-spawn-environ").items()}
    env_expected = dict(expected.pop("distributed.nanny.pre-spawn-environ"))
    assert env_got == env_expected
    assert got == expected
