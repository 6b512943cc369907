"""A bad link on purpose: a seeded UDP proxy that loses, duplicates, delays and reorders
datagrams, and cuts the link for scheduled outages (`quadctl impair`).

    controller --udpout--> [front] proxy [back] --> plant
    controller <---------- [front] proxy [back] <-- plant

The client (the first, and then the latest, address that sends to the front socket) is
forwarded to the upstream address and the upstream's answers back to it. Each direction
draws its own decisions from its own generator, seeded from `seed`, in datagram order:

- loss: each datagram is dropped with this probability;
- duplicate: a datagram that survives is sent twice, each copy with its own delay;
- delay: latency + U(0, jitter) per copy, so a jitter longer than the spacing of the
  datagrams reorders them (what `netem delay L J` with a uniform distribution does);
- outages: (start, duration) windows, in seconds after the first datagram, in which
  everything is dropped, both ways.

Bounded: at most `max_pending` datagrams wait for their time (more are dropped and
counted as `overflow`), and no delay may exceed `MAX_DELAY_S`. The proxy sleeps in select()
until the next datagram is due, so a delay comes out late by the machine's wake-up
latency (about 0.1 ms here), as on a real host.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import time
from dataclasses import dataclass, field

MAX_DELAY_S = 10.0
DEFAULT_MAX_PENDING = 10_000
_IDLE_S = 0.05  # longest sleep with nothing due (bounds the reaction to stop())
_RECV_BYTES = 65535


@dataclass(frozen=True)
class Impairment:
    """What the link does to every datagram, each way (probabilities in [0, 1], seconds)."""

    loss: float = 0.0
    duplicate: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
        if self.latency < 0 or self.jitter < 0 or self.latency + self.jitter > MAX_DELAY_S:
            raise ValueError(f"latency and jitter must be >= 0 and add up to <= {MAX_DELAY_S} s")
        for start, duration in self.outages:
            if start < 0 or duration <= 0:
                raise ValueError(f"an outage needs start >= 0 and duration > 0: {start}:{duration}")

    def describe(self) -> str:
        parts = []
        if self.loss:
            parts.append(f"{self.loss:.1%} loss")
        if self.duplicate:
            parts.append(f"{self.duplicate:.1%} duplicates")
        if self.latency or self.jitter:
            parts.append(f"{self.latency * 1e3:g} ms + U(0, {self.jitter * 1e3:g} ms) delay")
        parts += [f"outage {a:g} s for {d * 1e3:g} ms" for a, d in self.outages]
        return ", ".join(parts) or "no impairment"


@dataclass
class DirectionCounters:
    received: int = 0
    lost: int = 0
    outage: int = 0
    duplicated: int = 0
    overflow: int = 0
    sent: int = 0


@dataclass
class _Direction:
    name: str
    rng: random.Random
    counters: DirectionCounters = field(default_factory=DirectionCounters)


class LinkImpairer:
    """The proxy: `run(until)` forwards until `stop()` or the wall-clock time `until`."""

    def __init__(
        self,
        listen: tuple[str, int],
        upstream: tuple[str, int],
        impairment: Impairment,
        seed: int = 0,
        max_pending: int = DEFAULT_MAX_PENDING,
    ):
        self.impairment, self.upstream, self.max_pending = impairment, upstream, max_pending
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.front.bind(listen)
            self.back.bind((listen[0], 0))
        except OSError:
            self.close()
            raise
        for s in (self.front, self.back):
            s.setblocking(False)
        self.listen = self.front.getsockname()
        self.client: tuple | None = None
        # one generator per direction, seeded independently from `seed`
        self.up = _Direction("up", random.Random(f"{seed}:up"))
        self.down = _Direction("down", random.Random(f"{seed}:down"))
        self._pending: list[tuple[float, int, socket.socket, bytes, tuple | None]] = []
        self._seq = 0
        self._first: float | None = None
        self._stopped = False

    def stop(self) -> None:
        self._stopped = True

    def close(self) -> None:
        self.front.close()
        self.back.close()

    def _in_outage(self, now: float) -> bool:
        if self._first is None:
            self._first = now
        since = now - self._first
        return any(a <= since < a + d for a, d in self.impairment.outages)

    def _take(self, direction: _Direction, data: bytes, out: socket.socket, to, now) -> None:
        imp, c, rng = self.impairment, direction.counters, direction.rng
        c.received += 1
        # Draw every decision for every datagram, whatever the outcome, so that one
        # datagram's fate never shifts another's: the same seed, the same pattern.
        lost = rng.random() < imp.loss
        copies = 2 if rng.random() < imp.duplicate else 1
        delays = [imp.latency + imp.jitter * rng.random() for _ in range(2)]
        if self._in_outage(now):
            c.outage += 1
            return
        if lost:
            c.lost += 1
            return
        if copies == 2:
            c.duplicated += 1
        for delay in delays[:copies]:
            if len(self._pending) >= self.max_pending:
                c.overflow += 1
                continue
            self._seq += 1
            heapq.heappush(self._pending, (now + delay, self._seq, out, data, to))

    def _drain(self, sock: socket.socket, now: float) -> None:
        while True:
            try:
                data, address = sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, ConnectionRefusedError):
                return
            if sock is self.front:
                self.client = address
                self._take(self.up, data, self.back, self.upstream, now)
            elif self.client is not None:
                self._take(self.down, data, self.front, None, now)

    def _send_due(self, now: float) -> None:
        pending = self._pending
        while pending and pending[0][0] <= now:
            _, _, out, data, to = heapq.heappop(pending)
            to = to or self.client
            try:
                out.sendto(data, to)
            except OSError:  # nobody listening there (yet): a lost datagram, as on UDP
                continue
            (self.up if out is self.back else self.down).counters.sent += 1

    def run(self, until: float | None = None) -> None:
        clock = time.perf_counter
        socks = (self.front, self.back)
        while not self._stopped:
            now = clock()
            if until is not None and now >= until:
                return
            timeout = _IDLE_S
            if self._pending:
                timeout = min(timeout, max(0.0, self._pending[0][0] - now))
            ready = select.select(socks, (), (), timeout)[0]
            now = clock()
            for sock in ready:
                self._drain(sock, now)
            self._send_due(now)

    def summary(self) -> str:
        """`impair: summary up_received=... down_sent=...` (tests and the bench parse it)."""
        fields = {}
        for d in (self.up, self.down):
            for key, value in vars(d.counters).items():
                fields[f"{d.name}_{key}"] = value
        return "impair: summary " + " ".join(f"{k}={v}" for k, v in fields.items())
