"""MAVLink 2 message signing (SPEC §7): the key, signing what a link sends, verifying what
it receives.

A signed frame sets incompat flag 0x01 and carries 13 more bytes after its CRC: link id
(1 byte), timestamp (6 bytes little-endian, units of 10 µs since 2015-01-01 UTC) and the
signature, the first 6 bytes of SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp).

- The key (`load_key`): a file of 32 raw bytes, of 64 hex characters, or of a passphrase
  whose SHA-256 is the key, as MAVProxy's `signing setup` and QGroundControl derive it.
  A key file that others may read is refused.
- Sending (`Signer`): every frame gets the next timestamp, never below the wall clock and
  never below the last one used, also across restarts (it is kept beside the key).
- Receiving (`Verifier`): a frame is taken only if it is signed, its signature verifies and
  its timestamp is newer than the last one of its stream — (link id, system, component) —
  or, for a stream not seen before, at most a minute older than the newest timestamp
  known here. The signature is checked first: a frame that does not verify changes nothing
  but its own refusal counter (pymavlink's `check_signature` records a stream's timestamp
  before it checks the signature, so a forged frame with a far-future timestamp would
  make every genuine one after it look like a replay; that is why this module exists).

Frames are bytes; `bridge.link.Link` calls these on every datagram it sends and receives.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import time
from pathlib import Path

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink2

SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
SIGNATURE_BYTES = 13  # link id, timestamp, signature
EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z, in Unix seconds
TICKS_PER_S = 100_000  # timestamps count 10 µs
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may start this far behind
_PERSIST_S = 10.0  # the last timestamp is written beside the key this often
_V2, _V1 = mavlink2.PROTOCOL_MARKER_V2, mavlink2.PROTOCOL_MARKER_V1
_V2_OVERHEAD = 12  # header 10 + CRC 2


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message is one line naming the file."""


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256 of its ASCII bytes (MAVProxy, QGC)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def load_key(path: str | Path) -> bytes:
    """The key in `path` (32 raw bytes, 64 hex characters, or a passphrase line)."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        data = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read the signing key: {exc.strerror}") from None
    if mode & 0o077:
        raise SigningKeyError(
            f"{path}: the signing key is readable by others (mode {mode & 0o777:o}); "
            f"chmod 600 {path}"
        )
    text = data.strip()
    if re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode())
    if len(data) == 32 and not data.isascii():
        return data
    if text and text.isascii() and all(32 <= c < 127 for c in text):
        return passphrase_key(text.decode())
    raise SigningKeyError(
        f"{path}: not a signing key: expected 32 raw bytes, 64 hex characters or a "
        "passphrase of printable ASCII"
    )


def wall_timestamp() -> int:
    """Now, in signing ticks (10 µs since 2015-01-01 UTC); `Signer` computes the same."""
    return int((time.time() - EPOCH_2015) * TICKS_PER_S)


def split_frames(data: bytes) -> tuple[list[bytes], int]:
    """The whole MAVLink frames at the start of `data`, and how many bytes they take; what
    follows them is not a whole frame."""
    frames, i, n = [], 0, len(data)
    while i < n:
        magic = data[i]
        if magic == _V2 and i + 3 <= n:
            size = _V2_OVERHEAD + data[i + 1] + (SIGNATURE_BYTES if data[i + 2] & SIGNED else 0)
        elif magic == _V1 and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            break
        if i + size > n:
            break
        frames.append(data[i : i + size])
        i += size
    return frames, i


class Signer:
    """Signs outgoing MAVLink 2 frames with `key`, as link `link_id`. With `state` (a file
    path) the last timestamp survives restarts: read at start, written every 10 s and on
    `close`; without one, the wall clock alone keeps the timestamps rising."""

    def __init__(self, key: bytes, link_id: int = 0, state: str | Path | None = None):
        self.key, self.link_id = key, link_id
        self.state = Path(state) if state is not None else None
        self.timestamp = max(wall_timestamp(), self._persisted() + 1)
        self.signed = 0
        self._next_save = time.monotonic() + _PERSIST_S

    def _persisted(self) -> int:
        if self.state is None:
            return 0
        try:
            return int(self.state.read_text().strip() or 0)
        except (OSError, ValueError):
            return 0

    def sign(self, data: bytes) -> bytes:
        """`data` (one or more unsigned MAVLink 2 frames) signed; anything else as it is."""
        if len(data) > 2 and data[0] == _V2 and len(data) == _V2_OVERHEAD + data[1]:
            return self._sign(data)  # one frame: the hot path
        frames, used = split_frames(data)
        return b"".join(self._sign(f) for f in frames) + data[used:]

    def _sign(self, frame: bytes) -> bytes:
        flags = frame[2]
        if frame[0] != _V2 or flags & SIGNED:
            return frame
        # Setting the flag flips one bit of what the CRC covers, and the CRC is affine in
        # its input: the new CRC is the old one XOR a constant of the frame's length.
        crc = (frame[-2] | frame[-1] << 8) ^ _flag_crc(len(frame) - 2)
        stamp = self.timestamp + 1  # never the same twice, never below the wall clock
        wall = int((time.time() - EPOCH_2015) * TICKS_PER_S)
        if wall > stamp:
            stamp = wall
        self.timestamp = stamp
        self.signed += 1
        if self.state is not None and not self.signed % 256 and time.monotonic() >= self._next_save:
            self.save()
        signed = b"%c%c%c%s%s" % (
            frame[0],
            frame[1],
            flags | SIGNED,
            frame[3:-2],
            (crc | (self.link_id | stamp << 8) << 16).to_bytes(9, "little"),
        )
        return signed + hashlib.sha256(self.key + signed).digest()[:6]

    def save(self) -> None:
        """Keep the last timestamp (best effort: a read-only key directory is no error)."""
        if self.state is None:
            return
        self._next_save = time.monotonic() + _PERSIST_S
        try:
            tmp = self.state.with_name(self.state.name + ".tmp")
            tmp.write_text(str(max(self.timestamp, self._persisted())))
            os.chmod(tmp, 0o600)
            tmp.replace(self.state)
        except OSError:
            self.state = None  # the wall clock alone, from now on

    def close(self) -> None:
        self.save()


class Verifier:
    """Lets through the frames of a datagram (or stream chunk) that verify; counts the rest:
    `unsigned` (no signature, or bytes that are not a frame), `bad_signature`, `replayed`
    (a timestamp not newer than its stream's last, or a new stream more than a minute old).
    `local` is the Signer of the same link, whose clock judges new streams."""

    def __init__(self, key: bytes, local: Signer | None = None):
        self.key, self.local = key, local
        self.streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0  # the newest verified timestamp
        self.unsigned = 0
        self.bad_signature = 0
        self.replayed = 0
        self._pending = b""  # a stream's incomplete frame

    def counters(self) -> dict[str, int]:
        return {
            "unsigned": self.unsigned,
            "bad_signature": self.bad_signature,
            "replayed": self.replayed,
        }

    def filter(self, data: bytes, stream: bool = False) -> bytes:
        """The frames of `data` that verify, joined (b"" if none). On a stream an incomplete
        frame at the end waits for the next chunk; on a datagram it is refused."""
        if self._pending:
            data, self._pending = self._pending + data, b""
        elif (  # one signed frame in a datagram: the hot path
            not stream
            and len(data) > 3
            and data[0] == _V2
            and data[2] & SIGNED
            and len(data) == _V2_OVERHEAD + SIGNATURE_BYTES + data[1]
        ):
            return data if self._verify(data) else b""
        kept = []
        while data:
            frames, used = split_frames(data)
            kept += [f for f in frames if self._verify(f)]
            data = data[used:]
            if not data:
                break
            if stream and _incomplete_frame(data):
                self._pending = data
                break
            self.unsigned += 1  # bytes that are not a frame: skip to the next magic byte
            data = _from_next_magic(data)
        return b"".join(kept)

    def _verify(self, frame: bytes) -> bool:
        if frame[0] != _V2 or not frame[2] & SIGNED:
            self.unsigned += 1
            return False
        if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
            self.bad_signature += 1
            return False
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])  # link id, system, component
        last = self.streams.get(stream)
        if last is not None:
            if stamp <= last:
                self.replayed += 1
                return False
        else:
            local = max(self.newest, self.local.timestamp if self.local is not None else 0)
            if stamp + NEW_STREAM_WINDOW < local:
                self.replayed += 1
                return False
        self.streams[stream] = stamp
        if stamp > self.newest:
            self.newest = stamp
        return True


@functools.cache
def _flag_crc(length: int) -> int:
    """What setting the signed flag does to the CRC of a frame whose CRC input (the frame
    after the magic byte, before the CRC, and the CRC extra byte) is `length` bytes long:
    crc(m ^ d) = crc(m) ^ crc(d) ^ crc(0) for the flag's bit d, as the CRC is affine."""
    flag = bytearray(length)
    flag[1] = SIGNED  # the incompat flags follow the length byte
    return mcrf4xx(bytes(flag)) ^ mcrf4xx(bytes(length))


def link_signing(key_path: str | Path) -> tuple[Signer, Verifier]:
    """The Signer and Verifier of one link with the key in `key_path`; the Signer keeps its
    last timestamp beside the key (`KEY.timestamp`)."""
    key = load_key(key_path)
    signer = Signer(key, state=f"{key_path}.timestamp")
    return signer, Verifier(key, signer)


def _incomplete_frame(data: bytes) -> bool:
    """`data` starts like a frame that is still arriving."""
    return data[0] in (_V1, _V2)


def _from_next_magic(data: bytes) -> bytes:
    for i in range(1, len(data)):
        if data[i] in (_V1, _V2):
            return data[i:]
    return b""
