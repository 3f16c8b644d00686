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


@pytest.fixture(scope="session")
def junction(spec: ScenarioSpec, network_dir: Path):
    """The default network's map (built once with netconvert)."""
    from leftturn.scenario.build import ensure_network
    from leftturn.scenario.geometry import read_junction_map

    return read_junction_map(ensure_network(spec, network_dir).net, spec)
