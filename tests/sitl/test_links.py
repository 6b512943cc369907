"""Real links (issue 7): the real daemons flying through `quadctl impair`, a seeded proxy
that loses, duplicates, delays and reorders datagrams, judged by the plant's true states.

Each real-time flight is the helix for `SECONDS`, RMS error per axis over t >= 5 s. On
this machine (15 s flights, bench/bench_links.py) the worst axis came out at 0.6 mm clean
and through 5 % loss, reordering and 20 % loss with duplicates, 1.3 mm through 50 % loss
and 1.4 mm through a 30 ms link; before this design the same links gave 10 mm, 13 mm,
0.36 m, 10 m and 339 m (the vehicle lost). The tolerances leave room for a loaded CI
machine and stay far below the old figures.
"""

from __future__ import annotations

import signal
import socket
import time
from types import SimpleNamespace

import numpy as np
import pytest
from sitl_harness import (
    Client,
    Listener,
    free_tcp_port,
    free_udp_port,
    start_controller,
    start_plant,
)

from plant.daemon import RESEND_S
from quadctl.metrics import flight_metrics
from quadctl.params import load_vehicle
from quadctl.record import TRUTH_FILE, load, with_truth

SECONDS = "10"
JUDGED_FROM_S = 5.0


def start_impair(daemons, to_port: int, *args: str):
    port = free_udp_port()
    proxy = daemons(
        "impair", "--listen", f"127.0.0.1:{port}", "--to", f"127.0.0.1:{to_port}", *args
    )
    proxy.wait_line("impair: 127")
    return proxy, port


def fly_through(
    daemons,
    tmp_path,
    impairment: list[str],
    realtime: bool = True,
    plant_args=(),
    gcs="none",
    zenoh: str | None = None,
    during=None,
    before_plant=None,
):
    """Plant, proxy and controller on loopback: the record merged with the plant's truth
    (`rec`), the three summaries (`plant`, `proxy`, `summary`) and the controller.
    `during(controller)` is called once the controller flies; with `before_plant()` the
    proxy and the controller start first, then that is called, then the plant."""
    mode = ("--realtime",) if realtime else ()
    plant_port = free_udp_port()

    def plant_up():
        return start_plant(
            daemons, plant_port, *mode, "--duration", SECONDS, "--out", str(tmp_path), *plant_args
        )

    plant = None if before_plant is not None else plant_up()
    proxy, port = start_impair(daemons, plant_port, "--seed", "1", *impairment)
    controller = start_controller(
        daemons,
        port,
        *mode,
        *(("--no-zenoh",) if zenoh is None else ("--zenoh-endpoint", zenoh)),
        "--trajectory",
        "helix",
        "--duration",
        SECONDS,
        "--out",
        str(tmp_path),
        gcs=gcs,
    )
    if before_plant is not None:
        before_plant()
        plant = plant_up()
    if during is not None:
        during(controller)
    assert plant.finish(timeout=120)[0] == 0, plant.lines
    status, _ = controller.finish(timeout=30)
    assert status == 0, controller.lines
    proxy.stop(signal.SIGINT)
    rec = with_truth(load(tmp_path), load(tmp_path / TRUTH_FILE))
    return SimpleNamespace(
        rec=rec,
        plant=plant.summary(),
        proxy=proxy.summary(),
        summary=controller.summary(),
        controller=controller,
    )


