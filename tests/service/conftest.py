"""Service test fixtures: a simulated autopilot on a free 127.0.0.1 UDP port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.fakes.autopilot import SimAutopilot
from tests.fakes.service import free_udp_port


@pytest.fixture
def fc() -> Iterator[SimAutopilot]:
    with SimAutopilot(free_udp_port()) as sim:
        yield sim
