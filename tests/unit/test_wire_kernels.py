"""Tests for bridge.wire_kernels: the compiled HIL_STATE / HIL_STATE_QUATERNION frames are
byte for byte `bridge.mavlink`'s, and the compiled tangent plane is pymap3d's."""

from __future__ import annotations

import math
import random

import numpy as np
import pymap3d
import pytest
from fastcrc.crc16 import mcrf4xx
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge import frames as f
from bridge import mavlink as wire
from bridge import wire_kernels as k
from quadctl.commands import DEFAULT_VOLUME
from quadctl.control import CascadedController
from quadctl.model.disturbances import for_scenario
from quadctl.model.dynamics import Quadrotor
from quadctl.state import VehicleState
from quadctl.trajectory import Helix

LTP = f.LocalTangentPlane()
ENCODERS = {False: wire.encode_hil_state, True: wire.encode_hil_state_quaternion}


def as_state(t: float, x) -> VehicleState:
    v = [float(c) for c in x]
    return VehicleState(t, tuple(v[6:9]), tuple(v[9:12]), tuple(v[0:3]), tuple(v[3:6]))


def outcome(encode):
    """encode(mav)'s frame and the sequence number after it, or the type of its error."""
    mav = wire.new_mavlink(7, 25)
    mav.seq = 255
    try:
        return encode(mav), mav.seq
    except (ValueError, OverflowError) as exc:
        return type(exc)


def both(quaternion: bool, t: float, x, force, ltp=LTP):
    """The outcome of the StateEncoder and of bridge.mavlink's encoder for state X = x at
    time t, and how many states the encoder left to Python."""
    encoder = k.StateEncoder(ltp, quaternion)
    x = np.asarray(x, dtype=np.float64)
    ours = outcome(lambda mav: encoder.encode(mav, t, x, force))
    theirs = outcome(lambda mav: ENCODERS[quaternion](mav, ltp, as_state(t, x), force))
    return ours, theirs, encoder.fallbacks


# --- byte for byte ---------------------------------------------------------------------------

wide = st.floats(-1e6, 1e6)
special = st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e39, -1e39, 5e-324])
value = st.one_of(wide, wide, wide, special)
in_range = {  # (scale of) each component of X around the flight volume, and past it
    "attitude": st.floats(-10.0, 10.0),
    "rates": st.floats(-50.0, 50.0),
    "position": st.floats(-300.0, 300.0),  # the plane's radius is 250 m
    "velocity": st.floats(-400.0, 400.0),  # int16 cm/s saturates at 327.67 m/s
}
state_x = st.tuples(
    *[in_range["attitude"]] * 3,
    *[in_range["rates"]] * 3,
    *[in_range["position"]] * 3,
    *[in_range["velocity"]] * 3,
)
force = st.tuples(*[st.floats(-400.0, 400.0)] * 3)  # int16 mG saturates at 321 m/s²


@settings(max_examples=400, deadline=None)
@given(st.booleans(), st.floats(0.0, 1e6), state_x, force)
def test_frames_are_byte_identical_over_random_states(quaternion, t, x, sf):
    ours, theirs, _ = both(quaternion, t, x, sf)
    assert ours == theirs


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # pymap3d's, of inf and NaN
@settings(max_examples=300, deadline=None)
@given(st.booleans(), st.tuples(*[value] * 12), st.tuples(*[value] * 3))
def test_extreme_and_non_finite_values_encode_as_in_python(quaternion, x, sf):
    """NaN, inf and values past every field's range: the same frame, or the same error
    (the kernel leaves what it does not take to the Python encoder)."""
    ours, theirs, _ = both(quaternion, 1.0, x, sf)
    assert ours == theirs


BOUNDARIES = [  # (velocity ENU, force FLU): halves rounded away from zero, saturation
    ((0.125, -0.125, -0.375), (0.0, 0.0, 0.0)),  # 12.5 -> 13, -12.5 -> -13, 37.5 -> 38 cm/s
    ((327.675, -327.685, 1e9), (400.0, -400.0, -1e9)),  # saturated
    ((-327.68, 327.67, -327.675), (f.G0 * 32.7675, -f.G0 * 32.7685, f.G0 * 1e-4)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # trailing zero bytes cut
    ((0.0, 0.0, 0.0), (-f.G0 * 5e-4, f.G0 * 5e-4, 0.0)),  # -0.5 -> -1 mG, 0.5 -> 1 mG
]


@pytest.mark.parametrize("quaternion", [False, True])
@pytest.mark.parametrize(("velocity", "sf"), BOUNDARIES)
def test_boundary_values_are_byte_identical(quaternion, velocity, sf):
    for position in ((0.0, 0.0, 0.0), (-250.0, 250.0, -250.0), (12.3, -45.6, 78.9)):
        x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *position, *velocity)
        ours, theirs, fallbacks = both(quaternion, 0.0, x, sf)
        assert ours == theirs
        assert fallbacks == 0  # the kernel took them all


