"""The ground station's side of the controller (SPEC §7): MAVLink microservices —
commands, missions, parameters, offboard setpoints — and the telemetry a GCS expects.

`server.GcsServer` answers one GCS link; `missions`, `params`, `offboard` and `telemetry`
are its parts. Messages in, frames out: the controller daemon moves the bytes.
"""

from quadctl.flight.gcs.params import ParamError, ParameterStore
from quadctl.flight.gcs.server import GcsServer

__all__ = ["GcsServer", "ParamError", "ParameterStore"]
