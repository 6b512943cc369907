"""SITL integration: the real `quadctl plant` / `controller` / `up` processes on loopback.

Every process is started by the `daemons` fixture and stopped (SIGKILL at worst) when the
test ends; ports are picked free by binding port 0; every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2
from sitl_harness import (
    CLI,
    Daemon,
    FakePlant,
    Listener,
    free_udp_port,
    start_controller,
    start_plant,
    wait_gone,
)

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from quadctl.metrics import flight_metrics
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle
from quadctl.record import TRUTH_FILE, load, with_truth
from quadctl.state import VehicleState

STOP_BOUND_S = 1.5  # SPEC: a clean stop within 1 s; the bound leaves room for a loaded CI
# Lockstep over MAVLink vs the offline run, scenario 1, 30 s, tuned gains. The controller
# sees positions in degE7 (one step: 7.5 mm east, 11.1 mm north) and mm, velocities in cm/s;
# its estimator (quadctl.flight.estimator) smooths them, and its record holds that estimate, on
# top of a true tracking error of ~0.3 mm. Measured on this machine: settle time 0.834 vs
# 0.832 s, peak error after 10 s [2.6, 2.9, 1.0] mm vs [0.4, 0.2, 0.3] mm, RMS within
# 0.5 mm, time at a motor limit 0.938 vs 0.936 s (6.8 s without the estimator).
SETTLE_TOL_S = 0.02
OVERSHOOT_TOL = 0.005  # fraction of the initial z error
PEAK_TOL_M = (0.004, 0.004, 0.0015)
RMS_TOL_M = (0.001, 0.001, 0.001)
SATURATION_TOL_S = 0.05
# The same flight judged by the plant's true states: peak error after 10 s [1.7, 1.5, 1.1]
# mm vs offline [0.4, 0.2, 0.3] mm, RMS within 0.4 mm.
TRUTH_PEAK_TOL_M = (0.002, 0.002, 0.0015)
TRUTH_RMS_TOL_M = (0.0005, 0.0005, 0.0008)


# --- flights ---------------------------------------------------------------------------------


def test_a_standalone_controller_reports_a_hover_as_a_flight_not_as_the_papers(daemons, tmp_path):
    """Issue 26: no settle time or overshoot of a flight that has no initial offset; the
    tracking error from the controller's own record, as text and as JSON."""
    reports = {}
    for form in ("text", "json"):
        port = free_udp_port()
        plant = start_plant(daemons, port, "--duration", "3")
        controller = start_controller(daemons, port, "--trajectory", "hover", "--duration", "3",
                                      "--out", str(tmp_path / form),
                                      *(["--json"] if form == "json" else []))  # fmt: skip
        status, reports[form] = controller.finish(timeout=60)
        assert status == 0, controller.lines
        assert plant.finish(timeout=10)[0] == 0
    text, report = reports["text"], json.loads(reports["json"])
    assert "tracking error" in text and "settle" not in text and "%" not in text, text
    assert report["report"] == "flight" and "overshoot_z" not in report
    assert report["tracking_error_m"]["peak_m"] < 0.05
    assert [seg["command"] for seg in report["segments"]] == ["hover"]