def test_trailing_zero_bytes_are_cut_as_pymavlink_cuts_them():
    x = np.zeros(12)
    x[2] = math.pi / 2  # yaw 0 in NED: the whole attitude is zero
    (frame, _), theirs, _ = both(False, 0.0, x, (0.0, 0.0, 0.0))
    assert frame == theirs[0]
    # velocity and specific force all zero, and the high byte of alt (488 m: 0x00077240 mm)
    assert frame[1] == wire.HIL_STATE.size - 12 - 1


@pytest.mark.parametrize("quaternion", [False, True])
def test_outside_the_plane_and_past_float32_the_python_encoder_takes_over(quaternion):
    far = (0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 250.001, 0.0, 10.0, 1.0, 2.0, 3.0)
    ours, theirs, fallbacks = both(quaternion, 1.0, far, (0.0, 0.0, 9.8))
    assert ours == theirs and fallbacks == 1
    huge_rate = (0.1, 0.2, 0.3, 1e39, 0.0, 0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    ours, theirs, fallbacks = both(quaternion, 1.0, huge_rate, (0.0, 0.0, 9.8))
    assert ours is theirs is OverflowError and fallbacks == 1  # struct refuses it too


def fly(vehicle, gains, seconds: float, scenario: int):
    """A closed-loop flight of the plant under the law (the helix, scenario `scenario`'s
    disturbances, from the ground): (t, X, specific force) of every state it sends."""
    ctrl = CascadedController(vehicle, gains)
    plant, path = Quadrotor(vehicle, ctrl.dt), Helix()
    disturbance = for_scenario(scenario, ctrl.dt, 3)
    ctrl.reset(plant.state(), path.sample(0.0))
    for _ in range(round(seconds / ctrl.dt)):
        yield plant.t, plant.state_array.copy(), plant.specific_force()
        state = plant.state()
        plant.step(ctrl.step(state, path.sample(state.t)).omega, *disturbance.sample())


@pytest.mark.parametrize("quaternion", [False, True])
def test_a_flown_flight_encodes_byte_for_byte(quaternion, vehicle, tuned):
    encoder = k.StateEncoder(LTP, quaternion)
    ours, theirs = wire.new_mavlink(1, 25), wire.new_mavlink(1, 25)
    count = 0
    for t, x, sf in fly(vehicle, tuned, 6.0, 3):
        frame = encoder.encode(ours, t, x, sf)
        assert frame == ENCODERS[quaternion](theirs, LTP, as_state(t, x), sf), t
        count += 1
    assert ours.seq == theirs.seq == count & 0xFF
    assert encoder.fallbacks == 0


def test_the_checksum_is_mcrf4xx_with_the_crc_extra():
    rng = random.Random(8)
    for size in (0, 1, 2, 55, 279):
        buf = np.frombuffer(bytes(rng.randrange(256) for _ in range(size + 1)), np.uint8).copy()
        extra = rng.randrange(256)
        assert k.crc_x25(buf, size + 1, extra) == mcrf4xx(buf[1:].tobytes() + bytes([extra]))


# --- the tangent plane -------------------------------------------------------------------------


def flight_volume_points(n: int = 2000) -> np.ndarray:
    """Corners, face centres and random points of the default flight volume (ENU, m)."""
    v = DEFAULT_VOLUME
    lo, hi = (-v.x_max, -v.y_max, v.z_min), (v.x_max, v.y_max, v.z_max)
    grid = [np.array([a, b, c]) for a in (lo[0], 0, hi[0]) for b in (lo[1], 0, hi[1])
            for c in (lo[2], hi[2])]  # fmt: skip
    rng = np.random.default_rng(9)
    return np.vstack([*grid, rng.uniform(lo, hi, (n, 3))])


@pytest.mark.parametrize("home", [f.DEFAULT_HOME, f.Home(-33.8688, 151.2093, 58.0)])
def test_the_compiled_plane_is_pymap3d_over_the_flight_volume(home):
    """ENU -> geodetic within 1e-9 degree and 1 mm, geodetic -> ENU within 1 mm, and the
    same numbers as LocalTangentPlane's."""
    ltp = f.LocalTangentPlane(home)
    assert ltp.radius >= max(DEFAULT_VOLUME.x_max, DEFAULT_VOLUME.y_max, DEFAULT_VOLUME.z_max)
    for e, n, u in flight_volume_points():
        inside, lat, lon, alt = k.ltp_to_geodetic(ltp.packed, e, n, u)
        assert inside
        ref = pymap3d.enu2geodetic(e, n, u, home.lat_deg, home.lon_deg, home.alt_m)
        assert abs(lat - ref[0]) <= 1e-9 and abs(lon - ref[1]) <= 1e-9
        assert abs(alt - ref[2]) <= 1e-3
        assert (lat, lon, alt) == ltp.to_geodetic(e, n, u)
        inside, *enu = k.ltp_to_enu(ltp.packed, *(float(c) for c in ref))
        assert inside
        assert np.abs(np.subtract(enu, (e, n, u))).max() <= 1e-3
        assert tuple(enu) == ltp.to_enu(*(float(c) for c in ref))


def test_outside_its_radius_the_compiled_plane_says_so_and_the_class_uses_pymap3d():
    ltp = f.LocalTangentPlane(radius=250.0)
    h = ltp.home
    assert k.ltp_to_geodetic(ltp.packed, 250.0, -250.0, 250.0)[0]
    for far in ((250.5, 0.0, 0.0), (0.0, -251.0, 0.0), (0.0, 0.0, 1e4)):
        assert k.ltp_to_geodetic(ltp.packed, *far) == (False, 0.0, 0.0, 0.0)
        assert ltp.to_geodetic(*far) == f.enu_to_geodetic(far, h)
    assert k.ltp_to_enu(ltp.packed, h.lat_deg, h.lon_deg, h.alt_m)[0]
    for far in ((h.lat_deg + 0.01, h.lon_deg, h.alt_m), (h.lat_deg, h.lon_deg - 0.01, h.alt_m),
                (h.lat_deg, h.lon_deg, h.alt_m + 1e4)):  # fmt: skip
        assert k.ltp_to_enu(ltp.packed, *far) == (False, 0.0, 0.0, 0.0)
        assert ltp.to_enu(*far) == f.geodetic_to_enu(*far, h)


# --- reading: the controller's side ---------------------------------------------------------


def read(frame: bytes):
    """The kernel's reading of `frame`: the R_* values, or None if it leaves it."""
    out = np.full(k.READ_SIZE, np.nan)
    return tuple(out.tolist()) if k.read_hil_state(frame, LTP.packed, out) else None


def marked_signed(frame: bytes, layout: wire.WireLayout) -> bytes:
    """`frame` with the signed flag set, its CRC redone and a (blank) 13-byte signature:
    what reaches a reader once the link has checked the signature."""
    body = frame[:2] + bytes((wire.mavlink2.MAVLINK_IFLAG_SIGNED,)) + frame[3:-2]
    crc = mcrf4xx(body[1:] + bytes((layout.cls.crc_extra,)))
    return body + crc.to_bytes(2, "little") + bytes(13)


def decoded(frame: bytes):
    """What the decoder and bridge.mavlink's conversions give for `frame`, R_* order."""
    ((layout, v, _),) = wire.Decoder(wire.new_mavlink(1, 1)).feed(frame)
    assert layout is wire.HIL_STATE
    s = wire.state_from_hil_state(v, LTP)
    return (float(v[0]), s.t, *s.position, *s.velocity, *s.attitude, *s.rates,
            *wire.specific_force_from(v))  # fmt: skip


@settings(max_examples=400, deadline=None)
@given(st.floats(0.0, 1e6), state_x, force)
def test_a_state_frame_reads_as_the_decoder_reads_it(t, x, sf):
    """Every frame the plant sends, read by the kernel, gives the decoder's values bit for
    bit (or is left to it: outside the plane, or a float field not finite)."""
    frame = k.StateEncoder(LTP).encode(wire.new_mavlink(1, 1), t, np.asarray(x, float), sf)
    ours = read(frame)
    values = wire.Decoder(wire.new_mavlink(1, 1)).feed(frame)[0][1]
    geodetic = values[7] * 1e-7, values[8] * 1e-7, values[9] * 1e-3
    taken = wire.state_values_finite(values) and k.ltp_to_enu(LTP.packed, *geodetic)[0]
    assert (ours is not None) == taken
    if taken:
        assert ours == decoded(frame)


def test_the_reader_takes_what_the_decoder_takes_whole_and_leaves_the_rest():
    x = np.array([0.1, -0.2, 3.0, 0.4, -0.5, 0.6, 1.0, -2.0, 3.0, 0.5, -0.25, 0.125])
    mav = wire.new_mavlink(3, 1)
    frame = k.StateEncoder(LTP).encode(mav, 12.5, x, (0.0, 0.0, 0.0))  # zeros cut at the end
    assert frame[1] < wire.HIL_STATE.size and read(frame) == decoded(frame)
    signed = marked_signed(frame, wire.HIL_STATE)
    assert read(signed) == read(frame)  # the link has checked the signature
    corrupt = bytearray(frame)
    corrupt[20] ^= 0x01
    for other in (
        bytes(corrupt),  # its CRC fails
        frame + frame,  # two frames
        frame[:-1],  # cut short
        signed[:-1],
        k.StateEncoder(LTP, quaternion=True).encode(mav, 12.5, x, (0.0, 0.0, 0.0)),
        wire.encode_heartbeat(mav, 2, 0, 4),  # another message
        b"",
    ):
        assert read(other) is None
    nan = wire.HIL_STATE.pack(mav, (1, math.nan, *(0.0,) * 5, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    far = wire.HIL_STATE.pack(mav, (1, *(0.0,) * 6, 900_000_000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert read(nan) is None and read(far) is None


# --- the commands: HIL_ACTUATOR_CONTROLS both ways ---------------------------------------------

OMEGA_MAX = 1100.0
speed = st.one_of(st.floats(-2e3, 3e3), st.sampled_from([0.0, -0.0, OMEGA_MAX, math.nan, math.inf]))
command = st.tuples(
    st.integers(0, 2**53 - 1), st.tuples(speed, speed, speed, speed), st.booleans(), st.booleans()
)


def command_read(frame: bytes):
    out = np.full(k.COMMAND_SIZE, np.nan)
    return (
        k.command_values(out.tolist()) if k.read_actuator_controls(frame, OMEGA_MAX, out) else None
    )


def command_decoded(frame: bytes):
    """What the plant took before the kernel: the decoder's values, `actuator_command`'s."""
    ((layout, v, _),) = wire.Decoder(wire.new_mavlink(1, 1)).feed(frame)
    assert layout is wire.HIL_ACTUATOR_CONTROLS
    omega, armed = wire.actuator_command(v, OMEGA_MAX)
    return v[0], bool(v[1] & wire.LOCKSTEP), omega, armed


@settings(max_examples=400, deadline=None)
@given(command, st.integers(0, 255))
def test_a_command_frame_is_byte_identical_and_reads_as_the_decoder_reads_it(cmd, seq):
    """The controller's kernel writes `encode_actuator_controls`' bytes (the sequence
    number advanced alike, 255 wrapping to 0); the plant's kernel reads from them what the
    decoder and `actuator_command` read."""
    t_us, omega, armed, lockstep = cmd
    ours, theirs = wire.new_mavlink(4, 1), wire.new_mavlink(4, 1)
    ours.seq = theirs.seq = seq
    frame = k.CommandEncoder().encode(ours, t_us, omega, OMEGA_MAX, armed, lockstep)
    assert frame == wire.encode_actuator_controls(theirs, t_us, omega, OMEGA_MAX, armed, lockstep)
    assert ours.seq == theirs.seq == (seq + 1) % 256
    assert command_read(frame) == command_decoded(frame)


def test_the_command_reader_takes_what_the_decoder_takes_whole_and_leaves_the_rest():
    mav = wire.new_mavlink(4, 1)
    frame = k.CommandEncoder().encode(mav, 2_000, (500.0, 0.0, 700.0, 2e3), OMEGA_MAX, True, True)
    assert (
        command_read(frame)
        == command_decoded(frame)
        == (2_000, True, (500.0000149011612, 0.0, 699.999988079071, OMEGA_MAX), True)
    )
    no_mode = wire.HIL_ACTUATOR_CONTROLS.pack(mav, (7, 0, 0.5, *(0.0,) * 15, 0))  # zeros cut
    assert no_mode[1] < wire.HIL_ACTUATOR_CONTROLS.size
    assert command_read(no_mode) == command_decoded(no_mode) == (7, False, (0.0,) * 4, False)
    signed = marked_signed(frame, wire.HIL_ACTUATOR_CONTROLS)
    assert command_read(signed) == command_read(frame)  # the link has checked the signature
    corrupt = bytearray(frame)
    corrupt[30] ^= 0x01
    late = wire.HIL_ACTUATOR_CONTROLS.pack(mav, (2**53, 0, *(0.0,) * 16, wire.HIL_ENABLED))
    x = np.zeros(12)
    for other in (
        bytes(corrupt),  # its CRC fails
        frame + frame,  # two frames
        frame[:-1],  # cut short
        signed[:-1],
        late,  # a stamp float64 cannot hold exactly
        k.StateEncoder(LTP).encode(mav, 12.5, x, (0.0, 0.0, 0.0)),  # another message
        wire.encode_heartbeat(mav, 2, 0, 4),
        b"",
    ):
        assert command_read(other) is None
    assert command_decoded(late)[0] == 2**53  # left to the decoder, which reads it exactly
