"""The arrays a law's kernel step reads and writes, by index constant, and the few lines
of Python that fill them from a `VehicleState` and a `Reference` and make a
`ControlOutput` of them: every law's kernels and shells share these layouts.

State vector (float64[STATE_VEC_SIZE]): X of the model (quadctl.model.dynamics, the same
order, so `state_vec[:12]` is X) and the time:

    X_ATT + 0..2    η = [φ, θ, ψ], rad             X_RATES + 0..2  ξ = [p, q, r], rad/s
    X_POS + 0..2    p, m                            X_VEL + 0..2    v, m/s
    X_T             t, s

Reference vector (float64[REF_VEC_SIZE]):

    R_POS + 0..2    p^d, m        R_VEL + 0..2    ṗ^d, m/s     R_ACC + 0..2    p̈^d, m/s²
    R_YAW           ψ^d, rad

Output (float64[OUT_SIZE]), the fields of `quadctl.state.ControlOutput` in order:

    O_OMEGA + 0..3   motor speeds, rad/s          O_THRUST        u_th, N
    O_TORQUE + 0..2  τ, N m                        O_ETA_D + 0..2  η^d, rad
    O_SATURATED      1.0 when a motor was at a limit, else 0.0
    O_SURFACE + 0..2     s_o of (29)               O_RATE_ERROR + 0..2   ξ^e of (6)
    O_D_OUTER + 0..2     Δf̂_o                      O_D_INNER + 0..2      Δf̂_I

A law's frame (float64, one per shell) holds the three and the law's own arrays end to
end, so that the shell's call into compiled code passes one array:

    [F_STATE: state_vec | F_REF: ref_vec | F_OUT: out | F_LAW: law_state | params]

`Frame` is that array with its views. `FramedLaw.step` (the shells' step) writes the
inputs with one `struct` call over the array's buffer, calls the law's frame kernel
through its compiled entry point (no type dispatch) and reads the output back with one
more `struct` call and the tuples the NamedTuple needs; `output_of` does the last for any
output array.
"""

from __future__ import annotations

import struct
import sys
from operator import itemgetter

import numpy as np

from quadctl.record import COLUMNS
from quadctl.state import ControlOutput, Reference, VehicleState

X_ATT = 0
X_RATES = 3
X_POS = 6
X_VEL = 9
X_T = 12
STATE_VEC_SIZE = 13

R_POS = 0
R_VEL = 3
R_ACC = 6
R_YAW = 9
REF_VEC_SIZE = 10

O_OMEGA = 0
O_THRUST = 4
O_TORQUE = 5
O_ETA_D = 8
O_SATURATED = 11
O_SURFACE = 12
O_RATE_ERROR = 15
O_D_OUTER = 18
O_D_INNER = 21
OUT_SIZE = 24

F_STATE = 0
F_REF = F_STATE + STATE_VEC_SIZE
F_OUT = F_REF + REF_VEC_SIZE
F_LAW = F_OUT + OUT_SIZE

# Where each column of a record row (quadctl.record.COLUMNS, in order) is in a law's frame
# after its step: the state it was given, the reference, and what it gave (O_SATURATED is
# the record's 0.0 or 1.0 already).
_COLUMNS_IN_FRAME = {
    "t": F_STATE + X_T, "position": F_STATE + X_POS, "position_d": F_REF + R_POS,
    "velocity": F_STATE + X_VEL, "velocity_d": F_REF + R_VEL, "attitude": F_STATE + X_ATT,
    "attitude_d": F_OUT + O_ETA_D, "rates": F_STATE + X_RATES, "thrust": F_OUT + O_THRUST,
    "torque": F_OUT + O_TORQUE, "omega": F_OUT + O_OMEGA, "saturated": F_OUT + O_SATURATED,
    "surface": F_OUT + O_SURFACE, "rate_error": F_OUT + O_RATE_ERROR,
    "disturbance_outer": F_OUT + O_D_OUTER, "disturbance_inner": F_OUT + O_D_INNER,
}  # fmt: skip
RECORD_IN_FRAME = np.concatenate(
    [np.arange(_COLUMNS_IN_FRAME[name], _COLUMNS_IN_FRAME[name] + n) for name, n in COLUMNS.items()]
)

