"""Shared fixtures: the shipped vehicle and gain sets."""

from __future__ import annotations

import pytest

from quadctl.params import load_gains, load_vehicle


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def tuned():
    return load_gains("tuned")
