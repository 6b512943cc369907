"""A flight's figures drawn in worker processes started before the stop (issue 20: a
stop in seconds). This module does not import matplotlib: the workers do."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from quadctl.offline.report import FIGURES, draw_fleet, draw_one, draw_report, start_worker


class Plotter:
    """A flight's figures drawn by worker processes started ahead of the stop. Started as
    the flight begins, at the lowest CPU priority (so a real-time flight does not feel
    them), each worker first draws one small figure of each kind, paying matplotlib's
    first-figure costs (fonts, mathtext, the 3-D axes) while the vehicle flies; a stop
    then only draws, `workers` figures at a time. The workers die with this process."""

    def __init__(self, workers: int = 2) -> None:
        self._pool = ProcessPoolExecutor(workers, multiprocessing.get_context("spawn"),
                                         start_worker, (os.getpid(),))  # fmt: skip
        for _ in range(workers):  # each submit starts a worker while none is idle
            self._pool.submit(int)

    def draw(self, directories: list[Path], fleet: tuple[Path, list[str]] | None = None):
        """Each directory's figures (as `draw_report` draws them), a list per directory,
        and with `fleet` (a directory, the vehicles' names) that fleet's fleet.png (None
        without); drawn here, in this process, if the workers have died."""
        try:
            jobs = [[self._pool.submit(draw_one, d, n) for n in FIGURES] for d in directories]
            fleet_job = self._pool.submit(draw_fleet, *fleet) if fleet else None
            drawn = [[path for job in row if (path := job.result()) is not None] for row in jobs]
            return drawn, fleet_job.result() if fleet_job else None
        except BrokenProcessPool:
            return [draw_report(d) for d in directories], draw_fleet(*fleet) if fleet else None

    def close(self, at_once: bool = False) -> None:
        """No more figures: the workers end, after the figure each is drawing (`at_once`:
        killed now)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        if at_once:
            for worker in multiprocessing.active_children():
                worker.kill()
