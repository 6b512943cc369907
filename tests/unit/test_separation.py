"""The separation monitor alone (quadctl.fleet.separation) and its wire payloads."""

from __future__ import annotations

import pytest

from bridge import schemas
from quadctl.fleet.separation import PlanSamples, SeparationMonitor, sample_plan
from quadctl.state import ZERO3, Reference
from quadctl.trajectory import Helix, Hover, setpoint_trajectory


def test_nearest_and_crossings_said_once_until_clear():
    m = SeparationMonitor("uav1", 1.0)
    assert m.nearest((0, 0, 0)) is None
    m.observe("uav2", (3.0, 0.0, 0.0))
    m.observe("uav3", (0.0, 5.0, 0.0))
    m.observe("uav1", (0.0, 0.0, 0.0))  # its own state: ignored
    assert m.nearest((0, 0, 0)) == ("uav2", 3.0)
    assert m.crossings((0, 0, 0)) == []
    m.observe("uav2", (0.5, 0.0, 0.0))
    assert m.crossings((0, 0, 0)) == [("uav2", 0.5)]
    assert m.crossings((0, 0, 0)) == []  # said once
    m.observe("uav2", (1.2, 0.0, 0.0))
    assert m.crossings((0, 0, 0)) == []  # not clear yet (1.5 m), not close either
    m.observe("uav2", (0.9, 0.0, 0.0))
    assert m.crossings((0, 0, 0)) == []  # never left: not said again
    m.observe("uav2", (2.0, 0.0, 0.0))
    m.crossings((0, 0, 0))
    m.observe("uav2", (0.2, 0.0, 0.0))
    assert m.crossings((0, 0, 0)) == [("uav2", 0.2)]
    m.forget("uav2")
    assert m.nearest((0, 0, 0)) == ("uav3", 5.0)


def test_a_plan_through_another_vehicles_plan_is_refused_with_its_name_and_time():
    m = SeparationMonitor("uav1", 1.0)
    m.plan("uav2", sample_plan(Hover((5.0, 0.0, 2.0)), 10.0))  # uav2 holds at (5, 0, 2)
    start = Reference((0.0, 0.0, 2.0), ZERO3, ZERO3, 0.0)
    through = setpoint_trajectory(start, 10.0, (10.0, 0.0, 2.0), 0.0, max_speed=2.0)
    error = m.conflict_error(through, 10.0)
    assert error is not None and "uav2" in error
    t = float(error.split("t = ")[1].split(" s")[0])
    x = through.sample(t).position[0]
    assert 4.0 < x < 5.0  # the first sample within 1 m of uav2, on the way there
    beside = setpoint_trajectory(start, 10.0, (10.0, 3.0, 2.0), 0.0, max_speed=2.0)
    assert m.conflict_error(beside, 10.0) is None  # never within 1 m
    later = setpoint_trajectory(start, 10.0, (0.0, 0.0, 5.0), 0.0)
    assert m.conflict(sample_plan(later, 10.0)) is None


def test_plans_are_compared_at_the_same_time():
    """Two vehicles crossing the same point at different times do not conflict."""
    m = SeparationMonitor("uav1", 1.0)
    m.plan("uav2", [(0.0, 0.0, 0.0, 2.0), (1.0, 5.0, 0.0, 2.0), (2.0, 10.0, 0.0, 2.0)])
    assert m.conflict([(0.0, 10.0, 0.0, 2.0), (2.0, 0.0, 0.0, 2.0)]) is None
    assert m.conflict([(1.0, 5.0, 0.5, 2.0)])[0] == "uav2"


class _Counted:
    """A trajectory that counts the times it is sampled."""

    def __init__(self, inner):
        self.inner, self.calls = inner, 0

    def sample(self, t):
        self.calls += 1
        return self.inner.sample(t)


def test_a_republished_plan_samples_each_point_once_on_its_grid():
    helix = _Counted(Helix(0.0))
    plan = PlanSamples(helix, 2.0)
    assert plan.window(2.0) == sample_plan(Helix(0.0), 2.0)  # the first: as sampled afresh
    assert helix.calls == 81
    later = plan.window(3.1)  # a second on: from the sample at or before it, 20 s ahead
    assert later[0] == sample_plan(Helix(0.0), 3.0)[0] and later[-1][0] == pytest.approx(23.0)
    assert later == sample_plan(Helix(0.0), 3.0)
    assert helix.calls == 81 + 4  # only the samples beyond the first window's end
    assert schemas.encode_plan(later) == schemas.encode_plan(sample_plan(Helix(0.0), 3.0))


def test_plan_payload_is_rounded_json_and_refuses_non_finite():
    payload = schemas.encode_plan([(0.123456, 1.0, -2.00004, 3e-7)])
    assert payload == b'{"samples":[[0.1235,1.0,-2.0,0.0]]}'
    with pytest.raises(ValueError):
        schemas.encode_plan([(0.0, float("nan"), 0.0, 0.0)])


def test_plan_payload_round_trip_and_refusals():
    samples = sample_plan(Helix(0.0), 0.0)
    assert len(samples) == 81 and samples[-1][0] == pytest.approx(20.0)
    back = schemas.decode_plan(schemas.encode_plan(samples))
    assert back[3] == pytest.approx(samples[3], abs=1e-4)
    for bad in (b"[]", b'{"samples": [[1, 2, 3]]}', b'{"samples": [[1, 2, 3, "x"]]}'):
        with pytest.raises(schemas.SchemaError):
            schemas.decode_plan(bad)
    assert schemas.vehicle_of("quadctl/uav7/plan") == "uav7"


def test_monitors_sharing_one_table_each_see_the_others_but_not_themselves():
    """A fleet process's monitors read one position table (`FleetWatch` shares the first
    monitor's): a state is stored once, and each monitor skips its own vehicle."""
    a, b, c = (SeparationMonitor(name, 1.0) for name in ("uav1", "uav2", "uav3"))
    b.positions = c.positions = a.positions
    for name, x in (("uav1", 0.0), ("uav2", 0.5), ("uav3", 3.0)):
        a.positions.observe(name, (x, 0.0, 0.0))
    assert a.nearest((0.0, 0.0, 0.0)) == ("uav2", 0.5)
    assert b.nearest((0.5, 0.0, 0.0)) == ("uav1", 0.5)
    assert c.nearest((3.0, 0.0, 0.0)) == ("uav2", 2.5)
    assert a.crossings((0.0, 0.0, 0.0)) == [("uav2", 0.5)]
    assert b.crossings((0.5, 0.0, 0.0)) == [("uav1", 0.5)]  # its own crossings, apart
    a.positions.observe("uav2", (float("nan"), 0.0, 0.0))  # not finite: not taken
    assert a.nearest((0.0, 0.0, 0.0)) == ("uav2", 0.5)
