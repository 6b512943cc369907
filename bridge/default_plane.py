"""The default home's local tangent plane (`bridge.frames.LocalTangentPlane`, radius 250 m),
fitted once and kept: every machine then converts the default plane's positions bit for
bit alike. A fit made at start-up is not: pymap3d's trigonometry runs in numpy, whose
AVX-512 paths give other last bits than its baseline ones (measured: 50 of the 60
coefficients differ, by up to 2e-14 of their column's largest), and a lockstep flight
through HIL_STATE amplifies them to 2.5e-7 m in 10 s, past the golden fixtures' 1e-9 m.

These numbers are that fit on numpy's baseline paths (`NPY_DISABLE_CPU_FEATURES` naming
the AVX-512 features), the machine the golden fixtures were recorded on agreeing with
them bit for bit. `tests/unit/test_frames.py` checks them against a fit made now.
"""

RADIUS_M = 250.0
GEO_SPAN = (0.0022485985122386865, 0.0033117257290076196, 250.00979528398113)
TO_GEO = (
    (
        1.8198506520001766e-15,
        2.7554954869454997e-16,
        0.002248462002548429,
        1.5831126557244724e-12,
        -4.782678355404406e-08,
        -4.430396784113078e-10,
        -2.0499659778877062e-17,
        3.182675478919058e-16,
        -1.0934178909516312e-16,
        -8.823653971010408e-08,
    ),
    (
        -2.0064379728090887e-16,
        0.003311455285681539,
        5.5077470362263625e-17,
        2.846030702774449e-17,
        7.806255641895632e-18,
        9.324138683375338e-18,
        9.107298248878237e-18,
        1.4087519102414502e-07,
        -1.2955162523786354e-07,
        -1.702197410802242e-17,
    ),
    (
        -3.14450745615871e-10,
        -1.7514858487166496e-11,
        -7.754650255265005e-10,
        249.99999984014687,
        0.004890282939344256,
        0.004905383176330401,
        -4.66952934652376e-11,
        2.57447396412045e-11,
        -2.268762955282e-11,
        -9.317968618915984e-11,
    ),
)
TO_ENU = (
    (
        1.5226393885725235e-11,
        -4.032472868263707e-12,
        250.02041721554403,
        -2.053854755371398e-12,
        -8.613699386748553e-13,
        -5.05685482134536e-13,
        -7.623183920314345e-13,
        -0.01063695848104662,
        1.40060120406777e-12,
        0.00978174781176707,
    ),
    (
        -1.9036292499043353e-10,
        250.0151778692692,
        -3.052126373338916e-11,
        8.671743308933527e-08,
        4.926627624968205e-05,
        0.00531859060890838,
        -1.1624479157035239e-11,
        -3.510626649810149e-11,
        0.00981174623849344,
        1.2489821423916401e-11,
    ),
    (
        3.0310977874248716e-10,
        8.577112638476313e-08,
        1.745092959711934e-11,
        250.00979512397663,
        -0.004905978811349586,
        -0.004891081722894357,
        5.962265897631406e-11,
        -2.5722597257002776e-11,
        8.967828251050983e-11,
        2.2367386836915707e-11,
    ),
)
