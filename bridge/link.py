"""MAVLink transports: a pymavlink connection string in, raw frames in and out (SPEC §4).

Every link is opened with `mavutil.mavlink_connection`, so UDP, TCP and serial strings all
work. The UDP hot path then uses the socket directly: pymavlink's `mavudp.write` in server
mode sends to every address that ever wrote to it (a fault injector too), and its
`recv_msg` does per-message bookkeeping quadctl does not need. Frames are built and parsed
by `bridge.mavlink`; this module only moves bytes, and writes .tlog files.

A link with a signing key (`bridge.signing`) is the security boundary: it signs every frame
it sends, and what it receives reaches its caller only once verified. A refused datagram
is as if it never came: no peer address, no counter but the verifier's refusal counters.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import socket
import struct
import termios
import time
from array import array

os.environ["MAVLINK20"] = "1"  # before importing mavutil: MAVLink 2 framing

from pymavlink import mavutil

from bridge.signing import SIGNED, Signer, Verifier

RECV_BYTES = 65535
SIGNED_MAGIC = 0xFD  # a MAVLink 2 frame, which may carry the signed flag
#: Lockstep links poll this long before sleeping: longer than either side's turnaround.
LOCKSTEP_SPIN_S = 0.001
_LISTEN_SCHEMES = ("udpin:", "udp:")


class LinkError(Exception):
    """A link that cannot be opened; the message is one line naming the connection string."""


_PORT_PROBES = 3  # a port found taken this many times in a row is in use
_PORT_PROBE_GAP_S = 0.02


def _check_port_free(url: str) -> None:
    """mavutil binds UDP servers with SO_REUSEADDR, which on Linux lets a second process bind
    the same port silently. Probe without it first, so "already in use" is an error."""
    scheme = next(s for s in _LISTEN_SCHEMES if url.startswith(s))
    host, _, port = url[len(scheme) :].rpartition(":")
    try:
        port_number = int(port)
    except ValueError:
        raise LinkError(f"{url}: expected {scheme}HOST:PORT") from None
    for attempt in range(_PORT_PROBES):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((host, port_number))
            return
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                raise LinkError(f"{url}: cannot listen: {exc.strerror or exc}") from None
        finally:
            probe.close()
        if attempt + 1 < _PORT_PROBES:  # maybe another's probe (`up` waiting for the bind)
            time.sleep(_PORT_PROBE_GAP_S)
    raise LinkError(f"{url}: UDP port {port_number} is already in use")


class Link:
    """One MAVLink connection: `recv()` returns the next datagram (or stream chunk) or None
    after `timeout` seconds (UDP: after polling `spin` seconds); `send(frame)` sends to the
    peer.

    The peer of a UDP client (udpout) is its fixed destination. A UDP server (udpin) has no
    peer until `reply_to(address)` names one; `last_address` is the sender of the last
    datagram received.
    """

    def __init__(
        self,
        url: str,
        timeout: float,
        system: int = 1,
        component: int = 1,
        spin: float = 0.0,
        signing: tuple[Signer, Verifier] | None = None,
    ):
        if url.startswith(_LISTEN_SCHEMES):
            _check_port_free(url)
        try:
            conn = mavutil.mavlink_connection(
                url, source_system=system, source_component=component, autoreconnect=True
            )
        except Exception as exc:  # pymavlink raises anything from ValueError to SerialException
            raise LinkError(f"{url}: cannot open: {exc}") from None
        self.url, self.conn, self.timeout, self.spin = url, conn, timeout, spin
        self.datagram = isinstance(conn, mavutil.mavudp)
        self.last_address: tuple | None = None
        self.peer: tuple | None = None
        self._sock: socket.socket | None = None
        self._server = False
        self._destination: tuple | None = None
        self._pending = array("i", [0])  # FIONREAD's answer while spinning
        if self.datagram:
            self._sock = conn.port  # non-blocking, as mavutil leaves it
            self._server = conn.udp_server
            if not self._server and not conn.broadcast:  # udpout: one fixed destination
                host, port = conn.destination_addr
                self._destination = (socket.gethostbyname(host), port)
        self.sent = 0
        self.received = 0
        self.signer, self.verifier = signing if signing is not None else (None, None)
        self.peer_signs = False  # without a key: a signed frame came (a keyed peer)
        self._said: set[str] = set()
        self.refused_from: tuple | None = None  # the last UDP address a frame was refused from

    @property
    def is_server(self) -> bool:
        """A UDP server: it replies to whoever `reply_to` names."""
        return self._sock is not None and self._server

    def fileno(self) -> int:
        """The descriptor to wait on (select) for this link's next datagram or chunk."""
        return self._sock.fileno() if self._sock is not None else self.conn.fd

    def reply_to(self, address: tuple) -> None:
        """Send to `address` from now on (a UDP server's current peer)."""
        self.peer = address

    def ready(self) -> bool:
        """Whether a datagram waits to be read (UDP: FIONREAD, the next datagram's size: 0.7
        µs against 1.7 for a read that finds nothing); True for any other link (its read
        will tell)."""
        sock = self._sock
        if sock is None:
            return True
        pending = self._pending
        return fcntl.ioctl(sock.fileno(), termios.FIONREAD, pending, True) == 0 and pending[0] > 0

    def recv(self) -> bytes | None:
        """The next datagram or stream chunk, or None when nothing came within the timeout.

        A UDP link first polls for `spin` seconds without sleeping: a reply that comes
        within it is picked up without the scheduler's wake-up latency, which on a VM is
        larger than the whole lockstep exchange. Then it blocks for the rest of `timeout`
        (the whole call never waits longer than `timeout`)."""
        sock = self._sock
        if sock is not None:
            data = self._recv_now(sock)
            if data is not None:
                return data
            wait = self.timeout
            if self.spin > 0.0 and wait > 0.0:
                clock = time.perf_counter
                start = clock()
                end = start + min(self.spin, wait)
                while data is None and clock() < end:
                    if self.ready():  # no recvfrom that raises when nothing came
                        data = self._recv_now(sock)
                if data is not None:
                    return data
                wait -= clock() - start
            if wait > 0.0 and select.select((sock,), (), (), wait)[0]:
                data = self._recv_now(sock)
            return data
        fd = self.conn.fd
        if fd is None or select.select([fd], [], [], self.timeout)[0]:
            data = self.conn.recv()
            if data:
                data = self._accept(bytes(data), stream=True)
                if data:
                    self.received += 1
                return data
            if fd is None:
                time.sleep(self.timeout)
        return None

    def _recv_now(self, sock: socket.socket) -> bytes | None:
        try:
            data, address = sock.recvfrom(RECV_BYTES)
        except (BlockingIOError, ConnectionRefusedError):
            return None  # refused: an ICMP error from an earlier send, not data
        kept = self._accept(data)
        if kept:
            self.last_address = address
            self.received += 1
        elif self.verifier is not None:
            self.refused_from = address
        return kept

    def _accept(self, data: bytes, stream: bool = False) -> bytes:
        """What of `data` the link lets through: with a key, the verified frames only
        (b"" if none); without, everything (noting a signed frame: the peer has a key)."""
        if self.verifier is not None:
            return self.verifier.filter(data, stream)
        if len(data) > 2 and data[0] == SIGNED_MAGIC and data[2] & SIGNED:
            self.peer_signs = True
        return data

    def send(self, frame: bytes) -> bytes:
        """Send one or more frames (signed first, with a key) and return what was sent; a
        UDP server without a peer drops them. Transient send errors (peer not listening
        yet, no route) are dropped too, as on any UDP link."""
        if self.signer is not None:
            frame = self.signer.sign(frame)
        if self._server:
            address = self.peer
            if address is None:
                return frame
        else:
            address = self._destination  # None: not UDP, or a broadcast
        if address is not None:  # UDP: the socket's own sendto, one syscall
            try:
                self._sock.sendto(frame, address)
            except OSError:
                return frame
        else:
            self.conn.write(frame)  # mavutil swallows socket errors itself
        self.sent += 1
        return frame

    def signing_notices(self) -> list[str]:
        """What is wrong with signing on this link, each said once (call it now and then):
        frames refused as unsigned, badly signed or replayed, or a peer that signs while
        this side has no key."""
        said, out = self._said, []
        v = self.verifier
        if v is not None:
            where = self.url
            if self.refused_from is not None:
                where += " from {}:{}".format(*self.refused_from[:2])
            if v.unsigned and "unsigned" not in said:
                out.append(
                    f"refusing unsigned frames on {where} ({v.unsigned} so far): does the "
                    "other side have the same --signing-key?"
                )
            if v.bad_signature and "bad_signature" not in said:
                out.append(
                    f"refusing frames on {where} whose signature does not verify "
                    f"({v.bad_signature} so far): a different key, or forged"
                )
            if v.replayed and "replayed" not in said:
                out.append(f"refusing replayed or stale frames on {where} ({v.replayed} so far)")
        elif self.peer_signs and "peer_signs" not in said:
            out.append(
                f"the peer on {self.url} signs its frames and this side has no --signing-key: "
                "its frames are not checked here, and ours will be refused there"
            )
            said.add("peer_signs")
        if v is not None:
            said.update(k for k, n in v.counters().items() if n)
        return out

    def close(self) -> None:
        if self.signer is not None:
            self.signer.close()
        self.conn.close()


_TLOG_STAMP = struct.Struct(">Q")


class TlogWriter:
    """A .tlog: each frame preceded by its wall-clock time as big-endian µs since the epoch,
    the format of MAVProxy and pymavlink's `mavlogdump.py`."""

    def __init__(self, path: str):
        try:
            self._fh = open(path, "wb", buffering=1 << 16)  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LinkError(f"{path}: cannot write the tlog: {exc.strerror}") from None
        self.path = path
        self.frames = 0

    def write(self, data: bytes) -> None:
        """Log `data`, one or more whole frames received or sent at the same instant."""
        self._fh.write(_TLOG_STAMP.pack(int(time.time() * 1e6)))
        self._fh.write(data)
        self.frames += 1

    def close(self) -> None:
        self._fh.close()
