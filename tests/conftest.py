"""Fixtures of the tests in tests/ (the suite's session hooks and the top's background place
and route: the checkout's conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def system():
    """The paper's manipulator system spec (tests of the manipulator)."""
    from firmware_model.spec.system import load_system

    return load_system()


@pytest.fixture(scope="module")
def scenario():
    """The built-in cuboid scenario of the manipulator."""
    from firmware_model.sim import trajectory

    return trajectory.load("manipulator")
