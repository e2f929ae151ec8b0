"""The run summary figures (app/runner/metrics.py) on hand-built arrays whose right answer is known in advance."""

from __future__ import annotations

import numpy as np
import pytest

from app.runner.metrics import limit_violations, velocity_reversals_per_s

DT = 0.01


# --- velocity_reversals_per_s ------------------------------------------------------------------------------------
def test_a_joint_alternating_every_step_reverses_about_100_times_per_second():
    n_steps = 200
    v = np.zeros((n_steps, 3))
    v[:, 1] = np.where(np.arange(n_steps) % 2 == 0, 0.1, -0.1)
    # 199 sign changes over 200 steps of 0.01 s = 2 s
    assert velocity_reversals_per_s(v, DT) == pytest.approx(199 / 2.0)
    assert velocity_reversals_per_s(v, DT) == pytest.approx(100.0, rel=0.01)


def test_a_slow_sine_reverses_twice_per_period():
    t = np.arange(200) * DT  # 2 s
    f = 1.0
    phase = 0.3  # no sample falls on a zero
    v = 0.5 * np.sin(2 * np.pi * f * t + phase)[:, None]
    # zeros of sin(2 pi f t + phase) in [0, 2): t = (k pi - phase) / (2 pi f), k = 1..4
    zeros = [(k * np.pi - phase) / (2 * np.pi * f) for k in range(1, 10)]
    n_zeros = sum(1 for z in zeros if 0.0 <= z < t[-1])
    assert n_zeros == 4
    assert velocity_reversals_per_s(v, DT) == pytest.approx(n_zeros / (len(t) * DT))


def test_a_near_zero_sample_neither_counts_nor_breaks_a_reversal():
    # +0.1, 0.0005, -0.1: the middle value is under 1e-3 rad/s; +0.1 -> -0.1 is still one reversal
    v = np.array([[0.1], [0.0005], [-0.1]])
    assert velocity_reversals_per_s(v, DT) == pytest.approx(1 / (3 * DT))
    # a small value of the other sign in between is no reversal at all
    v = np.array([[0.1], [-0.0005], [0.1]])
    assert velocity_reversals_per_s(v, DT) == 0.0
    # a slow joint dithering around zero never reverses
    v = np.array([[0.0009], [-0.0009], [0.0009], [-0.0009], [0.0]])
    assert velocity_reversals_per_s(v, DT) == 0.0
    # several tiny values in a row do not break it either: +, tiny x3, - , tiny, + -> 2 reversals
    v = np.array([[0.2], [0.0001], [-0.0002], [0.0], [-0.3], [0.0004], [0.5]])
    assert velocity_reversals_per_s(v, DT) == pytest.approx(2 / (7 * DT))