def test_lockstep_scenario_1_matches_offline(daemons, tmp_path):
    port = free_udp_port()
    gcs = Listener()
    try:
        truth_dir = tmp_path / "plant"
        plant = start_plant(daemons, port, "--duration", "30", "--out", str(truth_dir))
        tlog = tmp_path / "flight.tlog"
        controller = start_controller(
            daemons,
            port,
            "--trajectory",
            "helix",
            "--duration",
            "30",
            "--tlog",
            str(tlog),
            "--out",
            str(tmp_path),
            "--json",
            gcs=f"udpout:127.0.0.1:{gcs.port}",
        )
        status, out = controller.finish(timeout=120)
        assert status == 0, controller.lines
        assert plant.finish(timeout=10)[0] == 0
    finally:
        seen = gcs.close()
    metrics = json.loads(out)
    offline = fly_offline(load_vehicle(), load_gains(), RunSettings()).metrics
    wall = metrics["wall_time_s"]
    print(f"\nlockstep 30 s over MAVLink: {wall:.2f} s wall ({30 / wall:.1f}x real time)")
    for key in ("settle_time_s", "overshoot_z"):
        print(f"{key}: MAVLink {metrics[key]:.4f}, offline {offline[key]:.4f}")
    for key in ("peak_error_m", "rms_error_m"):
        diff = np.abs(np.array(metrics[key]) - np.array(offline[key]))
        print(f"{key} difference [x, y, z]: {np.round(diff * 1000, 2).tolist()} mm")
    assert abs(metrics["settle_time_s"] - offline["settle_time_s"]) <= SETTLE_TOL_S
    assert abs(metrics["overshoot_z"] - offline["overshoot_z"]) <= OVERSHOOT_TOL
    assert abs(metrics["motor_saturation_s"] - offline["motor_saturation_s"]) <= SATURATION_TOL_S
    for key, tol in (("peak_error_m", PEAK_TOL_M), ("rms_error_m", RMS_TOL_M)):
        diff = np.abs(np.array(metrics[key]) - np.array(offline[key]))
        assert (diff <= np.array(tol)).all(), (key, diff)

    # What the vehicle really did (the plant's truth, matched to the controller's steps):
    # closer still to the offline run, the estimate's own error taken out.
    truth = with_truth(load(tmp_path), load(truth_dir / TRUTH_FILE))
    assert len(truth["t"]) == 15000
    real = flight_metrics(truth, 0.002)
    assert abs(real["settle_time_s"] - offline["settle_time_s"]) <= SETTLE_TOL_S
    for key, tol in (("peak_error_m", TRUTH_PEAK_TOL_M), ("rms_error_m", TRUTH_RMS_TOL_M)):
        diff = np.abs(np.array(real[key]) - np.array(offline[key]))
        print(f"true {key} difference [x, y, z]: {np.round(diff * 1000, 2).tolist()} mm")
        assert (diff <= np.array(tol)).all(), (key, diff)

    ps, cs = plant.summary(), controller.summary()
    assert ps["steps"] == cs["steps"] == "15000"
    # a state the plant sent again before its answer came (a slow round trip, above the
    # adaptive resend timeout) reaches the controller twice and is answered twice
    assert int(cs["states"]) - int(cs["duplicates"]) == 15000
    assert int(cs["duplicates"]) == int(ps["resent"]) >= int(ps["unmatched"])
    assert cs["lost"] == cs["reordered"] == "0"
    assert ps["sim_s"] == "30.000"
    assert ps["garbage"] == ps["bad_crc"] == "0"
    assert cs["failsafes"] == cs["invalid"] == "0"
    assert len(load(tmp_path)["t"]) == 15000

    # The GCS listener saw the vehicle: heartbeat as a quadrotor, and its position.
    types = {m.get_type() for m in seen}
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"} <= types
    hb = next(m for m in seen if m.get_type() == "HEARTBEAT")
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    last = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"][-1]
    end = fly_offline(load_vehicle(), load_gains(), RunSettings()).recorder.arrays()
    at = int(np.argmin(np.abs(end["t"] - last.time_boot_ms * 1e-3)))  # the state it reports
    assert last.time_boot_ms >= 29_900  # telemetry to the end of the flight
    assert (last.y, last.x, -last.z) == pytest.approx(end["position"][at], abs=0.01)

    # The tlog parses with pymavlink: every state and every command of the flight.
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[str, int] = {}
    while (m := log.recv_msg()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    assert counts["HIL_STATE"] == counts["HIL_ACTUATOR_CONTROLS"] == 15000
    assert counts["GLOBAL_POSITION_INT"] >= 700
    assert "BAD_DATA" not in counts


def test_realtime_hover_in_wind_is_stable(daemons, tmp_path):
    port = free_udp_port()
    plant = start_plant(
        daemons, port, "--realtime", "--duration", "3", "--speed-factor", "1", "--scenario", "3"
    )
    tlog = tmp_path / "rt.tlog"
    controller = start_controller(
        daemons,
        port,
        "--realtime",
        "--duration",
        "3",
        "--out",
        str(tmp_path),
        "--tlog",
        str(tlog),
        "--json",
    )
    start = time.monotonic()
    status, out = controller.finish(timeout=30)
    wall = time.monotonic() - start
    assert status == 0, controller.lines
    assert plant.finish(timeout=10)[0] == 0
    assert wall > 2.9  # real time: 3 s of flight take 3 s (the pace: realtime_factor below;
    # how long start-up and stop add is the machine's, 6.06 s once on a loaded fresh clone)
    rec = load(tmp_path)
    err = np.linalg.norm(rec["position_d"] - rec["position"], axis=1)
    print(f"\nreal-time hover: max position error {err.max() * 1000:.1f} mm")
    print(plant.summary())
    assert err.max() < 0.1
    summary = plant.summary()
    assert summary["motors_off"] == "0"
    assert int(summary["steps"]) == 1500
    assert json.loads(out)["realtime_factor"] == pytest.approx(1.0, abs=0.05)
    # The controller's clock commands every period bar those it overslept (a wake-up more
    # than half a period late: the command that follows acts for both). How many that is
    # depends on the VM's scheduler: 1350-1440 of 1500 seen on this one, 900 when busy.
    commands = int(controller.summary()["steps"])
    assert 0.5 * 1500 <= commands <= 1500
    # what reached the plant: the commands, and the answers sent again for states the
    # plant sent again while the clock was not yet ready (more of them on a busy machine)
    assert int(summary["commands"]) <= commands + int(controller.summary()["duplicates"]) + 10

    # mavlogdump.py, pymavlink's own log reader (the module of the installed pymavlink, not
    # whatever `mavlogdump.py` is first on PATH), reads the tlog.
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--types",
            "HIL_ACTUATOR_CONTROLS",
            str(tlog),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("HIL_ACTUATOR_CONTROLS") == commands


def test_quaternion_state_message_flies(daemons, tmp_path):
    port = free_udp_port()
    plant = start_plant(daemons, port, "--state-message", "quaternion", "--duration", "2")
    controller = start_controller(
        daemons,
        port,
        "--trajectory",
        "helix",
        "--duration",
        "2",
        "--json",
    )
    status, out = controller.finish(timeout=60)
    assert status == 0, controller.lines
    assert plant.finish(timeout=10)[0] == 0
    assert "HIL_STATE_QUATERNION" in plant.lines[0]
    offline = fly_offline(load_vehicle(), load_gains(), RunSettings(duration=2.0)).metrics
    assert json.loads(out)["settle_time_s"] == pytest.approx(offline["settle_time_s"], abs=0.02)


# --- faults ----------------------------------------------------------------------------------


def test_garbage_and_bad_crc_are_counted_and_ignored(daemons):
    port = free_udp_port()
    plant = start_plant(daemons, port, "--duration", "40")
    controller = start_controller(
        daemons,
        port,
        "--trajectory",
        "hover",
        "--duration",
        "40",
    )
    m = plant.wait_line(r"plant: controller at 127\.0\.0\.1:(\d+)")
    controller_port = int(m.group(1))
    mav = wire.new_mavlink(7, 7)
    good_cmd = wire.encode_actuator_controls(mav, 1, (500.0,) * 4, 1100.0, True, True)
    state = VehicleState(0.5, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    good_state = wire.encode_hil_state(mav, LocalTangentPlane(), state, (0, 0, 0))
    faults = [b"\x00garbage\xff" * 3, os.urandom(7).replace(b"\xfd", b"x").replace(b"\xfe", b"y")]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for target, frame in ((port, good_cmd), (controller_port, good_state)):
            bad = bytearray(frame)
            bad[-2] ^= 0x5A  # wrong CRC
            for data in (*faults, frame[:25], bytes(bad), bytes(bad)):
                s.sendto(data, ("127.0.0.1", target))
    assert controller.finish(timeout=120)[0] == 0, controller.lines
    assert plant.finish(timeout=10)[0] == 0
    ps, cs = plant.summary(), controller.summary()
    print("\n" + "\n".join((plant.lines[-1], controller.lines[-1])))
    for s in (ps, cs):
        assert (s["garbage"], s["bad_crc"]) == ("3", "2")
    assert ps["steps"] == cs["steps"] == "20000"  # the flight went on to the end


def test_controller_failsafe_without_states(daemons):
    """A fake plant: states answered, 300 ms of silence (failsafe), then states again."""
    with FakePlant(daemons) as plant:
        for k in range(20):
            plant.send(plant.state(k))
            assert plant.answer()[0][0] == wire.sim_time_usec(k * 0.002)
        heartbeats = [hb for hb, _ in plant.receive(wire.HEARTBEAT, timeout=0.3)]
        # the failsafe is announced at once: a heartbeat, disarmed and CRITICAL
        assert any(
            hb.system_status == mavlink2.MAV_STATE_CRITICAL and not hb.base_mode & wire.ARMED
            for hb in heartbeats
        )
        plant.controller.wait_line(r"failsafe: no state for 100 ms", timeout=2.0)
        plant.send(plant.state(20))  # the states come back: so do the commands
        v, _ = plant.answer()
        assert v[0] == wire.sim_time_usec(0.04)
        assert v[18] & wire.ARMED
        plant.controller.wait_line("states are back")
        took = plant.controller.stop(signal.SIGTERM)
    assert took < STOP_BOUND_S
    summary = plant.controller.summary()
    assert summary["failsafes"] == "1"
    assert summary["states"] == "21"
    report = plant.controller.proc.stdout.read()  # the failsafe named, with its times
    row = next(line for line in report.splitlines() if line.startswith("failsafes"))
    named = re.search(r"1: at 0\.038 s for ([\d.]+) s$", row)
    assert named and float(named.group(1)) >= 0.3, row


def test_realtime_plant_turns_the_motors_off_when_commands_stop(daemons, tmp_path):
    """A fake controller commands hover for 0.5 s, then falls silent: after 0.2 s the plant
    replaces the stale command by motors off and the vehicle falls (SPEC §4, PX4 Gazebo;
    no ground under it here: it starts at z = 0)."""
    port = free_udp_port()
    no_ground = tmp_path / "no_ground.toml"
    no_ground.write_text("[ground]\nenabled = false\n")
    plant = start_plant(
        daemons, port, "--realtime", "--duration", "1.5", "--vehicle-file", str(no_ground)
    )
    mav = wire.new_mavlink(1, 1)
    ltp = LocalTangentPlane()
    omega_h = load_vehicle().hover_omega
    decoder = wire.Decoder(wire.new_mavlink(1, 1))
    vz = []  # (t, vertical velocity) of every state, NED down positive
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(3.0)
        s.sendto(wire.encode_heartbeat(mav, mavlink2.MAV_TYPE_QUADROTOR, 0, 0), ("127.0.0.1", port))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                data = s.recv(4096)
            except TimeoutError:
                break  # the plant has finished its 1.5 s
            for kind, v, _ in decoder.feed(data):
                if kind is not wire.HIL_STATE:
                    continue
                t = v[0] / 1e6
                vz.append((t, wire.state_from_hil_state(v, ltp).velocity[2]))
                if t < 0.5:
                    s.sendto(
                        wire.encode_actuator_controls(
                            mav, v[0], (omega_h,) * 4, 1100.0, True, False
                        ),
                        ("127.0.0.1", port),
                    )
    plant.finish(timeout=10)
    t, v = np.array(vz).T
    assert np.abs(v[(t > 0.1) & (t < 0.5)]).max() < 0.01  # hovering on the commands
    assert np.abs(v[(t > 0.55) & (t < 0.68)]).max() < 0.05  # the last command still holds
    falling = (t > 0.8) & (t < 1.4)
    slope = np.polyfit(t[falling], v[falling], 1)[0]
    assert slope == pytest.approx(-9.81, rel=0.02)  # motors off: free fall
    assert int(plant.summary()["motors_off"]) > 300


def test_impossible_and_reordered_states_do_not_disturb_the_controller(daemons):
    """A valid-CRC HIL_STATE_QUATERNION with a zero quaternion is invalid input, a state
    older than the newest (a reordered datagram) is late, one seen before is a duplicate: all
    are counted and ignored, the flight goes on."""
    with FakePlant(daemons) as plant:
        for k in (0, 1, 2, 3, 4, 6, 7, 8, 9):  # state 5 is delayed on the link
            plant.send(plant.state(k))
            assert plant.answer()[0][0] == wire.sim_time_usec(k * 0.002)
        zero_q = plant.mav.hil_state_quaternion_encode(
            wire.sim_time_usec(0.02),
            [0.0] * 4,
            0,
            0,
            0,
            473977420,
            85455940,
            489000,
            *(0,) * 7,
            -1000,
        )
        plant.send(zero_q.pack(plant.mav))
        plant.send(plant.state(5))  # 8 ms older than the newest
        plant.send(plant.state(3))  # again
        assert plant.answer(timeout=0.3) is None  # none is answered
        plant.send(plant.state(10))
        assert plant.answer()[0][0] == wire.sim_time_usec(0.02)
        plant.controller.stop(signal.SIGTERM)
    s = plant.controller.summary()
    assert (s["invalid"], s["reordered"], s["duplicates"], s["restarts"]) == ("1", "1", "1", "0")
    assert s["lost"] == "0"  # the late state filled its gap
    assert s["steps"] == "10"


def test_repeated_state_is_answered_again_without_a_new_step(daemons):
    with FakePlant(daemons) as plant:
        answers = []
        for _ in range(2):
            plant.send(plant.state(0))
            answers.append(plant.answer()[1])
        plant.controller.stop(signal.SIGINT)
    assert answers[0] == answers[1]  # the same command, byte for byte
    summary = plant.controller.summary()
    assert (summary["steps"], summary["duplicates"]) == ("1", "1")


def test_a_plant_restarted_during_a_failsafe_begins_a_new_flight(daemons):
    """States from t = 1 s, silence (failsafe), then a plant started again from t = 0: a new
    flight, answered, the failsafe over."""
    with FakePlant(daemons) as plant:
        for k in range(500, 510):
            plant.send(plant.state(k))
            assert plant.answer() is not None
        plant.controller.wait_line("failsafe: no state", timeout=2.0)
        plant.send(plant.state(0))  # one state from far back may be a late datagram:
        assert plant.answer(timeout=0.3) is None  # not answered
        plant.send(plant.state(1))  # a second one is a restarted plant
        v, _ = plant.answer()
        assert v[0] == wire.sim_time_usec(0.002) and v[18] & wire.ARMED
        plant.send(plant.state(2))
        assert plant.answer()[0][0] == wire.sim_time_usec(0.004)
        plant.controller.stop(signal.SIGTERM)
    summary = plant.controller.summary()
    assert (summary["restarts"], summary["failsafes"], summary["steps"]) == ("1", "1", "2")
    assert any("a new flight" in line for line in plant.controller.lines)


def test_one_datagram_from_far_back_is_late_not_a_restart(daemons):
    with FakePlant(daemons) as plant:
        for k in range(500, 510):
            plant.send(plant.state(k))
            assert plant.answer() is not None
        plant.send(plant.state(100))  # held up on the link for 0.8 s
        plant.send(plant.state(510))
        assert plant.answer()[0][0] == wire.sim_time_usec(1.02)
        plant.controller.stop(signal.SIGTERM)
    summary = plant.controller.summary()
    assert (summary["restarts"], summary["reordered"], summary["steps"]) == ("0", "1", "11")


def test_the_last_answer_is_given_again_after_the_flight_ends(daemons):
    """Lockstep: the controller has flown its duration, but the plant did not get the last
    command (lost) and asks again: it is answered, then the controller stops by itself."""
    with FakePlant(daemons, "--duration", "0.02") as plant:
        for k in range(10):
            plant.send(plant.state(k))
            last = plant.answer()
        time.sleep(0.03)
        plant.send(plant.state(9))  # again: our answer was lost
        again = plant.answer(timeout=1.0)
        assert again is not None and again[1] == last[1]
        plant.send(plant.state(10))  # past the duration: not flown
        assert plant.answer(timeout=0.2) is None
        status, _ = plant.controller.finish(timeout=5.0)
    assert status == 0
    summary = plant.controller.summary()
    assert summary["steps"] == "10" and summary["failsafes"] == "0"


def test_plant_without_controller_waits_and_says_so(daemons):
    port = free_udp_port()
    plant = start_plant(daemons, port)
    time.sleep(2.3)
    waiting = [line for line in plant.lines if "waiting for a controller" in line]
    assert 2 <= len(waiting) <= 3, plant.lines
    took = plant.stop(signal.SIGINT)
    assert took < STOP_BOUND_S
    assert plant.summary()["steps"] == "0"


def test_port_already_in_use_is_one_error_line(daemons):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 0))
        port = holder.getsockname()[1]
        plant = daemons("plant", "--listen", f"udpin:127.0.0.1:{port}")
        status, _ = plant.finish(timeout=30)
    assert status == 2
    assert plant.lines == [
        f"quadctl: error: udpin:127.0.0.1:{port}: UDP port {port} is already in use"
    ]


