"""The head camera as a sensor: MuJoCo's images of the board, the marker detector, and visual servoing on them.

- rendered marker centroids are the geometric projection of the board's corners (to a fraction of a pixel);
- an occluded marker is reported lost, by name, and the controller holds still until it is back;
- visual servoing closes the loop on the images at the camera's own rate;
- the detector recovers sub-pixel disc centres from a synthetic image and rejects a disc cut by the border.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner
from app.sim.camera_render import HeadCameraRenderer
from app.sim.world import BoardWorld
from app.vision.markers import NAMES, coverage, detect_markers
from tests.conftest import SCENARIOS

VS = SCENARIOS / "g1_vs_pan25_tilt10.toml"
DISTANCE, SIZE = 1.5, 0.3  # the board of g1_vs_pan25_tilt10
MARKER_RADIUS = 0.1 * SIZE  # the scenario default


@pytest.fixture(scope="module")
def world(g1) -> BoardWorld:
    return BoardWorld(g1, DISTANCE, SIZE, g1.q_d)


@pytest.fixture(scope="module")
def renderer(g1, world):
    r = HeadCameraRenderer(g1, world, MARKER_RADIUS)
    yield r
    r.close()


def perturbed(robot, seed: int) -> np.ndarray:
    """`q_d` with every joint moved by up to 0.08 rad, the base turned by up to 0.15 rad and moved by 5 cm."""
    rng = np.random.default_rng(seed)
    q = robot.q_d.copy()
    q[7:] = np.clip(q[7:] + rng.uniform(-0.08, 0.08, robot.n), robot.limits.q_lower, robot.limits.q_upper)
    R = pin.Quaternion(q[3:7]).matrix() @ pin.exp3(rng.uniform(-0.15, 0.15, 3))
    q[3:7] = pin.Quaternion(R).coeffs()
    q[:3] += rng.uniform(-0.05, 0.05, 3)
    return q


# --- rendered against projected -------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [None, 1, 2, 3, 4, 5])
def test_rendered_centroids_are_the_projected_corners(g1, world, renderer, seed):
    q = g1.q_d.copy() if seed is None else perturbed(g1, seed)
    renderer.occlude(None)
    rgb, depth = renderer.render(q)
    cam = g1.camera
    assert rgb.shape == (cam.height_px, cam.width_px, 3) and rgb.dtype == np.uint8
    assert depth.shape == (cam.height_px, cam.width_px)
    detection = detect_markers(rgb, depth, cam)
    projected = world.features(q)
    assert projected.all_visible
    assert detection.features.all_visible, detection.message
    assert detection.lost == () and detection.message == ""
    uv_rendered = cam.to_pixels(detection.features.s)
    uv_projected = cam.to_pixels(projected.s)
    np.testing.assert_array_less(np.linalg.norm(uv_rendered - uv_projected, axis=1), 0.3)
    np.testing.assert_array_less(np.abs(detection.features.Z - projected.Z), 0.01)
    if seed is not None:  # the perturbation moved the image: the agreement is not that of two fixed images
        uv_start = cam.to_pixels(world.features(g1.q_d).s)
        assert np.max(np.linalg.norm(uv_projected - uv_start, axis=1)) > 5.0


def test_rendered_image_is_the_board_on_grey(g1, renderer):
    """Each disc's hue is pure (the detector relies on it) and covers about pi r^2 in the image."""
    renderer.occlude(None)
    rgb, depth = renderer.render(g1.q_d)
    alpha = coverage(rgb)
    detection = detect_markers(rgb, depth, g1.camera)
    for k in range(4):
        assert alpha[k].max() > 0.99, NAMES[k]
        r_px = g1.camera.fx * MARKER_RADIUS / detection.features.Z[k]
        assert detection.area_px[k] == pytest.approx(np.pi * r_px**2, rel=0.1), NAMES[k]
    cx, cy = int(g1.camera.cx), int(g1.camera.cy)  # the board's centre, between the discs: a neutral plate
    centre = rgb[cy - 2:cy + 2, cx - 2:cx + 2].astype(int)
    assert np.ptp(centre) <= 2 and centre.mean() > 50  # lit, and grey (its level does not matter to the detector)
    assert np.all(np.abs(alpha[:, cy - 2:cy + 2, cx - 2:cx + 2]) < 0.01)


