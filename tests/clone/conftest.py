"""Fixtures of the clone tests."""

from __future__ import annotations

import pytest
from rig_geometry import Rig


@pytest.fixture
def rig(tmp_path):
    return Rig(tmp_path)
