"""The compiled laws (issue 22): each law's kernel step called on its arrays against its
Python shell, the kernels called from a compiled loop, the compiled kernels against the
same source run by the interpreter (NUMBA_DISABLE_JIT=1, which also catches a stale numba
cache), the ISMC's first step and the mixer worked out by hand, and the scalar helpers
that keep the kernels bit for bit with the Python laws they replaced."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from quadctl.airframe import mix, mixer_params
from quadctl.control.cascade import (
    CascadedController,
    cascade_params,
    cascade_reset,
    cascade_state,
    cascade_step,
)
from quadctl.control.laws import law_names, make_law
from quadctl.control.numeric import hypot
from quadctl.control.pid import (
    PID_STATE_SIZE,
    PidController,
    PidGains,
    pid_params,
    pid_reset,
    pid_step,
)
from quadctl.control.position import (
    IS_INTEGRAL,
    IS_SURFACE,
    ISMC_STATE_SIZE,
    ismc_params,
    ismc_reset,
    ismc_step,
)
from quadctl.control.se3 import SE3_STATE_SIZE, Se3Controller, Se3Gains, se3_params, se3_step
from quadctl.control.vectors import OUT_SIZE, X_T, output_of, ref_array, state_array
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle
from quadctl.state import Reference, VehicleState
from quadctl.trajectory import Helix

ROOT = Path(__file__).parents[2]
VEHICLE = load_vehicle()


def _cascade():
    gains = load_gains("tuned", 3)
    G = cascade_params(VEHICLE, gains)
    S = cascade_state(VEHICLE)
    return (CascadedController(VEHICLE, gains), S, G,
            lambda sv, rv: cascade_reset(sv, rv, S, G), cascade_step)  # fmt: skip


def _pid():
    gains = PidGains()
    S, G = np.zeros(PID_STATE_SIZE), pid_params(VEHICLE, gains)
    return PidController(VEHICLE, gains), S, G, lambda sv, rv: pid_reset(S), pid_step


def _se3():
    gains = Se3Gains()
    S, G = np.zeros(SE3_STATE_SIZE), se3_params(VEHICLE, gains)
    return Se3Controller(VEHICLE, gains), S, G, lambda sv, rv: None, se3_step


@pytest.mark.parametrize("make", [_cascade, _pid, _se3], ids=["bsmc", "pid", "se3"])
def test_the_kernel_step_is_the_shells_step(make):
    """The helix from rest for 1.5 s (the climb saturates the motors, the move onto the
    path meets the tilt guard, scenario III's gusts act): the law's kernel on arrays packed
    here gives the shell's ControlOutput exactly, at every step."""
    shell, S, G, reset, step = make()
    plant, path = Quadrotor(VEHICLE, shell.dt), Helix()
    rng = np.random.default_rng(1)
    state, out = plant.state(), np.zeros(OUT_SIZE)
    shell.reset(state, path.sample(0.0))
    reset(state_array(state), ref_array(path.sample(0.0)))
    saturated = 0
    for _ in range(750):
        state = plant.state()
        ref = path.sample(state.t)
        expected = shell.step(state, ref)
        step(state_array(state), ref_array(ref), S, G, out)
        assert output_of(out) == expected
        saturated += expected.saturated
        plant.step(expected.omega, tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-2, 2, 3)))
    assert saturated > 0


def test_a_compiled_loop_calls_the_cascade_step():
    """cascade_step inside an @njit loop (as a compiled offline loop will call it), from a
    tilted, yawed, moving state held for 0.1 s, gives the shell's outputs, step by step."""

    @njit
    def hold(state_vec, ref_vec, S, G, out, record):
        for k in range(record.shape[0]):
            state_vec[X_T] += 0.002
            cascade_step(state_vec, ref_vec, S, G, out)
            record[k, :] = out

    gains = load_gains("tuned", 1)
    state = VehicleState(0.0, (0.1, -0.2, 0.9), (0.3, 0.0, -0.1), (0.05, -0.02, 0.3),
                         (0.1, 0.0, -0.2))  # fmt: skip
    ref = Reference((0.0, 0.0, 1.0), yaw=0.2)
    S, G = cascade_state(VEHICLE), cascade_params(VEHICLE, gains)
    sv, rv, out = state_array(state), ref_array(ref), np.zeros(OUT_SIZE)
    cascade_reset(sv, rv, S, G)
    record = np.zeros((50, OUT_SIZE))
    hold(sv, rv, S, G, out, record)
    shell = CascadedController(VEHICLE, gains)
    shell.reset(state, ref)
    t = 0.0
    for k in range(50):
        t += 0.002
        assert output_of(record[k]) == shell.step(state._replace(t=t), ref)
    assert np.any(record[:, 0] != record[0, 0])  # it did something


