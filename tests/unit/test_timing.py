"""The pieces of issue 7 alone: the time base of the control law and the estimator, the
plant clock seen through a link, the link's health, the predictor, the accelerometer
check and the impairment proxy."""

from __future__ import annotations

import itertools
import random
import socket
import threading
import time

import numpy as np
import pytest

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from bridge.impair import Impairment, LinkImpairer
from quadctl.control import CascadedController
from quadctl.flight.computer import EstimatorSettings, FlightComputer
from quadctl.flight.estimator import (
    AccelerometerCheck,
    StateEstimator,
    accelerometer_acceleration,
)
from quadctl.flight.link_clock import (
    ARRIVAL_PHASE,
    LinkClock,
    LinkHealth,
    RecentSamples,
    SpeedMeter,
)
from quadctl.flight.predictor import CommandHistory, StatePredictor
from quadctl.model.dynamics import Quadrotor
from quadctl.state import VehicleState, elapsed
from quadctl.trajectory import Helix

DT = 0.002


def helix_flight(vehicle, gains, seconds: float, scenario_gust=None):
    """The offline helix on true states: [(state, reference, specific force)] per step."""
    ctrl = CascadedController(vehicle, gains)
    plant = Quadrotor(vehicle, DT)
    path = Helix()
    ctrl.reset(plant.state(), path.sample(0.0))
    out = []
    for _ in range(round(seconds / DT)):
        s = plant.state()
        ref = path.sample(s.t)
        out.append((s, ref, plant.specific_force()))
        plant.step(ctrl.step(s, ref).omega, (0.0, 0.0, 0.0), scenario_gust or (0.0, 0.0, 0.0))
    return out


# --- the time base ------------------------------------------------------------------------


def test_elapsed_is_the_period_to_the_microsecond():
    assert elapsed(1.0, None, DT) == DT  # the first step after a reset
    assert elapsed(0.006, 0.004, DT) == DT  # float noise of whole-µs stamps
    assert elapsed(0.0060004, 0.004, DT) == DT
    assert elapsed(0.008, 0.004, DT) == pytest.approx(0.004)  # a lost state: twice
    assert elapsed(0.004, 0.004, DT) == 0.0


def test_the_law_gives_the_same_integrals_with_states_dropped(vehicle, tuned):
    """The same flight, once with every state and once with 20 % of them dropped at random:
    ∫p^e and the command filter agree at the common steps to within 3 % of their range
    (measured: 1.3 % for ∫p^e, the rectangle rule over the longer steps); with a fixed
    period per step ∫p^e is off by 46 %."""
    flight = helix_flight(vehicle, tuned, 6.0)
    rng = random.Random(3)
    kept = [k for k in range(len(flight)) if k == 0 or rng.random() > 0.2]

    def run(indices, fixed_period=False):
        law = CascadedController(vehicle, tuned)
        law.reset(flight[0][0], flight[0][1])
        out = {}
        for k in indices:
            state, ref, _ = flight[k]
            if fixed_period:  # the old bookkeeping: every state one period on
                state = state._replace(t=law._t + DT if law._t is not None else state.t)
            law.step(state, ref)
            out[k] = (list(law.position.integral), list(law.filter.x), list(law.filter.xd))
        return out

    full, sparse, fixed = run(range(len(flight))), run(kept), run(kept, fixed_period=True)
    common = [k for k in kept if k * DT > 1.0]  # after the move onto the path
    for part, name in ((0, "integral"), (1, "filter angle"), (2, "filter rate")):
        a = np.array([full[k][part] for k in common])
        b = np.array([sparse[k][part] for k in common])
        c = np.array([fixed[k][part] for k in common])
        scale = np.abs(a).max()
        err, err_fixed = np.abs(a - b).max() / scale, np.abs(a - c).max() / scale
        print(f"{name}: dropped states {err:.2e}, fixed period {err_fixed:.2e} of its range")
        assert err < 0.03
        assert err_fixed > 5 * err


