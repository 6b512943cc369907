"""Offline runs: the paper's scenarios flown in one process, no network (section IV).

The flight loop is compiled (issue 22): `fly_chunk` steps the law, the model, the sensing
and the recording in one numba kernel over preallocated arrays, a simulated second a call
(so that `progress` is still called once a second; `fly_offline` calls its compiled entry
point, without type dispatch). It calls every part's own kernel and copies none: the
law's frame kernel (`LAW_KERNELS[kind]`, the kernel the law's shell calls in its `step`,
on the shell's own frame), the model's `step`, the helix's `helix_kernel`. What the kernel
cannot draw bit for bit comes from Python, a chunk at a time, from the same seeded
streams in the same order: the disturbances (`samples(n)`, the values of n `sample()`
calls) and the sensor's noise (`Sensor.noise(n)`). The kernel writes the rows of the
record in its column order (`quadctl.record.COLUMNS`) straight into the Recorder's array,
so the record, the metrics and `diverged` are those of the step-by-step loop over the
shells, to the last bit (tests/unit/test_offline_kernel.py, tests/unit/test_golden.py).
A law that is no `FramedLaw` with a kernel of LAW_KERNELS flies that loop
(`fly_stepwise`), to the same record, slower.

numba's cache does not see a change in another module: `fly_chunk` links in the kernels
it calls, so after editing a law (quadctl/control/*.py, quadctl/airframe.py), the model
(quadctl/model/dynamics.py, ground.py) or the helix (quadctl/trajectory.py), touch this
file or clear the __pycache__ directories; tests/unit/test_law_kernels.py, which flies
`fly_offline` under NUMBA_DISABLE_JIT=1 against the compiled loop, catches a stale cache.
"""

from __future__ import annotations

import collections
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import boolean, float64, int64, njit, types, void

from quadctl.control import CascadedController
from quadctl.control.cascade import cascade_frame
from quadctl.control.pid import pid_frame
from quadctl.control.se3 import se3_frame
from quadctl.control.vectors import (
    F_LAW,
    F_OUT,
    F_REF,
    F_STATE,
    O_OMEGA,
    O_SATURATED,
    O_TORQUE,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    RECORD_IN_FRAME,
    STATE_VEC_SIZE,
    X_ATT,
    X_POS,
    X_RATES,
    X_T,
    X_VEL,
    FramedLaw,
    entry_point,
)
from quadctl.metrics import M_SIZE, flight_metrics, metrics_of, metrics_row, metrics_start
from quadctl.model.disturbances import for_scenario
from quadctl.model.dynamics import STEP_WORK_SIZE, Quadrotor, step
from quadctl.params import Gains, VehicleParams
from quadctl.record import COLUMNS, Recorder
from quadctl.state import VehicleState
from quadctl.trajectory import Helix, helix_kernel

SCENARIOS = (1, 2, 3)
PAPER_DURATION_S = 30.0


#: A run whose position error grows past this, or whose state is no longer finite, has
#: diverged: it is stopped there.
DIVERGED_M = 10.0
_LIMIT = DIVERGED_M * DIVERGED_M


@dataclass(frozen=True)
class RunSettings:
    scenario: int = 1
    seed: int = 0
    duration: float = PAPER_DURATION_S
    substeps: int = 1  # RK4 substeps per control period
    disturbance_amplitude: float = 1.0  # × the scenario's bounds
    disturbance_correlation: float = 1.0  # scenario III's gust correlation time, s


@dataclass(frozen=True)
class Sensing:
    """What the controller sees of the true state: Gaussian noise (σ per axis of
    position, velocity, attitude, rates; seeded) and a fixed delay of whole periods."""

    position_noise: float = 0.0
    velocity_noise: float = 0.0
    attitude_noise: float = 0.0
    rate_noise: float = 0.0
    delay_steps: int = 0
    seed: int = 0

    @property
    def noisy(self) -> bool:
        return any((self.position_noise, self.velocity_noise, self.attitude_noise,
                    self.rate_noise))  # fmt: skip


PERFECT = Sensing()