# Run twice: compiled in this process, and by the interpreter in a child with
# NUMBA_DISABLE_JIT=1: every law, scenario III (gusts), from rest, 0.4 s, offline.
SCRIPT = """
import sys

import numpy as np

from quadctl.control.cascade import cascade_step
from quadctl.control.laws import law_names, make_law
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_vehicle


def flights():
    assert not hasattr(cascade_step, "py_func")  # a plain function: interpreted
    vehicle = load_vehicle()
    out = {}
    for name in law_names():
        law = make_law(name, vehicle, None, 3)
        rec = fly_offline(vehicle, None, RunSettings(3, 0, 0.4), law=law).recorder.arrays()
        for key, value in rec.items():
            out[f"{name}:{key}"] = value
    return out


if __name__ == "__main__":
    np.savez(sys.argv[1], **flights())
"""


def test_compiled_kernels_equal_the_interpreted_source(tmp_path):
    script = tmp_path / "flights.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, str(script), str(tmp_path / "interpreted.npz")], env=env,
                   cwd=ROOT, check=True, timeout=600)  # fmt: skip
    assert hasattr(cascade_step, "py_func")  # a numba dispatcher: compiled here
    vehicle = load_vehicle()
    with np.load(tmp_path / "interpreted.npz") as interpreted:
        assert {k.split(":")[0] for k in interpreted.files} == set(law_names())
        for name in law_names():
            law = make_law(name, vehicle, None, 3)
            compiled = fly_offline(vehicle, None, RunSettings(3, 0, 0.4), law=law)
            for key, value in compiled.recorder.arrays().items():
                other = interpreted[f"{name}:{key}"]
                assert value.shape == other.shape
                assert np.array_equal(value, other, equal_nan=True), f"{name} {key}"


