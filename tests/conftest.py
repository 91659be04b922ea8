"""Shared fixtures."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    if not items:
        raise pytest.UsageError("no tests collected")