def test_second_plant_on_the_same_port_is_refused(daemons):
    port = free_udp_port()
    start_plant(daemons, port)
    second = daemons("plant", "--instance", "0", "--listen", f"udpin:127.0.0.1:{port}")
    assert second.finish(timeout=30)[0] == 2
    assert len(second.lines) == 1 and "already in use" in second.lines[0]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_stop_both_daemons_mid_flight(daemons, sig):
    port = free_udp_port()
    plant = start_plant(daemons, port, "--realtime")
    controller = start_controller(daemons, port, "--realtime")
    plant.wait_line("plant: controller at")
    time.sleep(0.5)
    took_controller = controller.stop(sig)
    took_plant = plant.stop(sig)
    print(f"\n{sig.name}: controller stopped in {took_controller:.3f} s, plant {took_plant:.3f} s")
    assert took_controller < STOP_BOUND_S
    assert took_plant < STOP_BOUND_S
    assert controller.proc.returncode == 0 and plant.proc.returncode == 0
    assert int(controller.summary()["steps"]) > 100
    assert int(plant.summary()["steps"]) > 100


# --- up --------------------------------------------------------------------------------------


def _hold_default_port():
    """Bind 4560 if it is free, so `up` has to pick another port."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with contextlib.suppress(OSError):  # taken already: all the better
        s.bind(("127.0.0.1", 4560))
    return s


def test_up_flies_and_writes_everything(tmp_path):
    out = tmp_path / "run"
    with _hold_default_port():
        res = subprocess.run(
            [*CLI, "up", "--duration", "12", "--out", str(out), "--json", "--gcs", "none"],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert res.returncode == 0, res.stderr
    metrics = json.loads(res.stdout)
    assert metrics["settle_time_s"] < 1.0
    assert max(metrics["peak_error_m"]) < 0.05
    for name in ("record.npy", "controller_record.npy", "plant.npy", "flight.tlog", "path3d.png"):
        assert (out / name).is_file()
    record, truth = load(out), load(out / TRUTH_FILE)  # the run's record holds the truth
    np.testing.assert_array_equal(record["position"], truth["position"][: len(record["t"])])
    assert "plant: summary" in res.stderr and "controller: summary" in res.stderr


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:  # field 4: the parent's pid
                found.append(int(entry.name))
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the children")
def test_up_stops_everything_on_ctrl_c(tmp_path):
    out = tmp_path / "interrupted"
    up = Daemon("up", "--duration", "100000", "--out", str(out), "--gcs", "none")
    try:
        up.wait_line(r"controller: t = ", timeout=20)  # flying
        children = _children(up.proc.pid)
        roles = [Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[3:4] for pid in children]
        # the plant and the controller; the rest are the plotting workers and their tracker
        assert roles.count([b"plant"]) == 1 and roles.count([b"controller"]) == 1, roles
        took = up.stop(signal.SIGINT)
        status, stdout = up.finish()
    finally:
        up.kill()
    assert took < 15.0  # stopped, the metrics computed and the plots drawn (≈ 5 s here)
    assert status == 130
    assert "interrupted" in stdout  # the metrics of the flight so far
    assert not wait_gone(set(children), 5.0)  # the workers end as up does, not before
    assert (out / "record.npy").is_file()


def test_a_lockstep_plant_paused_past_the_failsafe_flies_on_bit_for_bit(daemons, tmp_path):
    """Lockstep: the plant process stopped for 0.3 s of wall time (SIGSTOP, as a loaded
    machine may) sets off the controller's failsafe, but no simulated time was lost: the
    flight goes on exactly as the undisturbed one."""
    truths = []
    for paused in (False, True):
        out = tmp_path / ("paused" if paused else "steady")
        port = free_udp_port()
        plant = start_plant(daemons, port, "--duration", "20", "--scenario", "2", "--out", str(out))
        controller = start_controller(daemons, port, "--duration", "20", "--scenario", "2",
                                      "--trajectory", "helix", "--no-zenoh")  # fmt: skip
        if paused:
            plant.wait_line(r"plant: controller at", timeout=30)  # flying: pause it at once
            plant.proc.send_signal(signal.SIGSTOP)
            time.sleep(0.3)
            plant.proc.send_signal(signal.SIGCONT)
        assert controller.finish(timeout=60)[0] == 0 and plant.finish(timeout=10)[0] == 0
        if paused:
            assert controller.summary()["failsafes"] == "1", controller.lines[-5:]
        truths.append(load(out / TRUTH_FILE))
    steady, paused = truths
    assert len(steady["t"]) == len(paused["t"]) == 10_000
    for key in ("position", "attitude", "velocity", "rates"):
        assert np.array_equal(steady[key], paused[key]), key
