"""Fixtures every test module may use; shared helpers that are not fixtures live in tests/helpers/
(no test module imports another)."""

from __future__ import annotations

import copy

import pytest

# the helpers' asserts show their values on failure, as the test modules' do
pytest.register_assert_rewrite("tests.helpers", "tests.wire")

from tests.helpers.configs import BASE  # noqa: E402 - after the rewrite hook, so it applies to the helpers


@pytest.fixture()
def base() -> dict:
    """A fresh copy of config/ur5.yaml's data, to edit per test."""
    return copy.deepcopy(BASE)
