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
        """Start drawing each directory's figures (as `draw_report` draws them) and with
        `fleet` (a directory, the vehicles' names) that fleet's fleet.png: a `Drawing`,
        whose `result()` waits for them while the caller writes its reports."""
        try:
            jobs = [[self._pool.submit(draw_one, d, n) for n in FIGURES] for d in directories]
            fleet_job = self._pool.submit(draw_fleet, *fleet) if fleet else None
        except BrokenProcessPool:
            jobs, fleet_job = None, None
        return Drawing(jobs, fleet_job, directories, fleet)

    def close(self, at_once: bool = False) -> None:
        """No more figures: the workers end, after the figure each is drawing (`at_once`:
        killed now)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        if at_once:
            for worker in multiprocessing.active_children():
                worker.kill()


class Drawing:
    """Figures on their way: `result()` gives the figures drawn, a list per directory, and
    the fleet's fleet.png (None without); drawn in this process if the workers died."""

    def __init__(self, jobs, fleet_job, directories: list[Path], fleet) -> None:
        self._jobs, self._fleet_job = jobs, fleet_job
        self._directories, self._fleet = directories, fleet

    def result(self) -> tuple[list[list[Path]], Path | None]:
        try:
            if self._jobs is not None:
                drawn = [[p for job in row if (p := job.result()) is not None]
                         for row in self._jobs]  # fmt: skip
                return drawn, self._fleet_job.result() if self._fleet_job else None
        except BrokenProcessPool:
            pass
        fleet = draw_fleet(*self._fleet) if self._fleet else None
        return [draw_report(d) for d in self._directories], fleet
