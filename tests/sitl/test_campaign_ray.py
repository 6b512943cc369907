"""Campaigns on Ray (issue 11): a real local Ray instance (`--ray local`, 2 CPUs) writes
the table the local pool writes, row for row. Needs the cluster extra
(`pip install -e '.[cluster]'`, which `.ci/run` installs before running this file)."""

from __future__ import annotations

import subprocess

import pytest
from sitl_harness import CLI
from test_campaign import write_spec

pytest.importorskip("ray")


def test_a_campaign_on_a_local_ray_instance_equals_the_local_pool(tmp_path):
    spec = write_spec(tmp_path, runs=6)
    tables = []
    for name, extra in (("local", []), ("ray", ["--ray", "local", "--workers", "2"])):
        out = tmp_path / name
        done = subprocess.run([*CLI, "campaign", str(spec), "--out", str(out), *extra],
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
        tables.append((out / "runs.csv").read_bytes())
    assert tables[0] == tables[1]
    assert tables[0].count(b"\n") == 1 + 12
