"""Controller settings: the gains and safety distances a scenario or the UI sets, in SI units."""

from __future__ import annotations

from dataclasses import dataclass

from app.config.errors import ConfigError

MODES = ("base_orientation", "visual_servoing", "reorient")
CONTROLLERS = ("hierarchy", "placo")
CORES = ("compiled", "python")  # the hierarchy's step: app.control._core (C++), or the Python reference


@dataclass(frozen=True)
class ControllerSettings:
    """Gains in SI (1/s), distances in m. `xi` is the damper gain of eq. 5 (dimensionless, per step)."""

    dt: float = 0.01
    lambda_: float = 1.0  # visual servoing gain
    k_posture: float = 1.0
    k_orientation: float = 2.5  # 1/s: the one-shot finish of a large turn within the gaits' 8 s (docs/reorientation.md)
    eps: float = 1e-3  # level-2 regularization on ||v||^2
    mu: float = 0.05  # level-1 weight on ||v_j - v_prev,j||^2 (against step-to-step reversals)
    mu_posture: float = 5.0  # level-2 weight on ||v_j - v_prev,j||^2 (the posture level's, likewise)
    eps_primary: float = 1e-4  # level-1 damping: damped least squares, no chattering near singularities
    d_s: float = 0.03  # safety distance between capsules
    d_activation: float = 0.15  # pairs closer than this get a damper row
    xi: float = 0.5
    brake_fraction: float = 0.25  # share of a pair's joint-acceleration capability its damper may claim
    solver: str = "daqp"
    core: str = "compiled"  # CORES; applies to the "hierarchy" controller


def is_orientation(mode: str) -> bool:
    """The modes whose target is a base orientation."""
    return mode in ("base_orientation", "reorient")


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ConfigError("mode", f"unknown mode {mode!r} (known: {', '.join(MODES)})")
    return mode