def test_the_worst_joint_is_reported():
    n_steps = 100
    v = np.zeros((n_steps, 4))
    k = np.arange(n_steps)
    v[:, 0] = 0.5  # never reverses
    v[:, 1] = np.where((k // 10) % 2 == 0, 0.3, -0.3)  # reverses every 10 steps: 9 times
    v[:, 2] = np.where((k // 4) % 2 == 0, 0.2, -0.2)  # every 4 steps: 24 times
    v[:, 3] = np.where((k // 25) % 2 == 0, 0.2, -0.2)  # every 25 steps: 3 times
    expected = max(int(np.sum(np.sign(v[1:, j]) != np.sign(v[:-1, j]))) for j in range(4))
    assert expected == 24
    assert velocity_reversals_per_s(v, DT) == pytest.approx(24 / (n_steps * DT))
    # the worst joint wins wherever it is
    assert velocity_reversals_per_s(v[:, ::-1], DT) == pytest.approx(24 / (n_steps * DT))


def test_fewer_than_two_samples_have_no_reversals():
    assert velocity_reversals_per_s(np.zeros((0, 3)), DT) == 0.0
    assert velocity_reversals_per_s(np.array([[0.5, -0.5]]), DT) == 0.0


# --- limit_violations --------------------------------------------------------------------------------------------
def rest_trajectory(g1, n_steps):
    q = np.tile(g1.q_d, (n_steps, 1))
    v = np.zeros((n_steps, g1.nv))
    return q, v


def test_nominal_posture_at_rest_violates_nothing(g1):
    q, v = rest_trajectory(g1, 10)
    assert limit_violations(g1, q, v, DT) == {
        "joint_limit_violations": 0,
        "velocity_limit_violations": 0,
        "acceleration_limit_violations": 0,
    }


def test_position_beyond_a_limit_counts_past_the_tolerance_only(g1):
    lim = g1.limits
    q, v = rest_trajectory(g1, 5)
    q[1, 7 + 0] = lim.q_upper[0] + 2e-6  # counts
    q[2, 7 + 3] = lim.q_upper[3] + 5e-7  # within tolerance
    q[3, 7 + 4] = lim.q_lower[4] - 2e-6  # counts
    q[3, 7 + 5] = lim.q_lower[5] - 5e-7  # within tolerance
    q[4, 7 + 6] = lim.q_upper[6]  # on the limit
    out = limit_violations(g1, q, v, DT)
    assert out["joint_limit_violations"] == 2
    assert out["velocity_limit_violations"] == 0
    assert out["acceleration_limit_violations"] == 0


def test_the_base_configuration_is_not_a_joint(g1):
    q, v = rest_trajectory(g1, 3)
    q[:, :3] = 100.0  # far away, still no joint beyond its limit
    out = limit_violations(g1, q, v, DT)
    assert out["joint_limit_violations"] == 0


def test_velocity_over_v_max_counts(g1):
    lim = g1.limits
    n_steps = 40
    q, v = rest_trajectory(g1, n_steps)
    a_step = lim.a_max * DT
    # ramp joints 2 and 7 up within the acceleration limit, joint 2 to just over v_max, joint 7 to exactly v_max
    ramp = np.minimum(np.arange(1, n_steps + 1)[:, None] * 0.9 * a_step[[2, 7]], [lim.v_max[2] + 1e-3, lim.v_max[7]])
    v[:, 6 + 2] = ramp[:, 0]
    v[:, 6 + 7] = -ramp[:, 1]
    over = int(np.sum(np.abs(v[:, 6 + 2]) > lim.v_max[2]))
    assert over > 0
    out = limit_violations(g1, q, v, DT)
    assert out["velocity_limit_violations"] == over
    assert out["acceleration_limit_violations"] == 0
    assert out["joint_limit_violations"] == 0


def test_an_acceleration_step_counts_past_a_max_dt_only(g1):
    lim = g1.limits
    a_step = lim.a_max * DT  # 0.1 rad/s per step
    q, v = rest_trajectory(g1, 4)
    # joint 0: from rest to exactly a_max dt, then a step of a_max dt + 2e-6 (counts), then exactly a_max dt back
    v[:, 6 + 0] = [a_step[0], 2 * a_step[0] + 2e-6, a_step[0] + 2e-6, a_step[0] + 2e-6]
    # joint 1: steps of a_max dt + 5e-7 (within tolerance) up and down
    v[:, 6 + 1] = [0.0, a_step[1] + 5e-7, 0.0, -a_step[1] - 5e-7]
    # joint 2: held still at rest
    out = limit_violations(g1, q, v, DT)
    assert out["acceleration_limit_violations"] == 1
    assert out["velocity_limit_violations"] == 0


def test_the_first_samples_acceleration_is_from_rest(g1):
    lim = g1.limits
    a_step = lim.a_max * DT
    q, v = rest_trajectory(g1, 3)
    v[:, 6 + 0] = 1.5 * a_step[0]  # starts moving at once: a jump from rest, then constant
    v[:, 6 + 1] = a_step[1]  # starts at exactly a_max dt: allowed
    v[:, 6 + 2] = -1.5 * a_step[2]  # the other way, also from rest
    out = limit_violations(g1, q, v, DT)
    assert out["acceleration_limit_violations"] == 2


def test_counts_are_per_step_and_joint(g1):
    """A random trajectory, each count computed here sample by sample from the definitions."""
    lim = g1.limits
    rng = np.random.default_rng(3)
    n_steps = 50
    q, v = rest_trajectory(g1, n_steps)
    q[:, 7:] = rng.uniform(lim.q_lower - 0.05, lim.q_upper + 0.05, (n_steps, g1.n))
    v[:, 6:] = rng.uniform(-1.0, 1.0, (n_steps, g1.n)) * 2.2
    v[:, :6] = rng.uniform(-9.0, 9.0, (n_steps, 6))  # the base has no joint limits
    joint = vel = acc = 0
    prev = [0.0] * g1.n
    for k in range(n_steps):
        for i in range(g1.n):
            qi, vi = float(q[k, 7 + i]), float(v[k, 6 + i])
            joint += qi > lim.q_upper[i] + 1e-6 or qi < lim.q_lower[i] - 1e-6
            vel += abs(vi) > lim.v_max[i] + 1e-6
            acc += abs(vi - prev[i]) > lim.a_max[i] * DT + 1e-6
            prev[i] = vi
    assert joint > 0 and vel > 0 and acc > 0
    assert limit_violations(g1, q, v, DT) == {
        "joint_limit_violations": joint,
        "velocity_limit_violations": vel,
        "acceleration_limit_violations": acc,
    }