@pytest.mark.parametrize("marker", range(4))
def test_occluding_a_marker_hides_exactly_that_marker(g1, renderer, marker):
    try:
        renderer.occlude(marker)
        assert renderer.occluded == marker
        detection = detect_markers(*renderer.render(g1.q_d), g1.camera)
    finally:
        renderer.occlude(None)
    expected = np.arange(4) != marker
    np.testing.assert_array_equal(detection.features.visible, expected)
    assert NAMES[marker] in detection.message
    assert all(NAMES[k] not in detection.message for k in range(4) if k != marker)
    assert len(detection.lost) == 1 and detection.lost[0].startswith(NAMES[marker])
    # moved back behind the board, it hides nothing
    assert detect_markers(*renderer.render(g1.q_d), g1.camera).features.all_visible


# --- visual servoing on rendered images ----------------------------------------------------------------------------


def test_rendered_visual_servoing_converges(g1):
    scenario = load_scenario(VS, ['features="rendered"'])
    assert scenario.duration_s == 15.0 and scenario.camera_hz == 15.0
    result = ScenarioRunner(scenario, robot=g1).run()
    s = result.summary
    assert s["features"] == "rendered"
    assert s["final_feature_error"] < 2e-3
    assert s["final_feature_error_projected"] < 2e-3
    assert s["final_feature_error"] < 1e-2 * s["initial_feature_error"]
    # a frame at t = 0, then 15 per second of simulated time
    assert s["camera_frames"] == round(scenario.duration_s * scenario.camera_hz) + 1
    assert s["features_lost_steps"] == 0 and s["features_lost"] == []
    assert s["qp_failures"] == 0
    assert s["min_capsule_distance_m"] >= s["safety_margin_m"] - 1e-3
    # the features are held between frames: they change at most once per frame, not at every control step
    s_hist = result.arrays["s"]
    changes = int(np.count_nonzero(np.any(s_hist[1:] != s_hist[:-1], axis=(1, 2))))
    assert 0.5 * (s["camera_frames"] - 1) <= changes <= s["camera_frames"] - 1


def test_an_occluded_marker_stops_the_robot_until_it_is_back(g1):
    occluded_from, occluded_to = 2.0, 5.0
    scenario = load_scenario(VS, ['features="rendered"', "duration_s=7",
                                  f'occlusions=[{{marker="green", from_s={occluded_from}, to_s={occluded_to}}}]'])
    assert [(o.marker, o.from_s, o.to_s) for o in scenario.occlusions] == [(1, occluded_from, occluded_to)]
    result = ScenarioRunner(scenario, robot=g1).run()
    s = result.summary
    assert s["features_lost"], s
    assert all("green" in m for m in s["features_lost"]), s["features_lost"]
    assert not any(name in m for m in s["features_lost"] for name in ("red", "blue", "yellow"))
    occluded_steps = (occluded_to - occluded_from) / scenario.dt
    assert 0.9 * occluded_steps <= s["features_lost_steps"] <= occluded_steps + 1.0 / (scenario.camera_hz * scenario.dt)
    assert s["qp_failures"] == 0

    t, speed = result.t, np.max(np.abs(result.v[:, 6:]), axis=1)

    def span(a: float, b: float) -> np.ndarray:
        return speed[(t >= a - 1e-9) & (t < b - 1e-9)]

    assert span(1.0, occluded_from).max() > 1e-2  # servoing before the occlusion
    assert span(4.0, occluded_to).max() < 1e-3  # held still well inside it
    assert span(occluded_to + 0.1, occluded_to + 1.0).max() > 1e-2  # and servoing again once green is back
    err = result.arrays["error"]
    k_back = round((occluded_to + 0.1) / scenario.dt)
    assert err[-1] < err[k_back]  # toward the target


# --- the detector on a synthetic image -----------------------------------------------------------------------------

GREY = 0.5
HUE_RGB = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]])


