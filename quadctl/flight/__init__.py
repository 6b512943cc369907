"""The flight computer: what runs on the vehicle between the links and the control law.

computer (states in, motor commands out), references (commands → the reference, switched
without a jump), modes (the flight state machine), mission, estimator (quantised
measurements → smooth state, and the accelerometer check), predictor (the state when a
command will act), link_clock (the plant's clock and the link's health, seen through the
link), gcs/ (the ground station's services), and the `quadctl controller` process: daemon
(its loop), intake (the plant link → a verdict per state), outbox (zenoh, events,
notices, GCS telemetry, heartbeats, link status).
"""
