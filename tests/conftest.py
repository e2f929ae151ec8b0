"""Shared fixtures: robot models load once per session (URDF parsing is the slow part)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def g1() -> RobotModel:
    return RobotModel.load("g1")


@pytest.fixture(scope="session")
def g1_capsules(g1) -> CapsuleSet:
    return CapsuleSet(g1.model, g1.config.capsules, g1.config.pairs)