def synthetic_image(shape: tuple[int, int], discs: list[tuple[int, float, float, float]], supersample: int = 16):
    """Grey image with anti-aliased discs `(hue index, u, v, radius)` (pixel j spans [j, j + 1)), each pixel the
    blend `alpha C + (1 - alpha) grey` with alpha the covered fraction of the pixel."""
    h, w = shape
    img = np.full((h, w, 3), GREY)
    offsets = (np.arange(supersample) + 0.5) / supersample
    for hue, u0, v0, r in discs:
        j0, j1 = max(0, int(np.floor(u0 - r)) - 1), min(w, int(np.ceil(u0 + r)) + 1)
        i0, i1 = max(0, int(np.floor(v0 - r)) - 1), min(h, int(np.ceil(v0 + r)) + 1)
        us = (np.arange(j0, j1)[:, None] + offsets[None, :]).ravel()
        vs = (np.arange(i0, i1)[:, None] + offsets[None, :]).ravel()
        inside = (us[None, :] - u0) ** 2 + (vs[:, None] - v0) ** 2 <= r * r
        alpha = inside.reshape(i1 - i0, supersample, j1 - j0, supersample).mean(axis=(1, 3))
        patch = img[i0:i1, j0:j1]
        img[i0:i1, j0:j1] = alpha[..., None] * HUE_RGB[hue] + (1.0 - alpha[..., None]) * patch
    return np.round(img * 255.0).astype(np.uint8)


CENTRES = [(80.3, 60.7), (240.55, 58.2), (238.9, 181.35), (79.1, 179.8)]


def test_detector_recovers_sub_pixel_disc_centres(g1):
    cam = g1.camera
    radius = 7.3
    rgb = synthetic_image((cam.height_px, cam.width_px), [(k, u, v, radius) for k, (u, v) in enumerate(CENTRES)])
    depth = np.full((cam.height_px, cam.width_px), 1.25, dtype=np.float32)
    detection = detect_markers(rgb, depth, cam)
    assert detection.features.all_visible, detection.message
    uv = cam.to_pixels(detection.features.s)
    np.testing.assert_array_less(np.linalg.norm(uv - np.array(CENTRES), axis=1), 0.1)
    np.testing.assert_allclose(detection.features.Z, 1.25, atol=1e-6)
    np.testing.assert_allclose(detection.area_px, np.pi * radius**2, rtol=0.05)
    alpha = coverage(rgb)
    assert np.all(np.abs(alpha[:, :5, :5]) < 0.01)  # grey: no marker
    for k, (u, v) in enumerate(CENTRES):
        assert alpha[k, int(v), int(u)] > 0.99
        assert all(alpha[m, int(v), int(u)] < 0.01 for m in range(4) if m != k)  # pure hues do not leak


def test_detector_reports_a_disc_at_the_border_and_a_missing_one(g1):
    cam = g1.camera
    radius = 7.3
    centres = [*CENTRES[:3], (cam.width_px - 4.2, 150.4)]  # yellow cut by the right border
    rgb = synthetic_image((cam.height_px, cam.width_px), [(k, u, v, radius) for k, (u, v) in enumerate(centres)])
    depth = np.full((cam.height_px, cam.width_px), 1.25, dtype=np.float32)
    detection = detect_markers(rgb, depth, cam)
    np.testing.assert_array_equal(detection.features.visible, [True, True, True, False])
    assert detection.lost == ("yellow at the image border",)
    assert "yellow" in detection.message

    # without blue at all: "not found", the others unaffected
    rgb = synthetic_image((cam.height_px, cam.width_px), [(k, u, v, radius) for k, (u, v) in enumerate(CENTRES)
                                                          if k != 2])
    detection = detect_markers(rgb, depth, cam)
    np.testing.assert_array_equal(detection.features.visible, [True, True, False, True])
    assert detection.lost == ("blue not found",)
    uv = cam.to_pixels(detection.features.s)
    np.testing.assert_array_less(np.linalg.norm(uv[[0, 1, 3]] - np.array(CENTRES)[[0, 1, 3]], axis=1), 0.1)


def test_detector_reports_a_partly_hidden_disc_as_occluded(g1):
    """Half of red hidden (its visible half would bias the centroid by 4r / 3pi): lost, not a feature."""
    cam = g1.camera
    radius = 7.3
    rgb = synthetic_image((cam.height_px, cam.width_px), [(k, u, v, radius) for k, (u, v) in enumerate(CENTRES)])
    u0, v0 = CENTRES[0]
    rgb[int(v0 - radius) - 2:int(v0 + radius) + 3, :round(u0)] = round(GREY * 255)  # grey over red's left half
    depth = np.full((cam.height_px, cam.width_px), 1.25, dtype=np.float32)
    detection = detect_markers(rgb, depth, cam)
    np.testing.assert_array_equal(detection.features.visible, [False, True, True, True])
    assert len(detection.lost) == 1 and detection.lost[0].startswith("red occluded")
