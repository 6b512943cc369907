"""MAVLink 2 signing (issue 9): its cost per frame, and a lockstep flight with and without.

    python bench/bench_signing.py [--seconds 30] [--runs 5]

1. Per frame, in process: signing an unsigned HIL_STATE (67 bytes) and verifying the
   signed frame (one SHA-256 each), mean over 50,000 frames.
2. Lockstep SITL, two processes, 500 Hz: the mean step (the plant's wall time / steps)
   without and with `--signing-key` on both sides, alternating, `--runs` of each; medians.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from bridge.signing import Signer, Verifier
from quadctl.state import VehicleState

CLI = [sys.executable, "-m", "quadctl"]
FRAMES = 50_000


def per_frame_us() -> tuple[float, float]:
    key = os.urandom(32)
    signer, verifier = Signer(key), Verifier(key)
    s = VehicleState(1.0, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, 0.02, 0.3), (0.1, 0.1, 0.1))
    frame = wire.encode_hil_state(wire.new_mavlink(1, 25), LocalTangentPlane(), s, (0, 0, 9.8))
    start = time.perf_counter()
    signed = [signer.sign(frame) for _ in range(FRAMES)]
    sign = (time.perf_counter() - start) / FRAMES
    start = time.perf_counter()
    ok = sum(1 for f in signed if verifier.filter(f))
    verify = (time.perf_counter() - start) / FRAMES
    assert ok == FRAMES
    return sign * 1e6, verify * 1e6


def lockstep_step_us(seconds: float, key: str | None) -> float:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    signing = ["--signing-key", key] if key else []
    duration = ["--duration", repr(seconds)]
    plant = subprocess.Popen(
        [*CLI, "plant", "--listen", f"udpin:127.0.0.1:{port}", *duration, *signing],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "listening" in plant.stderr.readline()
        subprocess.run(
            [*CLI, "controller", "--plant", f"udpout:127.0.0.1:{port}", "--gcs", "none",
             "--no-zenoh", "--trajectory", "helix", *duration, *signing],
            capture_output=True, check=True, timeout=seconds * 10 + 60,
        )  # fmt: skip
        err = plant.communicate(timeout=30)[1]
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.wait()
    line = next(x for x in err.splitlines() if x.startswith("plant: summary"))
    fields = dict(kv.split("=", 1) for kv in line.split(" summary ", 1)[1].split())
    if key:
        assert fields["unsigned"] == fields["bad_signature"] == fields["replayed"] == "0"
    return float(fields["wall_s"]) / int(fields["steps"]) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="each flight (default 30)")
    ap.add_argument("--runs", type=int, default=5, help="flights of each kind (default 5)")
    args = ap.parse_args()
    sign, verify = per_frame_us()
    print(f"1. per frame: sign {sign:.2f} µs, verify {verify:.2f} µs (aim ≤ 5 µs)")
    with tempfile.TemporaryDirectory() as tmp:
        key = Path(tmp) / "key"
        key.write_text("bench-passphrase\n")
        os.chmod(key, 0o600)
        plain, signed = [], []
        for _ in range(args.runs):
            plain.append(lockstep_step_us(args.seconds, None))
            signed.append(lockstep_step_us(args.seconds, str(key)))
    a, b = statistics.median(plain), statistics.median(signed)
    print(
        f"2. lockstep {args.seconds:g} s, mean step, median of {args.runs}: unsigned {a:.1f} µs, "
        f"signed {b:.1f} µs: {b / a:.3f}x (aim ≤ 1.15x)\n"
        f"   unsigned runs {', '.join(f'{x:.1f}' for x in plain)}\n"
        f"   signed runs   {', '.join(f'{x:.1f}' for x in signed)}"
    )


if __name__ == "__main__":
    main()
