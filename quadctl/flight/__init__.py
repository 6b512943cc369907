"""The flight computer: what runs on the vehicle between the links and the control law.

computer (state in, motor command out), references (commands → the reference, switched
without a jump), estimator (quantised measurements → smooth state), daemon (the
`quadctl controller` process wiring MAVLink and zenoh to the computer).
"""
