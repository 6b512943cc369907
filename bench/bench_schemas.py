"""Wire-schema speed (issue 13): decode and validate a zenoh payload, µs per call.

    python bench/bench_schemas.py [--repeat 7]

Payloads as `quadctl send` writes them (bridge.schemas encoders): a setpoint with feed-forward,
waypoints lists of 1 and 1,000 points, a trajectory, a controller's state (with link
health) and one refused payload (a point below the floor at the end of 1,000 waypoints, so
the whole list is read before the refusal). Each figure is the best of `--repeat` rounds
of timeit's auto-ranged loop (the least disturbed one).
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import timeit

from bridge import schemas


def payloads() -> dict[str, tuple[str, bytes]]:
    """name -> (decoder kind, raw payload)."""
    points = [((0.01 * i, -0.02 * i, 1.0 + 0.001 * i), 0.001 * i) for i in range(1000)]
    below = [*points[:-1], ((0.0, 0.0, -0.5), 0.0)]
    state = schemas.encode_state(
        12.345678,
        (1.23456789, -2.3456789, 3.456789),
        (0.1, -0.2, 0.3),
        (0.01, -0.02, 1.5),
        (1.2, -2.3, 3.4),
        (0.001, 0.002, -0.003),
        "waypoints",
        motors=(401.1, 402.2, 403.3, 404.4),
        link={"states_per_s": 500.0, "loss": 0.0, "age_p50_ms": 0.21, "age_p99_ms": 0.5},
    )
    return {
        "setpoint": ("setpoint", schemas.encode_setpoint((1, 2, 3), 0.5, (0.1, 0, 0), (0, 0, 0.2))),
        "waypoints, 1 point": ("waypoints", schemas.encode_waypoints(points[:1], 2.0)),
        "waypoints, 1,000 points": ("waypoints", schemas.encode_waypoints(points, 2.0)),
        "trajectory (hover)": ("trajectory", schemas.encode_trajectory("hover", (1, 2, 3), 0.5)),
        "state": ("state", state),
        "refused: 1,000 points, last below": ("waypoints", schemas.encode_waypoints(below, 2.0)),
    }


def decoder(kind: str, raw: bytes):
    if kind == "state":
        return lambda: schemas.decode_state(raw)

    def judge():
        with contextlib.suppress(schemas.SchemaError):
            schemas.decode(kind, raw)

    return judge


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print(f"# bridge.schemas decode, Python {platform.python_version()}, best of {args.repeat}")
    print(f"{'payload':<36} {'bytes':>7} {'µs/decode':>10}")
    for name, (kind, raw) in payloads().items():
        call = decoder(kind, raw)
        timer = timeit.Timer(call)
        number, _ = timer.autorange()
        best = min(timer.repeat(args.repeat, number)) / number
        print(f"{name:<36} {len(raw):>7} {best * 1e6:>10.2f}")


if __name__ == "__main__":
    main()
