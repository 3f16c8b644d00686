from __future__ import annotations

from pathlib import Path

import pytest

from leftturn.config import ScenarioSpec


@pytest.fixture(scope="session")
def spec() -> ScenarioSpec:
    return ScenarioSpec()


@pytest.fixture(scope="session")
def network_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Networks are cached here across the session's episodes."""
    return tmp_path_factory.mktemp("networks")
