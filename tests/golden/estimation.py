"""The estimation fixture (issue 22): the complementary filter, its accelerometer check and
the predictor on a fixed sequence, recorded from the scalar code before they were compiled
(96e47ec) into tests/golden/estimation.npz; tests/unit/test_golden.py replays it.

    python tests/golden/estimation.py           # rewrites tests/golden/estimation.npz

The sequence: a 6 s flight of the helix as HIL_STATE carries it (quantised), a gap of two
periods every 97 states, and from 3 s on an accelerometer biased by 1 g (which the check
finds implausible) and 4 readings in every 50 zero under the thrust (absent after 3); then 20
predictions of up to 19 periods from a random state under a random command history.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
ESTIMATION = HERE / "estimation.npz"
DT = 0.002
TIME_CONSTANT = 0.05


def measured_flight():
    """(measured state, world acceleration from its accelerometer) along a helix flight."""
    from bridge import mavlink as wire
    from bridge.frames import LocalTangentPlane
    from quadctl.control import CascadedController
    from quadctl.model.dynamics import Quadrotor
    from quadctl.params import load_gains, load_vehicle
    from quadctl.trajectory import Helix

    vehicle = load_vehicle()
    ctrl = CascadedController(vehicle, load_gains("tuned"))
    plant, ltp, mav, path = (
        Quadrotor(vehicle, DT),
        LocalTangentPlane(),
        wire.new_mavlink(1, 1),
        Helix(),
    )
    ctrl.reset(plant.state(), path.sample(0.0))
    for k in range(3000):
        true = plant.state()
        frame = wire.encode_hil_state(mav, ltp, true, plant.specific_force())
        values = wire.HIL_STATE.unpack(frame)
        measured = wire.state_from_hil_state(values, ltp)
        if k % 97 == 5:
            measured = measured._replace(t=measured.t + 2 * DT)
        yield k, measured, wire.specific_force_from(values)
        plant.step(ctrl.step(true, path.sample(true.t)).omega)


def record(estimator, predictor, gravity: float = 9.81) -> dict[str, np.ndarray]:
    """Outputs of the modules `estimator` and `predictor` on the fixed sequence."""
    est = estimator.StateEstimator(DT, TIME_CONSTANT)
    check = estimator.AccelerometerCheck(gravity, TIME_CONSTANT)
    estimates, innovations, verdicts = [], [], []
    for k, measured, force in measured_flight():
        if k == 0:
            est.reset(measured)
        if k >= 1500:
            force = (force[0] + gravity, force[1], force[2])
        accel = estimator.accelerometer_acceleration(measured.attitude, force, gravity)
        estimate = est.step(measured, accel)
        estimates.append((*estimate.position, *estimate.velocity))
        innovations.append(est.innovation)
        thrust = 12.0 if k >= 1500 and k % 50 < 4 else 0.0
        verdicts.append(
            f"{check.reads_zero(thrust)}|{check.consistent(measured.t, est.innovation)}"
        )
    return {
        "estimates": np.array(estimates),
        "innovations": np.array(innovations),
        "verdicts": np.array(verdicts),
        "predictions": predictions(predictor),
    }


def predictions(predictor) -> np.ndarray:
    """20 predictions of 0–19 periods: the predicted state vectors (t first)."""
    from quadctl.params import load_vehicle
    from quadctl.state import VehicleState

    rng = np.random.default_rng(22)
    history = predictor.CommandHistory()
    for i in range(400):
        history.add(i * DT, tuple(float(w) for w in rng.uniform(300.0, 800.0, 4)))
    model = predictor.StatePredictor(load_vehicle(), DT)
    out = []
    for n in range(20):
        v = [float(x) for x in rng.uniform(-0.5, 0.5, 12)]
        state = VehicleState(
            0.2 + 0.01 * n, tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]), tuple(v[9:12])
        )
        disturbance = tuple(float(x) for x in rng.uniform(-1.0, 1.0, 3))
        s = model.predict(state, state.t + n * DT, history, disturbance)
        out.append((s.t, *s.position, *s.velocity, *s.attitude, *s.rates))
    return np.array(out)


def main() -> int:
    from quadctl.flight import estimator, predictor

    np.savez_compressed(ESTIMATION, **record(estimator, predictor))
    print(f"wrote {ESTIMATION}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
