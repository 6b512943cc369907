"""MAVLink 2 signing (issue 9), the pieces alone: keys, signing, verifying, the link's
security boundary, and pymavlink on the other end in both directions."""

from __future__ import annotations

import hashlib
import os
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from bridge.link import Link
from bridge.signing import (
    NEW_STREAM_WINDOW,
    Signer,
    SigningKeyError,
    Verifier,
    link_signing,
    load_key,
    passphrase_key,
)
from quadctl.state import VehicleState

KEY = bytes(range(32))


def key_file(tmp_path, content: bytes, mode: int = 0o600):
    path = tmp_path / "key"
    path.write_bytes(content)
    os.chmod(path, mode)
    return path


def state_frame(t: float = 1.0, system: int = 1, component: int = 25) -> bytes:
    s = VehicleState(t, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, 0.02, 0.3), (0.1, 0.0, 0.0))
    mav = wire.new_mavlink(system, component)
    return wire.encode_hil_state(mav, LocalTangentPlane(), s, (0.0, 0.0, 9.8))


# --- keys -------------------------------------------------------------------------------------


def test_key_files(tmp_path):
    assert load_key(key_file(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    raw = bytes([0xFF] * 8 + list(range(24)))
    assert load_key(key_file(tmp_path, raw)) == raw
    # a passphrase: the key is its SHA-256, as MAVProxy's `signing setup` derives it
    assert load_key(key_file(tmp_path, b"correct horse battery staple\n")) == (
        hashlib.sha256(b"correct horse battery staple").digest()
    )
    assert passphrase_key("abc") == hashlib.sha256(b"abc").digest()


def test_a_key_readable_by_others_or_not_a_key_is_refused(tmp_path):
    with pytest.raises(SigningKeyError, match=r"readable by others.*chmod 600"):
        load_key(key_file(tmp_path, b"secret", 0o644))
    with pytest.raises(SigningKeyError, match="not a signing key"):
        load_key(key_file(tmp_path, b"\x01\x02 binary but not 32 bytes"))
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


# --- signing and verifying ----------------------------------------------------------------------


def test_signed_frames_verify_and_pymavlink_agrees_both_ways():
    signer = Signer(KEY)
    verifier = Verifier(KEY)
    signed = signer.sign(state_frame())
    assert signed[2] & 1 and len(signed) == len(state_frame()) + 13
    assert verifier.filter(signed) == signed
    # pymavlink with the same key accepts ours ...
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key, rx.signing.timestamp = KEY, 0
    msg = rx.parse_char(bytearray(signer.sign(state_frame(2.0))))
    assert msg.get_type() == "HIL_STATE" and msg.get_signed()
    # ... and we accept pymavlink's (another stream: link 2, system 3, component 4)
    tx = mavlink2.MAVLink(None, srcSystem=3, srcComponent=4)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY, True
    tx.signing.link_id, tx.signing.timestamp = 2, signer.timestamp
    frame = bytes(tx.heartbeat_encode(2, 0, 0, 0, 0).pack(tx))
    assert verifier.filter(frame) == frame
    assert set(verifier.streams) == {(0, 1, 25), (2, 3, 4)}


def test_refused_frames_are_counted():
    signer = Signer(KEY)
    verifier = Verifier(KEY)
    genuine = signer.sign(state_frame())
    assert verifier.filter(state_frame()) == b""  # unsigned
    assert verifier.filter(Signer(bytes(32)).sign(state_frame())) == b""  # another key
    assert verifier.filter(genuine) == genuine
    assert verifier.filter(genuine) == b""  # the same frame again: a replay
    assert verifier.counters() == {"unsigned": 1, "bad_signature": 1, "replayed": 1}
    assert verifier.filter(b"\x00garbage") == b""
    assert verifier.unsigned == 2  # not a frame: nothing signed either


def signed_at(stamp: int, frame: bytes) -> bytes:
    """`frame` signed as if the sender's clock said `stamp` (a capture from then): the
    signature written out here from the MAVLink 2 definition, SHA-256 of key and frame."""
    signed = bytearray(Signer(KEY).sign(frame))
    signed[-12:-6] = stamp.to_bytes(6, "little")
    signed[-6:] = hashlib.sha256(KEY + bytes(signed[:-6])).digest()[:6]
    return bytes(signed)


def test_a_new_stream_more_than_a_minute_old_is_refused():
    signer = Signer(KEY)
    verifier = Verifier(KEY, signer)
    too_old = signer.timestamp - NEW_STREAM_WINDOW - 1000
    assert verifier.filter(signed_at(too_old, state_frame(system=9))) == b""
    assert verifier.replayed == 1
    recent = signer.timestamp - NEW_STREAM_WINDOW // 2
    assert verifier.filter(signed_at(recent, state_frame(system=8))) != b""


def test_a_forged_frame_changes_no_state():
    """A frame with a far-future timestamp and a wrong signature, between genuine frames:
    refused, and neither the stream's timestamp nor the newest one moves, so the genuine
    frames after it still pass (pymavlink's own check would reject them all as replays)."""
    signer = Signer(KEY)
    verifier = Verifier(KEY, signer)
    assert verifier.filter(signer.sign(state_frame(1.0)))
    before = (dict(verifier.streams), verifier.newest)
    forged = bytearray(signer.sign(state_frame(1.002)))
    forged[-12:-6] = (signer.timestamp + 10**12).to_bytes(6, "little")
    assert verifier.filter(bytes(forged)) == b""
    assert (dict(verifier.streams), verifier.newest) == before
    assert verifier.filter(signer.sign(state_frame(1.004)))
    assert verifier.counters() == {"unsigned": 0, "bad_signature": 1, "replayed": 0}

    rx = mavlink2.MAVLink(None)  # pymavlink, for contrast
    rx.signing.secret_key, rx.signing.timestamp = KEY, 0
    rx.robust_parsing = True
    assert rx.parse_char(bytearray(signer.sign(state_frame(2.0)))).get_type() == "HIL_STATE"
    forged[-12:-6] = (signer.timestamp + 10**12).to_bytes(6, "little")
    rx.parse_char(bytearray(forged))
    assert rx.parse_char(bytearray(signer.sign(state_frame(2.004)))).get_type() == "BAD_DATA"


def test_timestamps_never_go_backwards_across_restarts(tmp_path):
    state = tmp_path / "key.timestamp"
    first = Signer(KEY, state=state)
    first.timestamp += 10**9  # as if the wall clock had been far ahead last time
    first.sign(state_frame())
    first.close()
    second = Signer(KEY, state=state)
    assert second.timestamp > first.timestamp
    assert oct(state.stat().st_mode & 0o777) == "0o600"


def test_frames_split_across_stream_chunks_are_joined():
    signer = Signer(KEY)
    verifier = Verifier(KEY)
    a, b = signer.sign(state_frame(1.0)), signer.sign(state_frame(1.002))
    data = a + b
    assert verifier.filter(data[:30], stream=True) == b""
    assert verifier.filter(data[30:], stream=True) == a + b
    assert verifier.counters() == {"unsigned": 0, "bad_signature": 0, "replayed": 0}


def test_several_frames_in_one_datagram_are_signed_and_checked_one_by_one():
    signer = Signer(KEY)
    verifier = Verifier(KEY)
    two = signer.sign(state_frame(1.0) + state_frame(1.002))
    assert verifier.filter(two) == two
    mixed = signer.sign(state_frame(1.004)) + state_frame(1.006)  # the second unsigned
    assert verifier.filter(mixed) == mixed[: len(mixed) - len(state_frame())]
    assert verifier.unsigned == 1


# --- the link is the boundary -----------------------------------------------------------------


def test_a_refused_datagram_leaves_the_link_as_it_was(tmp_path):
    path = key_file(tmp_path, b"passphrase")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = Link(f"udpin:127.0.0.1:{port}", 0.5, signing=link_signing(path))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.sendto(state_frame(), ("127.0.0.1", port))
            assert link.recv() == b""
            assert (link.last_address, link.received) == (None, 0)
            genuine = Signer(load_key(path)).sign(state_frame(3.0))
            s.sendto(genuine, ("127.0.0.1", port))
            assert link.recv() == genuine
            assert link.last_address == s.getsockname() and link.received == 1
        assert link.verifier.unsigned == 1
        assert "unsigned" in link.signing_notices()[0]
        assert link.signing_notices() == []  # said once
    finally:
        link.close()