class Sensor:
    """The state the controller is given: the true one `delay_steps` periods old (the
    first state until then), with noise added; the reference stays the flight's time."""

    def __init__(self, sensing: Sensing):
        self.sensing = sensing
        self._rng = np.random.default_rng(sensing.seed)
        self._sigma = np.repeat(
            [sensing.position_noise, sensing.velocity_noise, sensing.attitude_noise,
             sensing.rate_noise], 3,
        )  # fmt: skip
        self._past: collections.deque[VehicleState] = collections.deque()

    def __call__(self, state: VehicleState) -> VehicleState:
        past = self._past  # the last delay_steps + 1 states: the oldest is seen
        past.append(state)
        if len(past) > self.sensing.delay_steps + 1:
            past.popleft()
        seen = past[0]
        if not self.sensing.noisy:
            return seen
        n = (self._rng.standard_normal(12) * self._sigma).tolist()
        p, v, a, r = seen.position, seen.velocity, seen.attitude, seen.rates
        return VehicleState(
            seen.t,
            (p[0] + n[0], p[1] + n[1], p[2] + n[2]),
            (v[0] + n[3], v[1] + n[4], v[2] + n[5]),
            (a[0] + n[6], a[1] + n[7], a[2] + n[8]),
            (r[0] + n[9], r[1] + n[10], r[2] + n[11]),
        )

    def noise(self, n: int) -> np.ndarray:
        """The noise of the next n states seen, float64 (n, 12) [position, velocity,
        attitude, rates]: the draws n calls would take, in their order ((0, 12) when the
        sensing adds none; the delay is the compiled loop's)."""
        if not self.sensing.noisy:
            return _NO_NOISE
        return self._rng.standard_normal((n, 12)) * self._sigma


_NO_NOISE = np.zeros((0, 12))


@dataclass
class RunResult:
    metrics: dict
    recorder: Recorder
    wall_time_s: float
    diverged: bool = False


def fly_offline(
    vehicle: VehicleParams,
    gains: Gains,
    settings: RunSettings,
    progress: Callable[[float, float], None] | None = None,
    plant_vehicle: VehicleParams | None = None,
    sensing: Sensing = PERFECT,
    observe: bool = True,
    law=None,
) -> RunResult:
    """Fly the helix of section IV from rest at the origin; `progress(t, duration)` is
    called once per simulated second. The controller is built for `vehicle`; the plant
    flies `plant_vehicle` (default the same: a campaign's dispersed vehicle otherwise) and
    the controller sees its state through `sensing`. A run that diverges (position error
    beyond `DIVERGED_M`, or a state no longer finite) stops there, `diverged` set.
    `observe` False skips the disturbance observer (passive: the flight is the same).
    `law`: another control law to fly (`quadctl.control.laws.make_law`) instead of the
    paper's with `gains`. Flown by the compiled loop (`fly_chunk`); a law that is no
    `FramedLaw` step by step in Python (`fly_stepwise`), to the same record."""
    controller = law if law is not None else CascadedController(vehicle, gains, observe)
    dt = controller.dt
    plant = Quadrotor(plant_vehicle or vehicle, dt, settings.substeps)
    disturbance = for_scenario(
        settings.scenario, dt, settings.seed, settings.disturbance_amplitude,
        settings.disturbance_correlation,
    )  # fmt: skip
    sense = None if sensing == PERFECT else Sensor(sensing)
    path = Helix()
    recorder = Recorder()
    steps = round(settings.duration / dt)
    state = plant.state()
    controller.reset(state, path.sample(state.t))
    kind = law_kind(controller)
    start = time.perf_counter()
    if kind is None:
        diverged = fly_stepwise(controller, kind, plant, disturbance, sense, path, recorder,
                                steps, settings.duration, progress)  # fmt: skip
        wall = time.perf_counter() - start
        metrics = flight_metrics(recorder.arrays(), dt)
    else:
        M = np.empty(M_SIZE)
        metrics_start(M)
        diverged = _fly_compiled(controller, kind, plant, disturbance, sense, path, recorder,
                                 steps, settings.duration, progress, M)  # fmt: skip
        wall = time.perf_counter() - start
        metrics = metrics_of(M, dt)
    metrics["wall_time_s"] = wall
    metrics["realtime_factor"] = settings.duration / wall if wall > 0 else None
    return RunResult(metrics, recorder, wall, diverged)


#: The frame kernels the compiled loop calls, by law kind (`law_kind`): a law's shell calls
#: the same kernel in its `step`.
LAW_KERNELS = (cascade_frame, pid_frame, se3_frame)


def law_kind(law) -> int | None:
    """The index in LAW_KERNELS of the frame kernel a `FramedLaw` shell's `step` calls (the
    kernel the shell holds the compiled entry point of); None for any other law."""
    if not isinstance(law, FramedLaw):
        return None
    held = getattr(law, "_kernel", None)
    for kind, kernel in enumerate(LAW_KERNELS):
        if held is kernel or held is entry_point(kernel):  # (the first: NUMBA_DISABLE_JIT)
            return kind
    return None


