"""The control law of Almakhles (2019), section III: ISMC position loop, command filter,
BSMC attitude loop and the mixer, composed by `CascadedController`."""

from quadctl.control.cascade import CascadedController

__all__ = ["CascadedController"]
