"""The compiled flight core's cache: where the sources' `__pycache__` cannot be written (a
read-only install), the kernels are compiled once into the user's cache directory and
loaded from there afterwards; the first run says it compiles, the second does not."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[2]
PROBE = """
import sys
from quadctl import compiled
MODEL = ("quadctl.model.dynamics",)  # the model alone: the cheapest kernels to compile
compiled.load(lambda text: print(text, file=sys.stderr, flush=True), MODEL)
from quadctl.model.dynamics import Quadrotor
from quadctl.params import load_vehicle
q = Quadrotor(load_vehicle(), 0.002)
q.step((600.0, 600.0, 600.0, 600.0))
print(repr(q.state().position[2]), compiled.compiled_now(MODEL))
"""


def test_a_read_only_install_compiles_once_into_the_user_cache(tmp_path):
    install = tmp_path / "site"
    shutil.copytree(ROOT / "quadctl", install / "quadctl",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))  # fmt: skip
    for package in install.rglob("__init__.py"):  # a file where each cache directory would go
        (package.parent / "__pycache__").write_text("not a directory")
    env = {**os.environ, "PYTHONPATH": str(install), "XDG_CACHE_HOME": str(tmp_path / "cache"),
           "PYTHONDONTWRITEBYTECODE": "1"}  # fmt: skip
    env.pop("NUMBA_CACHE_DIR", None)
    runs = [subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                           text=True, timeout=900, cwd=tmp_path) for _ in range(2)]  # fmt: skip
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    cached = list((tmp_path / "cache" / "numba").rglob("*.nbi"))
    assert cached, "nothing compiled into the user cache"
    assert "compiling the flight core, once" in runs[0].stderr  # said while it compiled
    (first, compiled_first), (second, compiled_second) = (r.stdout.split() for r in runs)
    assert int(compiled_first) > 0 and int(compiled_second) == 0  # then loaded from there
    assert first == second  # the same step