def test_the_estimator_gives_the_same_estimate_with_states_dropped(vehicle, tuned):
    flight = helix_flight(vehicle, tuned, 4.0)
    rng = random.Random(5)
    kept = [k for k in range(len(flight)) if k == 0 or rng.random() > 0.3]
    results = []
    for indices in (range(len(flight)), kept):
        est = StateEstimator(DT, 0.05)
        est.reset(flight[0][0])
        last, out = None, {}
        for k in indices:
            state, _, force = flight[k]
            a = (0.0, 0.0, 0.0) if last is None else last
            out[k] = est.step(state, a)
            last = accelerometer_acceleration(state.attitude, force, vehicle.gravity)
        results.append(out)
    full, sparse = results
    worst = max(
        max(abs(x - y) for x, y in zip(full[k].position, sparse[k].position, strict=True))
        for k in kept
        if k * DT > 0.5
    )
    assert worst < 2e-4  # m, on true (unquantised) states: the filter bridges the gaps


# --- the plant's clock through a link -----------------------------------------------------


def feed_link(clock, seconds, down, up, jitter, rng, w0=100.0, speed=1.0):
    """Arrivals of a plant sending a state every period and answering TIMESYNC at 10 Hz
    over a link with delays `down`/`up` + U(0, jitter)."""
    t = 0.0
    next_sync = 0.0
    while t < seconds:
        send = w0 + t / speed
        clock.on_state(t, send + down + jitter * rng.random())
        if send >= next_sync + w0:
            next_sync += 0.1
            out = send + 0.0003
            at_plant = out + up + jitter * rng.random()
            back = at_plant + down + jitter * rng.random()
            clock.on_timesync(out, (at_plant - w0) * speed, back)
        t += DT


@pytest.mark.parametrize(("down", "up", "jitter"), [(0.0002, 0.0002, 0.0), (0.03, 0.03, 0.01)])
def test_link_clock_finds_the_plants_clock_and_the_delays(down, up, jitter):
    clock = LinkClock(DT)
    feed_link(clock, 3.0, down, up, jitter, random.Random(1))
    assert clock.ready and clock.synchronised
    assert clock.w0 == pytest.approx(100.0, abs=0.001 + jitter / 4)
    assert clock.downlink == pytest.approx(down + jitter / 2, abs=0.002)
    assert clock.uplink == pytest.approx(up + jitter / 2, abs=0.003)
    # a command leaving now acts from the period its arrival falls in
    now = 100.0 + 2.0
    t = clock.acting_time(now, 2.0 - 0.05)
    arrival = now + clock.uplink - clock.w0  # at the plant, in its time
    assert t == pytest.approx(np.floor(arrival / DT) * DT, abs=1e-9)
    # and one sent at send_time(T) arrives in the middle of T's period
    arrival = clock.send_time(2.5) + clock.uplink - clock.w0
    assert arrival == pytest.approx(2.5 + ARRIVAL_PHASE * DT, abs=1e-9)


def test_link_clock_without_timesync_rests_on_the_arrivals():
    clock = LinkClock(DT, speed=2.0)
    rng = random.Random(2)
    for k in range(1000):
        t = k * DT
        clock.on_state(t, 50.0 + t / 2.0 + 0.001 + 0.002 * rng.random())
    assert not clock.synchronised
    assert clock.w0 == pytest.approx(50.001, abs=1e-4)  # W0 + the shortest delay
    assert clock.downlink == pytest.approx(0.001, abs=3e-4)  # the jitter above it
    assert clock.uplink == clock.downlink  # taken as a symmetric link
    assert clock.plant_time(60.0) == pytest.approx(2.0 * (60.0 - clock.w0))


def test_the_speed_meter_sees_through_jitter():
    rng = random.Random(9)
    meter = SpeedMeter(span=0.5)
    speeds = []
    for k in range(1000):
        t = k * DT
        speeds.append(meter.add(t, 10.0 + t / 2.0 + 0.030 + 0.020 * rng.random()))
    assert speeds[100] is None  # 0.1 s of wall time: not yet
    assert speeds[-1] == pytest.approx(2.0, rel=0.01)  # 20 ms of jitter, 1 % at most


