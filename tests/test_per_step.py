"""Per-step controller parameters (xi, mu, mu_posture) follow the control period: the same decay per second."""

from __future__ import annotations

import pytest

from app.config.controller import ControllerSettings
from app.config.per_step import REFERENCE_DT, mu_at, per_step_at_dt, xi_at
from app.config.scenario import load_scenario
from tests.conftest import SCENARIOS


def test_at_the_reference_period_nothing_changes():
    s = load_scenario(SCENARIOS / "g1_yaw_90.toml").settings
    d = ControllerSettings()
    assert s.dt == REFERENCE_DT
    assert (s.xi, s.mu, s.mu_posture) == (d.xi, d.mu, d.mu_posture)


def test_the_scenario_settings_are_rescaled_with_dt():
    ref = load_scenario(SCENARIOS / "g1_yaw_90.toml", ["xi=0.5", "mu=0.05", "mu_posture=5.0"]).settings
    fast = load_scenario(SCENARIOS / "g1_yaw_90.toml", ["dt=0.001", "xi=0.5", "mu=0.05", "mu_posture=5.0"]).settings
    assert fast.dt == 0.001
    # ten steps of 1 ms keep the margin one step of 10 ms keeps: (1 - xi')^10 = 1 - xi
    assert (1.0 - fast.xi) ** 10 == pytest.approx(1.0 - ref.xi, rel=1e-12)
    assert fast.xi == pytest.approx(1.0 - 0.5 ** 0.1)
    # the velocity filter keeps the same share of v_prev per 10 ms: (mu'/(1+mu'))^10 = mu/(1+mu)
    for name in ("mu", "mu_posture"):
        m, m_ref = getattr(fast, name), getattr(ref, name)
        assert (m / (1.0 + m)) ** 10 == pytest.approx(m_ref / (1.0 + m_ref), rel=1e-12)
    assert fast.mu_posture == pytest.approx(10 * ref.mu_posture, rel=0.1)  # ~ mu dt_ref / dt for a large mu
    assert fast.k_orientation == ref.k_orientation and fast.eps == ref.eps  # rates in 1/s are not per step


def test_rescaling_round_trips_and_keeps_the_extremes():
    assert xi_at(xi_at(0.3, 0.002), 0.01 * 0.01 / 0.002) == pytest.approx(0.3)
    assert xi_at(1.0, 0.001) == 1.0 and mu_at(0.0, 0.001) == 0.0
    assert mu_at(0.05, 0.02) < 0.05 < mu_at(0.05, 0.005)
    s = per_step_at_dt(ControllerSettings(dt=0.001))
    assert 0.0 < s.xi < 0.5 and s.mu > 0.05 and s.mu_posture > 5.0


@pytest.mark.parametrize("name", ["g1_yaw_90", "g1_reorient_pitch_180"])
def test_scenarios_meet_their_bounds_at_1_khz(name, g1):
    from app.runner.run import ScenarioRunner
    from tests.test_scenarios import TASK_BOUNDS, check_hard_bounds

    scenario = load_scenario(SCENARIOS / f"{name}.toml", ["dt=0.001"])
    assert scenario.steps == round(1000 * scenario.duration_s) and scenario.settings.xi < 0.1
    s = ScenarioRunner(scenario, robot=g1).run().summary
    check_hard_bounds(s)
    key, bound = TASK_BOUNDS[name]
    assert s[key] < bound, f"{key} = {s[key]}"
    assert s["time_to_within_1_deg_s"] is not None and s["time_to_within_1_deg_s"] <= 8.0
