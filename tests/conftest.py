"""Fixtures every test module may use; shared helpers that are not fixtures live in tests/helpers/
(no test module imports another)."""

from __future__ import annotations

import copy

import pytest

from tests.helpers.configs import BASE


@pytest.fixture()
def base() -> dict:
    """A fresh copy of config/ur5.yaml's data, to edit per test."""
    return copy.deepcopy(BASE)
