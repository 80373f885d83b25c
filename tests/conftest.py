"""Shared test fixtures: paths to the project's shared specs and real data."""

from __future__ import annotations

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The shared folder lies beside the project's root (../shared), in development and in CI.
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> pathlib.Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared folder not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def spec_dir(shared_dir: pathlib.Path) -> pathlib.Path:
    return shared_dir / "spec"


@pytest.fixture(scope="session")
def data_dir(shared_dir: pathlib.Path) -> pathlib.Path:
    path = shared_dir / "data"
    if not path.is_dir():
        pytest.skip(f"real data folder not found at {path}")
    return path