def test_link_health_tells_loss_reordering_and_duplicates():
    health = LinkHealth(DT)
    stamps = [k * 2000 for k in range(100) if k % 10 != 3]  # 10 lost
    stamps[40], stamps[41] = stamps[41], stamps[40]  # one late
    stamps += [stamps[10], stamps[20]]  # two seen again
    kinds = [health.on_state(us, k * DT) for k, us in enumerate(stamps)]
    assert kinds.count("reordered") == 1 and kinds.count("duplicate") == 2
    totals = health.totals()
    assert (totals["lost"], totals["reordered"], totals["duplicates"]) == (10, 1, 2)
    assert float(totals["loss"]) == pytest.approx(10 / 100)
    snap = health.snapshot()
    assert snap["states_per_s"] == pytest.approx(1 / DT, rel=0.02)


# --- prediction ----------------------------------------------------------------------------


def test_recent_samples_keep_the_newest_in_order_in_memory_allocated_at_once():
    recent = RecentSamples(5)
    assert len(recent) == 0 and recent.last().size == 0
    ring = recent._ring
    for value in range(1, 4):
        recent.append(value)
    assert recent.last().tolist() == [1, 2, 3] and recent.last(2).tolist() == [2, 3]
    for value in range(4, 13):
        recent.append(value)
    assert len(recent) == 5
    assert recent.last().tolist() == [8, 9, 10, 11, 12]
    assert recent.last(3).tolist() == [10, 11, 12] and recent.last(50).size == 5
    assert recent.last(2).tolist() == [11, 12]  # within the ring, not across its end
    assert recent._ring is ring  # the same memory all along


def test_command_history_gives_the_command_in_force():
    h = CommandHistory(capacity=4)
    assert h.at(1.0) == (0.0, 0.0, 0.0, 0.0)  # motors off before the first
    for k in range(9):
        h.add(k * DT, (float(k),) * 4)
    assert 4 <= len(h) < 8  # the last `capacity` at least
    assert h.at(5 * DT) == (5.0,) * 4
    assert h.at(6 * DT + 0.0009) == (6.0,) * 4
    assert h.at(8 * DT) == (8.0,) * 4
    h.add(7 * DT, (9.0,) * 4)  # a command for t again replaces what was sent for t and after
    assert h.at(10.0) == (9.0,) * 4


def test_the_prediction_is_the_plant_under_the_commands_sent(vehicle, tuned):
    """From a state at t, the model under the history of commands gives the plant's own
    state 40 ms later, to rounding: it is the same equations."""
    flight_plant = Quadrotor(vehicle, DT)
    ctrl = CascadedController(vehicle, tuned)
    path = Helix()
    history = CommandHistory()
    ctrl.reset(flight_plant.state(), path.sample(0.0))
    states = []
    for _ in range(1500):
        s = flight_plant.state()
        states.append(s)
        omega = ctrl.step(s, path.sample(s.t)).omega
        history.add(s.t, omega)
        flight_plant.step(omega)
    predictor = StatePredictor(vehicle, DT)
    start, end = states[1000], states[1020]
    predicted = predictor.predict(start, end.t, history)
    for a, b in ((predicted.position, end.position), (predicted.attitude, end.attitude)):
        assert a == pytest.approx(b, abs=1e-9)
    assert predictor.predict(start, start.t, history) is start


def test_the_flight_computer_predicts_to_the_time_asked(vehicle, tuned):
    fc = FlightComputer(vehicle, tuned, "hover", lockstep=False)
    plant = Quadrotor(vehicle, DT)
    plant.reset(x=[0.0] * 8 + [2.0] + [0.0] * 3, omega=[vehicle.hover_omega] * 4)
    for _ in range(50):
        fc.measure(plant.state(), plant.specific_force())
        plant.step(fc.command(plant.t).omega)
    newest = plant.state()
    fc.measure(newest, plant.specific_force())
    fc.command(newest.t + 10 * DT)
    assert fc.horizon() == pytest.approx(10 * DT)
    assert fc.seen.t == pytest.approx(newest.t + 10 * DT)


