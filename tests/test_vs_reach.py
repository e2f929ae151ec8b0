"""The least feature error any configuration reaches (app/bench/vs_reach.py): the paper's 90 deg about the optical
axis cannot be reached on G1, by any planner, since the camera's axis passes 0.56 m from the centre of mass."""

from __future__ import annotations

from app.bench.vs_reach import best_feature_error
from app.config.paths import SCENARIOS_DIR


def test_a_target_seen_from_the_start_is_reached_at_the_start(tmp_path):
    path = tmp_path / "same.toml"
    path.write_text('robot = "g1"\nmode = "visual_servoing"\nduration_s = 1.0\n[board]\ndistance_m = 1.0\n'
                    "[target]\ndesired_camera_rpy_deg = [0.0, 0.0, 0.0]\n")
    out = best_feature_error(str(path), starts=1)
    assert out["start_error"] == 0.0 and out["best_error"] < 1e-12


def test_ninety_degrees_about_the_optical_axis_is_out_of_reach_of_any_configuration():
    out = best_feature_error(str(SCENARIOS_DIR / "g1_vs_optical_axis_90.toml"), starts=1)
    assert abs(out["start_error"] - 0.6) < 1e-9
    assert 0.02 < out["best_error"] < 0.033, out  # today's controller stops at 0.033: no configuration does 1e-3
    assert abs(out["camera_axis_to_com_m"] - 0.56) < 0.01
