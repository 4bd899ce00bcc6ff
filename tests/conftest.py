from __future__ import annotations

import pytest

from tests.factories import FIXTURES


@pytest.fixture
def fixtures_dir():
    if not FIXTURES.is_dir():
        pytest.skip(f"real fixtures not available: {FIXTURES} is absent (it ships with the project's shared/ folder)")
    return FIXTURES
