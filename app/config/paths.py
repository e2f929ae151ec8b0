"""Where the repository's own folders are: one place, so that every module finds them alike."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROBOT_MODELS_DIR = ROOT / "robot_models"
SCENARIOS_DIR = ROOT / "scenarios"
STATIC_DIR = ROOT / "static"