def test_resuming_after_the_plants_command_timeout_predicts_motors_off(vehicle, tuned):
    """After a gap longer than the plant's 0.2 s command timeout the plant had the motors
    off: the command history says so, so the first predictions do too."""
    fc = FlightComputer(vehicle, tuned, "hover", lockstep=False)
    state = helix_flight(vehicle, tuned, 0.01)[-1][0]
    fc.measure(state)
    fc.command(state.t)
    in_force = fc.history.at(state.t)
    later = state._replace(t=state.t + 0.5)
    fc.resume(later)
    assert fc.history.at(state.t + 0.1) == in_force
    assert fc.history.at(state.t + 0.3) == (0.0, 0.0, 0.0, 0.0)
    fc.close()


def test_an_estimator_reset_then_a_step_at_the_same_time_changes_nothing():
    est = StateEstimator(DT, 0.05)
    s = VehicleState(1.0, (1.0, 2.0, 3.0), (0.5, -0.5, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    est.reset(s)
    out = est.step(s._replace(position=(1.01, 2.0, 3.0)), (1.0, 1.0, 1.0))
    assert out.position == s.position and out.velocity == s.velocity


# --- the accelerometer check ----------------------------------------------------------------


def run_check(flight, vehicle, force_of):
    """The check, with its estimator, on a flight whose accelerometer reads force_of(f)."""
    est = StateEstimator(DT, 0.05)
    check = AccelerometerCheck(vehicle.gravity, 0.05)
    est.reset(flight[0][0])
    accel = (0.0, 0.0, 0.0)
    for k, (s, _, true_force) in enumerate(flight):
        f = force_of(true_force)
        est.step(s, accel)
        accel = accelerometer_acceleration(s.attitude, f, vehicle.gravity)
        thrust = 0.0 if k == 0 else vehicle.gravity  # the hover thrust, roughly
        reason = check.reads_zero(thrust if f == (0.0, 0.0, 0.0) else None)
        reason = reason or check.consistent(s.t, est.innovation)
        if reason is not None:
            return s.t, reason
    return None


def test_the_accelerometer_check(vehicle, tuned):
    flight = helix_flight(vehicle, tuned, 3.0, scenario_gust=(1.5, -1.0, 0.5))
    assert run_check(flight, vehicle, lambda f: f) is None  # a real one, in a gust
    t, reason = run_check(flight, vehicle, lambda f: (0.0, 0.0, 0.0))
    assert t == pytest.approx(3 * DT) and "reads 0" in reason  # absent: at once
    t, reason = run_check(flight, vehicle, lambda f: (f[0], f[1], 0.5 * f[2]))
    assert t < 0.25 and "implausible" in reason  # half the thrust reading: 0.2 s


def test_the_fallback_forgets_what_the_accelerometer_taught(vehicle, tuned):
    """Real time, a plant whose accelerometer reads 0: once the check says so, the
    disturbance estimate learnt from it is dropped and no longer learnt."""
    fc = FlightComputer(vehicle, tuned, "helix", lockstep=False, estimator=EstimatorSettings())
    plant = Quadrotor(vehicle, DT)
    seen = []
    for _ in range(300):
        fc.measure(plant.state(), (0.0, 0.0, 0.0))
        seen.append((fc.estimator_source, fc.disturbance))
        plant.step(fc.command(plant.t).omega)
    assert fc.estimator_source == "model"
    after = [d for source, d in seen if source == "model"]
    assert after and all(d == (0.0, 0.0, 0.0) for d in after)
    fc.close()


def test_the_estimator_falls_back_to_the_model(vehicle, tuned):
    """Over MAVLink's quantisation, a zero accelerometer: auto switches to the model and
    estimates as well as a real accelerometer does."""
    ltp, mav = LocalTangentPlane(), wire.new_mavlink(1, 1)
    errors = {}
    for name, zero in (("real", False), ("none", True)):
        fc = FlightComputer(vehicle, tuned, "helix", estimator=EstimatorSettings("auto"))
        plant = Quadrotor(vehicle, DT)
        err = []
        for _ in range(2500):
            true = plant.state()
            f = (0.0, 0.0, 0.0) if zero else plant.specific_force()
            values = wire.HIL_STATE.unpack(wire.encode_hil_state(mav, ltp, true, f))
            est = fc.measure(
                wire.state_from_hil_state(values, ltp), wire.specific_force_from(values)
            )
            if true.t > 2.0:
                err.append(np.subtract(est.position, true.position))
            plant.step(fc.command(true.t).omega)
        errors[name] = np.sqrt(np.mean(np.square(err)))
        assert fc.estimator_source == ("model" if zero else "auto")
        fc.close()
    assert errors["none"] < 1.5 * errors["real"] + 2e-4


# --- the impairment proxy ---------------------------------------------------------------------


class Echo:
    """A UDP echo on loopback in a thread, standing in for the plant."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            self.sock.sendto(data, address)

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def through_proxy(impairment: Impairment, count: int, spacing: float = 0.0005, seed: int = 7):
    """Send `count` numbered datagrams through a proxy to an echo; what came back, in order."""
    echo = Echo()
    proxy = LinkImpairer(("127.0.0.1", 0), ("127.0.0.1", echo.port), impairment, seed)
    runner = threading.Thread(target=proxy.run, args=(time.perf_counter() + 30.0,), daemon=True)
    runner.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(0.5)
    got: list[int] = []

    def receive() -> None:
        try:
            while True:
                got.append(int.from_bytes(client.recv(64), "big"))
        except (TimeoutError, OSError):
            pass

    receiver = threading.Thread(target=receive, daemon=True)
    receiver.start()
    try:
        start = time.perf_counter()  # paced on deadlines: a late wake-up is caught up,
        for k in range(count):  # so the datagrams stay `spacing` apart on average
            client.sendto(k.to_bytes(4, "big"), proxy.listen)
            wait = start + (k + 1) * spacing - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        receiver.join(5.0)
    finally:
        proxy.stop()
        runner.join(2.0)
        proxy.close()
        client.close()
        echo.close()
    return got, proxy


def test_the_proxy_loses_duplicates_and_reorders_as_told():
    got, proxy = through_proxy(Impairment(loss=0.1, duplicate=0.1, jitter=0.003), 1000)
    up, down = proxy.up.counters, proxy.down.counters
    assert up.received == 1000
    assert up.lost == pytest.approx(100, abs=40) and down.lost == pytest.approx(90, abs=40)
    assert up.duplicated == pytest.approx(90, abs=40)
    assert len(got) == down.sent
    assert len(set(got)) < len(got)  # duplicates came back
    assert sum(1 for a, b in itertools.pairwise(got) if b < a) > 50  # reordered


def test_the_proxy_is_reproducible_and_cuts_outages():
    a, _ = through_proxy(Impairment(loss=0.2), 300, seed=11)
    b, _ = through_proxy(Impairment(loss=0.2), 300, seed=11)
    assert sorted(a) == sorted(b)  # the same datagrams lost for the same seed
    c, _ = through_proxy(Impairment(loss=0.2), 300, seed=12)
    assert sorted(a) != sorted(c)
    d, pd = through_proxy(Impairment(outages=((0.05, 0.05),)), 300, spacing=0.001)
    cut = pd.up.counters.outage + pd.down.counters.outage
    assert 35 <= cut <= 65  # 50 ms of datagrams 1 ms apart, either way
    assert len(d) == 300 - cut


def test_the_proxy_delays():
    echo = Echo()
    proxy = LinkImpairer(("127.0.0.1", 0), ("127.0.0.1", echo.port), Impairment(latency=0.02))
    runner = threading.Thread(target=proxy.run, daemon=True)
    runner.start()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.settimeout(1.0)
            rtts = []
            for _ in range(10):
                start = time.perf_counter()
                client.sendto(b"x", proxy.listen)
                client.recv(16)
                rtts.append(time.perf_counter() - start)
    finally:
        proxy.stop()
        runner.join(2.0)
        proxy.close()
        echo.close()
    assert min(rtts) >= 0.04 and np.median(rtts) < 0.045  # 20 ms each way


def test_impairment_rejects_nonsense():
    with pytest.raises(ValueError, match="probability"):
        Impairment(loss=1.5)
    with pytest.raises(ValueError, match="latency"):
        Impairment(latency=-0.1)
    with pytest.raises(ValueError, match="outage"):
        Impairment(outages=((1.0, 0.0),))


def test_the_speed_meter_takes_timesync_answers_read_promptly():
    """A fleet controller reads its plant's TIMESYNC answers 0-40 ms late (busy with the
    other vehicles), and its states with a backlog growing 30 ms over the half second
    (the lower envelope of arrivals says 0.94: a vehicle was flown at that speed and
    lost). The answers with the shorter round trips give 1.00, and once one has come the
    arrivals are not used."""
    rng = random.Random(5)
    meter = SpeedMeter(span=0.5)
    speed = None
    for k in range(400):
        t = k * DT
        assert meter.add(t, 10.0 + t + 0.06 * t + 0.001 * rng.random()) is None
        if k % 25 == 5:  # 20 Hz
            sent = 10.0 + t
            late = 0.0002 if rng.random() < 0.6 else 0.040 * rng.random()
            speed = meter.add_sync(sent, t + 0.0001, sent + 0.0002 + late)
            if speed is not None:
                break
    assert speed == pytest.approx(1.0, rel=0.005)
    arrivals = SpeedMeter(span=0.5)
    for k in range(400):
        t = k * DT
        seen = arrivals.add(t, 10.0 + t + 0.06 * t)
    assert seen == pytest.approx(1 / 1.06, rel=0.001)  # what the arrivals alone say


def test_the_speed_meter_keeps_the_prompt_answers_only():
    """Half the TIMESYNC answers read promptly, half later and later (a backlog growing
    to 65 ms over the half second): the answers with round trips at most the median give
    the speed within 1 % for each of five seeds, where a fit through every answer is
    off by 5.7 % (seed 4)."""
    from quadctl.flight.link_clock import _theil_sen

    for seed in range(5):
        rng = random.Random(seed)
        meter, speed, points = SpeedMeter(span=0.5), None, []
        for k in range(5, 400, 25):  # 20 Hz
            t = k * DT
            sent = 10.0 + t
            late = 0.0002 * rng.random() if rng.random() < 0.5 else 0.005 + 0.12 * t
            received = sent + 0.0002 + late
            points.append((t + 0.0001, 0.5 * (sent + received)))
            speed = meter.add_sync(sent, t + 0.0001, received)
            if speed is not None:
                break
        assert speed == pytest.approx(1.0, rel=0.01), seed
    assert _theil_sen(points) < 0.95  # the last seed's, through every answer


def test_the_speed_meter_is_not_fooled_by_a_busy_controller():
    """A busy controller reads each state 0-10 ms late, and the last 120 ms of the half
    second in one burst when a stall ends: the least delayed arrival of each 50 ms of
    stamps still gives the plant's speed (a fit through every arrival says 0.92 here; a
    fleet vehicle was flown on such a wrong clock and lost)."""
    rng = random.Random(4)
    meter = SpeedMeter(span=0.5)
    speed = None
    for k in range(400):
        t = k * DT
        wall = 10.0 + t + 0.010 * rng.random()
        if 0.38 <= t < 0.50:
            wall = 10.50  # read only when the stall ended
        speed = meter.add(t, wall)
        if speed is not None:
            break
    assert speed == pytest.approx(1.0, rel=0.01)