def _fly_compiled(controller, kind, plant, disturbance, sense, path, recorder, steps,
                  duration, progress, M) -> bool:  # fmt: skip
    """`fly_chunk` a simulated second a call, into the recorder's own rows (a record of
    `steps` rows, cut to those flown) and the metrics' accumulator M; whether the run
    diverged."""
    dt = plant.dt
    per_second = max(1, round(1.0 / dt))
    frame = controller.frame.array
    x = np.array(plant.x)
    omega = np.array(plant.omega)
    support = np.zeros(3)
    work = np.zeros(STEP_WORK_SIZE)
    origin = np.array((path.t0, *path.origin))
    delay = 0 if sense is None else sense.sensing.delay_steps
    past = np.zeros((delay + 1, STATE_VEC_SIZE))
    noisy = sense is not None and sense.sensing.noisy
    data = recorder._data = array("d", _ZERO) * (steps * ROW_SIZE)
    rows = np.frombuffer(data).reshape(steps, ROW_SIZE)  # the kernel writes the record
    t, done, diverged = plant.t, 0, False
    while done < steps and not diverged:
        end = min(steps, done + per_second)
        m = end - done
        noise = sense.noise(m) if noisy else _NO_NOISE
        done, t, diverged = _fly_chunk(
            kind, frame, x, omega, support, work, plant.P, plant.ground.G, dt,
            plant.substeps, origin, disturbance.samples(m), noise, noisy, rows, past, M,
            done, end, delay, _LIMIT, t,
        )  # fmt: skip
        if progress is not None and not diverged and done % per_second == 0:
            progress(t, duration)
    del rows  # (no view of the record left: it may be cut)
    if done < steps:
        del data[done * ROW_SIZE :]
    plant.x, plant.omega, plant.t = x, omega, t
    return diverged


_ZERO = array("d", [0.0])


def fly_stepwise(controller, kind, plant, disturbance, sense, path, recorder, steps,
                 duration, progress) -> bool:  # fmt: skip
    """The loop over the shells, one Python step at a time (for a law that is no
    `FramedLaw`); whether the run diverged."""
    per_second = max(1, round(1.0 / plant.dt))
    for k in range(1, steps + 1):
        state = plant.state()
        ref = path.sample(state.t)
        out = controller.step(state if sense is None else sense(state), ref)
        recorder.append(state, ref, out)
        p, pd = state.position, ref.position
        e2 = (pd[0] - p[0]) ** 2 + (pd[1] - p[1]) ** 2 + (pd[2] - p[2]) ** 2
        if not e2 < _LIMIT:  # also NaN
            return True
        plant.step(out.omega, *disturbance.sample())
        if progress is not None and k % per_second == 0:
            progress(plant.t, duration)
    return False


ROW_SIZE = sum(COLUMNS.values())  # a row of the record (quadctl.record.COLUMNS, in order)

_VEC = float64[::1]
_ROWS = float64[:, ::1]


@njit(cache=True)
def _record_row(row, now, frame):
    """A step's row of the record (record.COLUMNS, as `RECORD_IN_FRAME` finds it in a
    law's frame): the true state `now` (state-vector layout) in place of the state the law
    saw, the reference and the law's output from the frame."""
    for i in range(ROW_SIZE):
        j = RECORD_IN_FRAME[i]
        row[i] = now[j - F_STATE] if j < F_REF else frame[j]