def connect(endpoint: str, timeout: float = 10.0) -> Client:
    """A zenoh client of a controller that is starting up: retried until it listens."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return Client(endpoint)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def rms_after(rec, t0: float = JUDGED_FROM_S) -> np.ndarray:
    err = rec["position_d"] - rec["position"]
    judged = err[rec["t"] >= t0]
    return np.sqrt(np.mean(judged**2, axis=0))


def report(name, f) -> np.ndarray:
    """Print what the flight `f` saw; the RMS error per axis after 5 s."""
    rms = rms_after(f.rec)
    cs, ps = f.summary, f.plant
    print(f"\n{name}: RMS after 5 s {np.round(rms * 1e3, 3).tolist()} mm")
    print(" ".join(f"{k}={cs[k]}" for k in cs if k.startswith(("lo", "re", "du", "ag", "ho"))))
    print(" ".join(f"plant_{k}={v}" for k, v in ps.items() if k in ("old_commands", "resent")))
    return rms


def test_five_percent_loss(daemons, tmp_path):
    gcs = Listener()
    try:
        f = fly_through(daemons, tmp_path, ["--loss", "5%"], gcs=f"udpout:127.0.0.1:{gcs.port}")
    finally:
        seen = gcs.close()
    rec, ps, xs, cs = f.rec, f.plant, f.proxy, f.summary
    rms = report("5 % loss", f)
    assert rms.max() < 0.0015  # today's design: 0.6 mm; fixed-period bookkeeping: 10 mm
    m = flight_metrics(rec, 0.002)  # settling onto the path as on a clean link (0.834 s):
    # within 30 periods, as the lost states fall in real time (0.868 s once, a fresh clone)
    assert m["settle_time_s"] == pytest.approx(0.834, abs=0.06)
    assert m["overshoot_z"] < 0.02
    assert float(cs["loss"]) == pytest.approx(0.05, abs=0.02)  # the link health says so
    assert int(xs["down_lost"]) > 100
    assert cs["failsafes"] == "0" and ps["motors_off"] == "0"
    # A ground station sees the link's quality: SYS_STATUS.drop_rate_comm (c%) and the
    # NAMED_VALUE_FLOATs link_loss and link_age, once a second.
    status = [m for m in seen if m.get_type() == "SYS_STATUS"]
    assert len(status) >= 8
    assert np.median([m.drop_rate_comm for m in status[2:]]) == pytest.approx(500, abs=250)
    named = {m.name for m in seen if m.get_type() == "NAMED_VALUE_FLOAT"}
    assert {"link_loss", "link_age"} <= named


def test_reordering_by_random_delay(daemons, tmp_path):
    f = fly_through(daemons, tmp_path, ["--jitter-ms", "3"])
    ps, cs = f.plant, f.summary
    rms = report("0-3 ms delay", f)
    assert rms.max() < 0.0015  # 0.6 mm; a state used as if it were current: 13 mm
    assert int(cs["reordered"]) > 100  # late states, counted and ignored
    assert int(ps["old_commands"]) > 100  # late commands, counted and ignored by the plant
    assert float(cs["age_p50_ms"]) == pytest.approx(1.5, abs=0.8)


def test_twenty_percent_loss_with_duplicates_and_delay(daemons, tmp_path):
    impairment = ["--loss", "20%", "--duplicate", "5%", "--jitter-ms", "10"]
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    clients: list[Client] = []

    def subscribe():  # before the flight: the link_degraded event comes in its first second
        clients.append(connect(endpoint))
        time.sleep(0.5)  # the subscriptions declared on the controller's side

    try:
        f = fly_through(daemons, tmp_path, impairment, zenoh=endpoint, before_plant=subscribe)
    finally:
        for c in clients:
            c.close()
    xs, cs = f.proxy, f.summary
    # zenoh subscribers see the link's health in the state and a link_degraded event
    (client,) = clients
    link = client.states[-1]["link"]
    assert link["loss"] == pytest.approx(0.2, abs=0.08) and link["states_per_s"] > 300
    assert {"age_p50_ms", "age_p99_ms", "horizon_ms", "uplink_ms"} <= set(link)
    degraded = [s for s in client.status if s["event"] == "link_degraded"]
    assert degraded and degraded[0]["loss"] >= 0.1
    assert any("controller: link degraded" in line for line in f.controller.lines)
    rms = report("20 % loss, 5 % duplicates, 0-10 ms", f)
    assert rms.max() < 0.002  # 0.6 mm; before: 0.36 m
    assert int(cs["duplicates"]) > 50 and int(xs["down_duplicated"]) > 50
    assert float(cs["loss"]) == pytest.approx(0.2, abs=0.04)
    assert cs["failsafes"] == "0"


def test_a_slow_link_stays_on_the_path(daemons, tmp_path):
    """30 ms each way, 0-10 ms jitter, 10 % loss: a slow radio. Every state is ≈ 35 ms old
    when it arrives and a command acts ≈ 35 ms after it leaves; the controller predicts
    across both (before this design the vehicle was lost, hundreds of metres off)."""
    impairment = ["--latency-ms", "30", "--jitter-ms", "10", "--loss", "10%"]
    f = fly_through(daemons, tmp_path, impairment)
    cs = f.summary
    rms = report("30 ms + 0-10 ms, 10 % loss", f)
    assert rms.max() < 0.005  # 1.4 mm here; aim 20 mm
    assert float(cs["age_p50_ms"]) == pytest.approx(35.0, abs=4.0)  # the clock sees the delay
    assert float(cs["uplink_ms"]) == pytest.approx(35.0, abs=6.0)
    assert float(cs["horizon_p50_ms"]) == pytest.approx(72.0, abs=12.0)
    assert cs["clock"] == "timesync" and cs["failsafes"] == "0"


def test_an_outage_longer_than_the_failsafe(daemons, tmp_path):
    """150 ms of nothing either way, 5 s in: failsafe at 100 ms, then the flight resumes
    on the same reference (no jump) and is back on the path within a second."""
    f = fly_through(daemons, tmp_path, ["--outage", "5:0.15"])
    rec = f.rec
    assert f.summary["failsafes"] == "1" and int(f.proxy["down_outage"]) >= 60
    back = f.controller.wait_line(r"states are back at t = ([\d.]+) s after ([\d.]+) s")
    resumed = float(back.group(1))
    assert 0.12 <= float(back.group(2)) <= 0.2
    t, pd = rec["t"], rec["position_d"]
    # No jump: the reference moves no faster across the gap than the path itself.
    speed = np.linalg.norm(np.diff(pd, axis=0), axis=1) / np.diff(t)
    gap = int(np.argmax(np.diff(t)))
    assert 0.03 < t[gap + 1] - t[gap] < 0.1  # no commands from the failsafe to the return
    assert speed[gap] <= 1.01 * speed[max(0, gap - 50) : gap + 50].max()
    err = np.linalg.norm(rec["position_d"] - rec["position"], axis=1)
    before = err[(t > resumed - 1.0) & (t < resumed - 0.2)].max()
    after = err[(t > resumed + 1.0)].max()
    print(f"\noutage: peak error before {before * 1e3:.2f} mm, during recovery "
          f"{err[(t >= resumed) & (t <= resumed + 1)].max() * 1e3:.2f} mm, after 1 s "
          f"{after * 1e3:.2f} mm")  # fmt: skip
    assert err[(t >= resumed) & (t <= resumed + 1)].max() < 0.02
    assert after < max(2.0 * before, 0.003)  # back on the path within 1 s


def test_a_controller_stalled_for_150_ms_catches_up(daemons, tmp_path):
    """The controller's process stopped for 150 ms (a busy machine), 4 s in, while the
    plant streams on through 5 % loss: the backlog is read at once, and the flight is back
    on the path within 2 s. Before, every queued state got a command predicted ever
    further ahead, each costlier than the period: never caught up (0.1-0.2 m for good)."""

    def stall(controller):
        controller.wait_line("controller: plant ", timeout=20)
        time.sleep(4.0)
        controller.proc.send_signal(signal.SIGSTOP)
        time.sleep(0.15)
        controller.proc.send_signal(signal.SIGCONT)

    f = fly_through(daemons, tmp_path, ["--loss", "5%"], during=stall)
    rec = f.rec
    late = rec["t"] >= float(SECONDS) - 2.0
    err = rec["position_d"][late] - rec["position"][late]
    rms = np.sqrt(np.mean(err**2, axis=0))
    print(f"\nstalled 150 ms: RMS over the last 2 s {np.round(rms * 1e3, 3).tolist()} mm")
    assert rms.max() < 0.0015
    assert float(f.summary["uplink_ms"]) < 5.0  # the clock not fooled by the backlog


def test_a_plant_without_an_accelerometer(daemons, tmp_path):
    """Lockstep, clean, xacc/yacc/zacc all 0: the controller notices at once, says so once,
    and estimates with the model and the thrust it commands (before: 0.12 m RMS)."""
    f = fly_through(daemons, tmp_path, [], realtime=False, plant_args=("--no-accelerometer",))
    lines = f.controller.lines
    notices = [line for line in lines if "controller: estimator:" in line]
    assert len(notices) == 1, lines
    at = float(f.controller.wait_line(r"estimator: at t = ([\d.]+) s the accelero").group(1))
    assert at < 0.02  # three states after the first command
    assert f.summary["estimator"] == "model"
    rms = report("no accelerometer", f)
    assert rms.max() < 0.0015  # 0.6 mm, as with one


def test_lockstep_through_loss_is_bit_identical(daemons, tmp_path):
    """Lockstep through 5 % loss: the same flight to the bit; every loss costs the resend
    timeout that follows the round trip, not a fixed 50 ms."""
    runs = []
    for name, impairment in (("clean", []), ("lossy", ["--loss", "5%"])):
        out = tmp_path / name
        summary = fly_through(daemons, out, impairment, realtime=False).plant
        runs.append((load(out / TRUTH_FILE), summary))
    (clean, ps_clean), (lossy, ps_lossy) = runs
    for key in clean:
        assert np.array_equal(clean[key], lossy[key]), key
    assert int(ps_lossy["resent"]) > 200
    # the adaptive timeout (4 × the p90 round trip: ≈ 2–11 ms here, by the machine's
    # load), not the fixed RESEND_S
    assert float(ps_lossy["resend_ms"]) < RESEND_S * 1e3 / 2
    walls = float(ps_clean["wall_s"]), float(ps_lossy["wall_s"])
    print(f"\nlockstep {SECONDS} s: clean {walls[0]:.2f} s, 5 % loss {walls[1]:.2f} s wall")


def test_the_realtime_plant_ignores_older_commands_and_answers_timesync(daemons):
    """A fake controller: a command stamped 20 ms, then one stamped 10 ms (overtaken on the
    link) is ignored; a TIMESYNC request is answered with the plant's clock, echoed."""
    from bridge import mavlink as wire

    port = free_udp_port()
    plant = start_plant(daemons, port, "--realtime", "--duration", "1")
    mav = wire.new_mavlink(1, 1)
    decoder = wire.Decoder(wire.new_mavlink(1, 1))
    hover = load_vehicle().hover_omega
    answers = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(2.0)
        to = ("127.0.0.1", port)
        s.sendto(wire.encode_actuator_controls(mav, 20_000, (hover,) * 4, 1100.0, True, False), to)
        s.sendto(wire.encode_actuator_controls(mav, 10_000, (0.0,) * 4, 1100.0, True, False), to)
        time.sleep(0.2)
        request = time.perf_counter_ns()
        s.sendto(wire.encode_timesync(mav, 0, request), to)
        deadline = time.monotonic() + 2.0
        while not answers and time.monotonic() < deadline:
            for kind, m, _ in decoder.feed(s.recv(4096)):
                if kind is wire.TIMESYNC:
                    answers.append(m)
    plant.finish(timeout=10)
    summary = plant.summary()
    assert summary["old_commands"] == "1"
    assert int(summary["timesyncs"]) == 1
    assert answers[0].ts1 == request
    assert answers[0].tc1 * 1e-9 == pytest.approx(0.2, abs=0.05)  # ≈ 0.2 s of flight


def test_a_controller_told_the_wrong_speed_factor_says_so_and_adopts_the_plants(daemons):
    port = free_udp_port()
    plant = start_plant(daemons, port, "--realtime", "--speed-factor", "2", "--duration", "2")
    controller = start_controller(
        daemons, port, "--realtime", "--no-zenoh", "--duration", "2", "--trajectory", "hover"
    )
    assert plant.finish(timeout=30)[0] == 0
    assert controller.finish(timeout=10)[0] == 0
    line = controller.wait_line(r"the plant runs at ([\d.]+) simulated seconds per second")
    assert float(line.group(1)) == pytest.approx(2.0, rel=0.02)
