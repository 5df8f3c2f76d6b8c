from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "configs" / "scenarios"

# Property tests are seeded through the database being off and derandomised runs in CI.
settings.register_profile("default", deadline=None, derandomize=True, database=None)
settings.load_profile("default")


@pytest.fixture
def scenario_path():
    def path(name: str) -> Path:
        return SCENARIOS / f"{name}.toml"

    return path