def test_the_first_ismc_step_by_hand():
    """Level and at rest, 10 cm behind the reference in x, tuned gains (α₁ 36, α₂ 12, β_o 2.5,
    ε_o 0.5): the reset puts ∫p^e_x = −α₂ 0.1/α₁ on s_o = 0; one period later
    s_o,x = α₁ 0.1 dt, Sgn = s_o,x/ε_o, Ê = (α₁ 0.1 + β_o Sgn, 0, g) (drag at v = 0 is
    nothing), inside the tilt cone: φ^d = 0, θ^d = atan(Ê_x/g), u_th = m ‖Ê‖."""
    gains = load_gains("tuned", 1)
    dt = 0.002
    state = VehicleState(0.0, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    ref = Reference((0.1, 0.0, 1.0))
    S, P = np.zeros(ISMC_STATE_SIZE), ismc_params(VEHICLE, gains)
    sv, rv = state_array(state), ref_array(ref)
    ismc_reset(sv, rv, S, P)
    assert S[IS_INTEGRAL] == pytest.approx(-12.0 * 0.1 / 36.0, rel=1e-15)
    phi_d, theta_d, psi_d, thrust = ismc_step(sv, rv, dt, S, P, (0.7, -0.4, 1.1))
    s_x = 36.0 * 0.1 * dt  # (a Δf̂_o given, and ignored: no feedforward in these gains)
    e_x = 36.0 * 0.1 + 2.5 * s_x / 0.5
    assert S[IS_SURFACE] == pytest.approx(s_x, rel=1e-9)
    assert S[IS_SURFACE + 1] == 0.0 and S[IS_SURFACE + 2] == 0.0
    assert phi_d == 0.0 and psi_d == 0.0
    assert theta_d == pytest.approx(math.atan2(e_x, 9.81), rel=1e-12)
    assert thrust == pytest.approx(0.47 * math.sqrt(e_x**2 + 9.81**2), rel=1e-12)


def test_the_disturbance_feedforward_by_hand():
    """The same step with disturbance_feedforward k = 0.5 and Δf̂_o = (0.7, −0.4, 1.1) m/s²:
    Ê = (α₁ 0.1 + β_o Sgn − k 0.7, k 0.4, g − k 1.1); with Δf̂_o = 0 the paper's step."""
    from dataclasses import replace

    gains = replace(load_gains("tuned", 1), disturbance_feedforward=0.5)
    dt, d = 0.002, (0.7, -0.4, 1.1)
    state = VehicleState(0.0, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    sv, rv = state_array(state), ref_array(Reference((0.1, 0.0, 1.0)))
    S, P = np.zeros(ISMC_STATE_SIZE), ismc_params(VEHICLE, gains)
    ismc_reset(sv, rv, S, P)
    phi_d, theta_d, _, thrust = ismc_step(sv, rv, dt, S, P, d)
    e = (36.0 * 0.1 + 2.5 * 36.0 * 0.1 * dt / 0.5 - 0.35, 0.2, 9.81 - 0.55)
    assert thrust == pytest.approx(0.47 * math.sqrt(sum(x * x for x in e)), rel=1e-12)
    assert theta_d == pytest.approx(math.atan2(e[0], e[2]), rel=1e-12)
    assert phi_d == pytest.approx(math.asin(-e[1] / math.sqrt(sum(x * x for x in e))), rel=1e-12)
    S2 = np.zeros(ISMC_STATE_SIZE)
    ismc_reset(sv, rv, S2, P)
    paper = ismc_params(VEHICLE, load_gains("tuned", 1))
    S3 = np.zeros(ISMC_STATE_SIZE)
    ismc_reset(sv, rv, S3, paper)
    assert ismc_step(sv, rv, dt, S2, P, (0.0,) * 3) == ismc_step(sv, rv, dt, S3, paper, d)


def test_the_mixer_by_hand():
    """Plus layout (rotor 2 at −y, rotor 4 at +y, spins +−+−): a collective T and a roll
    torque τ_φ share as ω₁² = ω₃² = T/4b, ω₄² − ω₂² = τ_φ/(b l), ω₂² + ω₄² = T/2b (no yaw
    from the spins); past ω_max the roll torque is kept and the thrust gives way."""
    b, arm = VEHICLE.thrust_coefficient, VEHICLE.arm_length
    P = mixer_params(VEHICLE)
    thrust, roll = 0.47 * 9.81, 0.05
    w1, w2, w3, w4, saturated = mix(thrust, roll, 0.0, 0.0, P)
    base = thrust / (4.0 * b)
    assert not saturated
    assert w1 == pytest.approx(math.sqrt(base), rel=1e-12)
    assert w3 == pytest.approx(math.sqrt(base), rel=1e-12)
    assert w2 == pytest.approx(math.sqrt(base - roll / (2.0 * b * arm)), rel=1e-12)
    assert w4 == pytest.approx(math.sqrt(base + roll / (2.0 * b * arm)), rel=1e-12)
    hi = VEHICLE.motors.omega_max
    *w, saturated = mix(0.98 * VEHICLE.max_thrust, 0.3, 0.0, 0.0, P)
    assert saturated and max(w) == pytest.approx(hi, rel=1e-12)
    assert b * arm * (w[3] ** 2 - w[1] ** 2) == pytest.approx(0.3, rel=1e-9)


def test_hypot_is_cpythons_bit_for_bit():
    """The kernels' hypot against math.hypot (libm's hypot differs in the last bit for
    about one input in 200), over magnitudes from subnormal to huge and the special
    values."""
    rng = np.random.default_rng(0)
    for scale in (1e-310, 1e-300, 1e-3, 1.0, 37.0, 1e300):
        xs = rng.normal(size=20_000) * scale
        ys = rng.normal(size=20_000) * scale * rng.uniform(0.0, 1.0, 20_000)
        for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
            assert hypot(x, y) == math.hypot(x, y), (x, y)
    for x, y in ((0.0, -0.0), (math.inf, math.nan), (math.nan, 1.0), (-3.0, 4.0), (5e-324, 0.0)):
        a, b = hypot(x, y), math.hypot(x, y)
        assert a == b or (math.isnan(a) and math.isnan(b))
