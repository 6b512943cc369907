"""The flight computer: what runs on the vehicle between the links and the control law.

computer (states in, motor commands out), references (commands → the reference, switched
without a jump), estimator (quantised measurements → smooth state, and the accelerometer
check), predictor (the state when a command will act), link_clock (the plant's clock and
the link's health, seen through the link), daemon (the `quadctl controller` process wiring
MAVLink and zenoh to the computer).
"""
