"""Flying through bad links (issue 7): real-time plant and controller through `quadctl
impair`, judged by the plant's true states on the helix.

    python bench/bench_links.py                  # every row, 30 s flights
    python bench/bench_links.py --seconds 15 --rows clean,loss5

Each row starts a real-time `quadctl plant --out`, a `quadctl impair` proxy in front of it
with the row's impairment (seed 1), and a real-time `quadctl controller` flying the helix
through the proxy. The tracking error is the reference minus the plant's true position at
the controller's steps (`quadctl.record.with_truth`), RMS per axis over t >= 5 s after the
start, and its peak norm. The last row is lockstep through a clean proxy and through 5 %
loss: wall time of each and whether the two true trajectories are bit-identical.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from quadctl.record import TRUTH_FILE, load, with_truth

CLI = [sys.executable, "-m", "quadctl"]
JUDGED_FROM_S = 5.0

ROWS = {
    "clean": ("clean", []),
    "loss5": ("5 % loss", ["--loss", "5%"]),
    "reorder": ("0–3 ms random delay (reordering)", ["--jitter-ms", "3"]),
    "mixed": (
        "5 % loss, 2 % duplicates, 0–3 ms delay",
        ["--loss", "5%", "--duplicate", "2%", "--jitter-ms", "3"],
    ),
    "heavy": (
        "20 % loss, 5 % duplicates, 0–10 ms delay",
        ["--loss", "20%", "--duplicate", "5%", "--jitter-ms", "10"],
    ),
    "loss50": ("50 % loss, 0–20 ms delay", ["--loss", "50%", "--jitter-ms", "20"]),
    "slow": (
        "30 ms latency each way, 0–10 ms jitter, 10 % loss",
        ["--latency-ms", "30", "--jitter-ms", "10", "--loss", "10%"],
    ),
    "noaccel": ("zero accelerometer fields (lockstep, clean)", None),
}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _summary(lines: str, who: str) -> dict[str, str]:
    line = next(x for x in reversed(lines.splitlines()) if x.startswith(f"{who}: summary"))
    return dict(kv.split("=", 1) for kv in line.split(" summary ", 1)[1].split())


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[1]


def fly(out: Path, seconds: float, impair: list[str] | None, realtime: bool, plant_args=()) -> dict:
    """One flight; the plant's and the controller's summaries and the tracking error."""
    plant_port = free_udp_port()
    mode = ["--realtime"] if realtime else []
    duration = ["--duration", repr(seconds)]
    plant = subprocess.Popen(
        [
            *CLI,
            "plant",
            "--listen",
            f"udpin:127.0.0.1:{plant_port}",
            "--out",
            str(out),
            *mode,
            *duration,
            *plant_args,
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    procs = [plant]
    try:
        assert "listening" in plant.stderr.readline()
        target = plant_port
        if impair is not None:
            target = free_udp_port()
            proxy = subprocess.Popen(
                [
                    *CLI,
                    "impair",
                    "--listen",
                    f"127.0.0.1:{target}",
                    "--to",
                    f"127.0.0.1:{plant_port}",
                    "--seed",
                    "1",
                    *impair,
                ],
                stderr=subprocess.PIPE,
                text=True,
            )
            procs.append(proxy)
            assert "impair:" in proxy.stderr.readline()
        controller = subprocess.Popen(
            [
                *CLI,
                "controller",
                "--plant",
                f"udpout:127.0.0.1:{target}",
                "--gcs",
                "none",
                "--no-zenoh",
                "--trajectory",
                "helix",
                "--out",
                str(out),
                "--json",
                *mode,
                *duration,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(controller)
        start = time.perf_counter()
        plant_err = plant.communicate(timeout=seconds * 20 + 60)[1]
        wall = time.perf_counter() - start
        time.sleep(0.3)
        controller_err = _stop(controller)
        proxy_err = _stop(procs[1]) if impair is not None else ""
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    rec = with_truth(load(out), load(out / TRUTH_FILE))
    t = rec["t"] - rec["t"][0]
    err = rec["position_d"] - rec["position"]
    judged = err[t >= JUDGED_FROM_S]
    return {
        "plant": _summary(plant_err, "plant"),
        "controller": _summary(controller_err, "controller"),
        "proxy": _summary(proxy_err, "impair") if proxy_err else {},
        "rms": np.sqrt(np.mean(judged**2, axis=0)),
        "peak": float(np.linalg.norm(judged, axis=1).max()),
        "wall": wall,
        "truth": load(out / TRUTH_FILE),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="each flight (default 30)")
    ap.add_argument("--rows", default=",".join(ROWS), help=f"subset of {','.join(ROWS)}")
    ap.add_argument(
        "--lockstep-seconds", type=float, default=30.0, help="the lockstep pair (default 30)"
    )
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep pair")
    args = ap.parse_args()
    print(f"| link | RMS after {JUDGED_FROM_S:g} s [x, y, z] mm | peak mm | notes |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for i, name in enumerate(args.rows.split(",")):
            label, impair = ROWS[name]
            out = Path(tmp) / f"row{i}"
            if impair is None:
                r = fly(out, args.seconds, None, False, ("--no-accelerometer",))
            else:
                r = fly(out, args.seconds, impair, True)
            rms = ", ".join(f"{v * 1000:.2f}" for v in r["rms"])
            c, p = r["controller"], r["plant"]
            notes = " ".join(
                f"{k}={c[k]}"
                for k in ("states", "skipped", "stale", "repeats", "failsafes", "link_age_p99_ms")
                if k in c
            )
            notes += " " + " ".join(
                f"plant_{k}={p[k]}" for k in ("motors_off", "old_commands", "missed") if k in p
            )
            print(f"| {label} | {rms} | {r['peak'] * 1000:.1f} | {notes} |", flush=True)
        if not args.no_lockstep:
            s = args.lockstep_seconds
            clean = fly(Path(tmp) / "lock_clean", s, [], False)
            lossy = fly(Path(tmp) / "lock_loss", s, ["--loss", "5%"], False)
            same = all(np.array_equal(clean["truth"][k], lossy["truth"][k]) for k in clean["truth"])
            wall_clean = float(clean["plant"]["wall_s"])
            wall_lossy = float(lossy["plant"]["wall_s"])
            print(
                f"\nlockstep {s:g} s through the proxy (the plant's wall time from the first "
                f"command to the last step): clean {wall_clean:.2f} s, 5 % loss "
                f"{wall_lossy:.2f} s ({wall_lossy / wall_clean:.2f}x; resent "
                f"{clean['plant']['resent']} / {lossy['plant']['resent']} states, resend "
                f"timeout {clean['plant']['resend_ms']} / {lossy['plant']['resend_ms']} ms); "
                f"true trajectories {'bit-identical' if same else 'DIFFERENT'}"
            )


if __name__ == "__main__":
    main()
