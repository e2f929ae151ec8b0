"""Controller parameters that act per control step, rescaled with the control period.

`xi` (the dampers' and joint limits' share of the remaining margin closed per step, eq. 5) and `mu`,
`mu_posture` (the weights on `||v_j - v_prev,j||^2`, a low-pass on the joint velocities) mean "per step". A
scenario gives them per step of `REFERENCE_DT` (0.01 s, the period they were tuned at); the scenario's
`ControllerSettings` carries them per step of its own `dt`, so that a run at 1 kHz approaches a limit and filters
its velocities at the same rate per second as one at 100 Hz.

Each is a per-step retention `rho` in (0, 1): the margin kept, `rho = 1 - xi`; the previous velocity kept by the
filter `v_k = (v* + mu v_k-1) / (1 + mu)`, `rho = mu / (1 + mu)`. The same retention per second at `dt`:
`rho(dt) = rho_ref ** (dt / REFERENCE_DT)`. At `dt = REFERENCE_DT` nothing changes.
"""

from __future__ import annotations

import dataclasses

from app.config.controller import ControllerSettings

REFERENCE_DT = 0.01  # s: the period at which a scenario's per-step parameters are given


def retention_at(rho: float, dt: float) -> float:
    """`rho ** (dt / REFERENCE_DT)`: a per-step retention at `REFERENCE_DT` as the same decay per second at `dt`."""
    return rho ** (dt / REFERENCE_DT)


def xi_at(xi: float, dt: float) -> float:
    """`1 - (1 - xi) ** (dt / REFERENCE_DT)`: the damper gain per step of `dt`."""
    return 1.0 - retention_at(1.0 - xi, dt)


def mu_at(mu: float, dt: float) -> float:
    """`rho / (1 - rho)` with `rho = retention_at(mu / (1 + mu), dt)`: the velocity-change weight per step of `dt`
    (about `mu REFERENCE_DT / dt` for a large `mu`)."""
    if mu <= 0.0:
        return 0.0
    rho = retention_at(mu / (1.0 + mu), dt)
    return rho / (1.0 - rho)


def per_step_at_dt(settings: ControllerSettings) -> ControllerSettings:
    """Settings whose `xi`, `mu`, `mu_posture` are given per `REFERENCE_DT` step, carried to `settings.dt`."""
    dt = settings.dt
    if dt == REFERENCE_DT:  # exactly as given (mu_at would round-trip through rho in floating point)
        return settings
    return dataclasses.replace(settings, xi=xi_at(settings.xi, dt), mu=mu_at(settings.mu, dt),
                               mu_posture=mu_at(settings.mu_posture, dt))
