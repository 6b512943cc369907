"""The vehicle model, eqs. (1)–(5): rigid-body dynamics with the motor lag, RK4 with
substeps (`dynamics`), the ground plane (`ground`), the disturbances of the scenarios
(`disturbances`). Shared by the plant process, the predictor and the observer; it imports
nothing above `quadctl.state` and `quadctl.params`."""