_INPUTS = struct.Struct(f"={STATE_VEC_SIZE + REF_VEC_SIZE}d")  # state_vec, ref_vec
# The output's values, O_SATURATED read as a bool: its float64 is 1.0 or 0.0, and the byte
# holding the sign and high exponent bits is nonzero exactly for 1.0.
_high = "7x?" if sys.byteorder == "little" else "?7x"
_OUTPUT = struct.Struct(f"={O_SATURATED}d{_high}{OUT_SIZE - O_SATURATED - 1}d")
_pack = _INPUTS.pack_into
_unpack = _OUTPUT.unpack_from
_OUT_BYTES = F_OUT * 8
# an output's values → ControlOutput's fields, in one C call
_fields = itemgetter(slice(O_OMEGA, O_THRUST), O_THRUST, slice(O_TORQUE, O_ETA_D),
                     slice(O_ETA_D, O_SATURATED), O_SATURATED, slice(O_SURFACE, O_RATE_ERROR),
                     slice(O_RATE_ERROR, O_D_OUTER), slice(O_D_OUTER, O_D_INNER),
                     slice(O_D_INNER, OUT_SIZE))  # fmt: skip
_new = tuple.__new__


def floats3(v) -> tuple[float, float, float]:
    """Three floats of a sequence, as the kernels take a 3-vector."""
    return (float(v[0]), float(v[1]), float(v[2]))


def state_array(state: VehicleState) -> np.ndarray:
    """The state vector of `state` (a new array)."""
    return np.array((*state.attitude, *state.rates, *state.position, *state.velocity, state.t))


def ref_array(ref: Reference) -> np.ndarray:
    """The reference vector of `ref` (a new array)."""
    return np.array((*ref.position, *ref.velocity, *ref.acceleration, ref.yaw))


def output_of(out: np.ndarray) -> ControlOutput:
    """The ControlOutput of an output array (float64[OUT_SIZE], C-contiguous)."""
    return _new(ControlOutput, _fields(_unpack(out)))


def entry_point(kernel):
    """The compiled code of a kernel with one explicit signature, to call without numba's
    type dispatch (a shell always passes the same types); the kernel itself when it is
    not compiled (NUMBA_DISABLE_JIT=1)."""
    get = getattr(kernel, "get_overload", None)
    return kernel if get is None else get(kernel.signatures[0])


class Frame:
    """A law's frame: one float64 array [state_vec | ref_vec | out | law_state | params]
    and views of each part."""

    def __init__(self, law_state_size: int, params: np.ndarray):
        law_end = F_LAW + law_state_size
        self.array = np.zeros(law_end + params.size)
        self.state_vec = self.array[F_STATE:F_REF]
        self.ref_vec = self.array[F_REF:F_OUT]
        self.out = self.array[F_OUT:F_LAW]
        self.law_state = self.array[F_LAW:law_end]
        self.params = self.array[law_end:]
        self.params[:] = params
        self.buffer = memoryview(self.array)

    def load(self, state: VehicleState, ref: Reference) -> None:
        """state_vec and ref_vec from `state` and `ref`."""
        t, (p0, p1, p2), (v0, v1, v2), (a0, a1, a2), (w0, w1, w2) = state
        (pd0, pd1, pd2), (vd0, vd1, vd2), (ad0, ad1, ad2), yaw = ref
        _pack(self.buffer, 0, a0, a1, a2, w0, w1, w2, p0, p1, p2, v0, v1, v2, t,
              pd0, pd1, pd2, vd0, vd1, vd2, ad0, ad1, ad2, yaw)  # fmt: skip


class FramedLaw:
    """The Python side of a law whose step is one kernel on a `Frame`: `step` loads the
    state and reference into the frame, calls the kernel (its compiled entry point) and
    reads the ControlOutput back. The subclass sets its frame with `_use_frame`."""

    def _use_frame(self, frame: Frame, kernel) -> None:
        self.frame = frame
        self._array, self._buffer = frame.array, frame.buffer
        self._kernel = entry_point(kernel)

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        # Frame.load and output_of inline: a Python call costs a twentieth of the step
        t, (p0, p1, p2), (v0, v1, v2), (a0, a1, a2), (w0, w1, w2) = state
        (pd0, pd1, pd2), (vd0, vd1, vd2), (ad0, ad1, ad2), yaw = ref
        buffer = self._buffer
        _pack(buffer, 0, a0, a1, a2, w0, w1, w2, p0, p1, p2, v0, v1, v2, t,
              pd0, pd1, pd2, vd0, vd1, vd2, ad0, ad1, ad2, yaw)  # fmt: skip
        self._kernel(self._array)
        return _new(ControlOutput, _fields(_unpack(buffer, _OUT_BYTES)))
