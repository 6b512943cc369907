"""Long flights end cleanly (issue 20): memory over a long real-time hover, how long a stop
takes, and whether every log it leaves is whole.

    python bench/bench_stop.py                        # 30 min: one vehicle and a fleet of 3
    python bench/bench_stop.py --minutes 5 --vehicles 1 --signal SIGTERM

Per case, `quadctl up --trajectory hover --realtime --gcs none` (open-ended) is flown for
MINUTES; every process's resident memory (VmRSS) is read once a minute; then SIGNAL goes
to `up` (SIGINT as Ctrl-C, SIGTERM as `timeout`/systemd, or `group` for SIGTERM to its
process group) and the time until every process of the run has gone is measured. Then
each vehicle's record.npy, controller_record.npy and plant.npy are loaded, its flight.mcap
opened by the `mcap` reader (summary, message counts, metrics), its tlog and plots looked
for. Reports RSS growth from minute 1 to the end per process, the stop time, and the files.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sitl_harness import alive, descendants

CLI = [sys.executable, "-m", "quadctl"]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def role(pid: int) -> str:
    """A short name: the quadctl subcommand (or module) of a process."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return "?"
    if "-m" in args:
        module = args[args.index("-m") + 1]
        return args[args.index("-m") + 2] if module == "quadctl" else module
    return Path(args[0]).name


def check_files(directory: Path) -> dict:
    """Each log of one vehicle's directory: loaded whole, or what went wrong."""
    from mcap.reader import make_reader

    from quadctl.record import load

    out: dict = {}
    for name in ("record.npy", "controller_record.npy", "plant.npy"):
        try:
            out[name] = len(load(directory / name)["t"])
        except Exception as exc:  # reported, not raised: the bench's finding
            out[name] = f"unreadable: {exc}"
    try:
        with open(directory / "flight.mcap", "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            metrics = {m.name: m.metadata for m in reader.iter_metadata()}.get("metrics", {})
        counts = summary.statistics.channel_message_counts
        steps = {c.topic: counts[i] for i, c in summary.channels.items()}
        out["flight.mcap"] = {"/pose/vehicle": steps.get("/pose/vehicle"),
                              "metrics": len(metrics)}  # fmt: skip
    except Exception as exc:
        out["flight.mcap"] = f"unreadable: {exc}"
    tlog = directory / "flight.tlog"
    out["flight.tlog_mb"] = round(tlog.stat().st_size / 2**20, 1) if tlog.is_file() else None
    out["plots"] = len(list(directory.glob("*.png")))
    return out


def fly(vehicles: int, minutes: float, how: str, out: Path) -> dict:
    cmd = [*CLI, "up", "--trajectory", "hover", "--realtime", "--gcs", "none", "--json",
           "--out", str(out)]  # fmt: skip
    if vehicles > 1:
        cmd += ["--vehicles", str(vehicles)]
    out.mkdir(parents=True, exist_ok=True)
    log = open(out / "up.log", "w")  # noqa: SIM115 — up's stderr, for when it fails
    up = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True,
                          start_new_session=True)  # fmt: skip
    samples: list[dict] = []
    start = time.monotonic()
    try:
        for minute in range(int(minutes) + 1):
            time.sleep(max(0.0, start + 60.0 * minute + 5.0 - time.monotonic()))
            if up.poll() is not None:
                raise SystemExit(f"up ended by itself (status {up.returncode}): see {log.name}")
            procs = descendants(up.pid) | {up.pid}
            samples.append({f"{role(p)}[{p}]": rss_mb(p) for p in sorted(procs)})
            shown = ", ".join(f"{k} {v:.0f} MB" for k, v in samples[-1].items() if v)
            print(f"  minute {minute}: {shown}", flush=True)
        procs = descendants(up.pid) | {up.pid}
        sent = time.monotonic()
        if how == "group":
            os.killpg(up.pid, signal.SIGTERM)
        else:
            up.send_signal(getattr(signal, how))
        while alive(procs) and time.monotonic() - sent < 120:
            time.sleep(0.01)
        took = time.monotonic() - sent
        stdout = up.communicate(timeout=10)[0]
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
        log.close()
    dirs = [out] if vehicles == 1 else [out / f"uav{i + 1}" for i in range(vehicles)]
    first, last = samples[1] if len(samples) > 1 else samples[0], samples[-1]
    growth = {k: round(last[k] - first[k], 1) for k in last if k in first and last[k] and first[k]}
    return {
        "vehicles": vehicles, "minutes": minutes, "signal": how, "exit": up.returncode,
        "stop_s": round(took, 2), "left_running": sorted(alive(procs)),
        "rss_mb_minute1": first, "rss_mb_end": last, "rss_growth_mb": growth,
        "metrics_printed": bool(stdout.strip()) and json.loads(stdout) is not None,
        "files": {str(d.relative_to(out)) or ".": check_files(d) for d in dirs},
    }  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0, help="flight length (default 30)")
    p.add_argument("--vehicles", type=int, nargs="+", default=[1, 3],
                   help="the cases: vehicles per flight (default 1 3)")  # fmt: skip
    p.add_argument("--signal", default="SIGINT", choices=["SIGINT", "SIGTERM", "group"])
    p.add_argument("--out", help="keep the runs here (default: a temporary directory)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON here")
    args = p.parse_args()
    base = Path(args.out or tempfile.mkdtemp(prefix="bench_stop_"))
    results = []
    for n in args.vehicles:
        print(f"{n} vehicle(s), {args.minutes:g} min, then {args.signal}", flush=True)
        result = fly(n, args.minutes, args.signal, base / f"v{n}")
        results.append(result)
        print(json.dumps(result, indent=1), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    print("\nvehicles  stop (s)  left  max RSS growth min 1 → end (MB)  files")
    for r in results:
        worst = max(r["rss_growth_mb"].values(), default=float("nan"))
        print(f"{r['vehicles']:>8}  {r['stop_s']:>8.2f}  {len(r['left_running']):>4}  "
              f"{worst:>31.1f}  {json.dumps(r['files'])[:200]}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