@njit(
    types.Tuple((int64, float64, boolean))(
        int64, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, _VEC, float64, int64, _VEC, _ROWS, _ROWS,
        boolean, _ROWS, _ROWS, _VEC, int64, int64, int64, float64, float64,
    ),
    cache=True,
)  # fmt: skip
def fly_chunk(kind, frame, x, omega, support, work, P, G, dt, substeps, origin, disturbance,
              noise, noisy, rows, past, M, first, end, delay, limit, t):  # fmt: skip
    """Steps `first` .. `end` − 1 of a flight from time `t`; (the steps done, the time
    after them, whether the run diverged).

    Per step: the true state (x, the model's X, at t) into `past` (a ring of the last
    `delay` + 1 states, state-vector layout: row k mod its length), the helix
    (`helix_kernel`, origin [t0, ox, oy, oz]); the state the law sees, that of step
    max(0, k − delay) plus `noise[k − first]` when `noisy`, and the reference into the
    frame; the law (its frame kernel, LAW_KERNELS[kind]); the step into the metrics'
    accumulator M (`metrics_row`) and, when `rows` has rows, into `rows[k]`
    (record.COLUMNS); then, unless ‖p^d − p‖² ≥ `limit` or is NaN (diverged: it stops
    there, its row counted), the model's `step` under the command and the disturbance row
    [Δf_I, Δf_o] `disturbance[k − first]`, and t += dt.
    """
    sv = frame[F_STATE:F_REF]
    rv = frame[F_REF:F_OUT]
    out = frame[F_OUT:F_LAW]
    record = rows.shape[0] > 0
    ring = past.shape[0]
    for k in range(first, end):
        now = past[k % ring]
        now[:X_T] = x[:X_T]
        now[X_T] = t
        pd, vd, ad, yaw = helix_kernel(t - origin[0], origin[1], origin[2], origin[3])
        for j in range(3):
            rv[R_POS + j] = pd[j]
            rv[R_VEL + j] = vd[j]
            rv[R_ACC + j] = ad[j]
        rv[R_YAW] = yaw
        seen = past[(k - delay) % ring] if k >= delay else past[0]
        sv[:] = seen
        if noisy:  # noise columns: position, velocity, attitude, rates
            n = k - first
            for j in range(3):
                sv[X_POS + j] += noise[n, j]
                sv[X_VEL + j] += noise[n, 3 + j]
                sv[X_ATT + j] += noise[n, 6 + j]
                sv[X_RATES + j] += noise[n, 9 + j]
        if kind == 0:
            cascade_frame(frame)
        elif kind == 1:
            pid_frame(frame)
        else:
            se3_frame(frame)
        saturated = out[O_SATURATED] != 0.0
        metrics_row(M, t, x[X_POS : X_POS + 3], pd, out[O_OMEGA : O_OMEGA + 4], saturated,
                    out[O_TORQUE : O_TORQUE + 3])  # fmt: skip
        if record:
            _record_row(rows[k], now, frame)
        e0 = pd[0] - x[X_POS]
        e1 = pd[1] - x[X_POS + 1]
        e2 = pd[2] - x[X_POS + 2]
        if not e0 * e0 + e1 * e1 + e2 * e2 < limit:  # also NaN
            return k + 1, t, True
        n = k - first
        command = (out[O_OMEGA], out[O_OMEGA + 1], out[O_OMEGA + 2], out[O_OMEGA + 3])
        inner = (disturbance[n, 0], disturbance[n, 1], disturbance[n, 2])
        outer = (disturbance[n, 3], disturbance[n, 4], disturbance[n, 5])
        step(x, omega, command, inner, outer, dt, substeps, P, G, support, work)
        t += dt
    return end, t, False


_fly_chunk = entry_point(fly_chunk)  # its compiled code, called without type dispatch


@njit(
    void(int64, _ROWS, _ROWS, _ROWS, _ROWS, _ROWS, _ROWS, _ROWS, float64, int64, _VEC,
         float64[:, :, ::1], float64[:, :, ::1], boolean[::1], float64[:, :, ::1], int64[::1],
         _ROWS, int64[::1], _VEC, boolean[::1], int64, float64),
    cache=True,
)  # fmt: skip
def fly_block(kind, frames, xs, omegas, supports, works, Ps, Gs, dt, substeps, origin,
              disturbances, noises, noisy, pasts, delays, Ms, done, ts, diverged, end,
              limit):  # fmt: skip
    """A block of runs of one law (`kind`), each its own row of every array, stepped
    together from their `done` steps (the same for all that fly) to `end`: `fly_chunk`
    per run that has not diverged, with no record, its metrics into its row of Ms.
    Per run r: its law's frame, state, motors, ground support, scratch, packed vehicle
    and ground (`pack_vehicle`, `pack_ground`), disturbance rows, sensor noise (`noisy`),
    the ring of its past states (the first delays[r] + 1 rows of pasts[r]); `done`, `ts`
    and `diverged` advance in place."""
    no_rows = np.zeros((0, ROW_SIZE))
    for r in range(frames.shape[0]):
        if diverged[r]:
            continue
        done[r], ts[r], diverged[r] = fly_chunk(
            kind, frames[r], xs[r], omegas[r], supports[r], works[r], Ps[r], Gs[r], dt,
            substeps, origin, disturbances[r], noises[r], noisy[r], no_rows,
            pasts[r, : delays[r] + 1], Ms[r], done[r], end, delays[r], limit, ts[r],
        )  # fmt: skip
