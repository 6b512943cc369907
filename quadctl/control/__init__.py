"""The control law of Almakhles (2019), section III: ISMC position loop, command filter,
BSMC attitude loop and the mixer, composed by `CascadedController`."""

from quadctl.control.cascade import CascadedController, ControlOutput

__all__ = ["CascadedController", "ControlOutput"]
