"""Image point features from a rendered camera image: centroids of the board's 4 coloured marker discs.

Each marker has a pure hue (red, green, blue, yellow) on a grey plate. A pixel that blends a fraction `alpha`
of marker colour C (channels 0 or 1) with a grey g reads `alpha C + (1 - alpha) g`, so

    alpha = min(p_c, c in C's lit channels) - max(p_c, c in its dark channels)

recovers the coverage from the pixel alone, whatever the grey level, and is 0 on grey, on the robot's grey
meshes and on the other markers' hues. The feature is the coverage-weighted centroid (sub-pixel on the
anti-aliased render), its depth the coverage-weighted mean of the depth buffer (m, along the optical axis).

A marker is lost when its blob is missing or too small, touches the image border (partly out of view), or covers
much less than the others once their depths are accounted for (area ~ 1/Z^2): occluded. A lost marker is reported
as not `visible`, and the controller then holds still rather than servo on a biased centroid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.robot import CameraConfig
from app.model.camera import FeatureMeasurement

HUES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], dtype=bool)
NAMES = ("red", "green", "blue", "yellow")


@dataclass(frozen=True)
class DetectorSettings:
    min_coverage: float = 0.08  # per pixel: below this, a pixel is noise, not marker
    min_area_px: float = 4.0
    occluded_ratio: float = 0.6  # area * Z^2 below this fraction of the largest marker's: occluded


@dataclass
class MarkerDetection:
    features: FeatureMeasurement
    area_px: np.ndarray  # coverage-weighted area per marker
    lost: tuple[str, ...]  # "<name>: <why>" per lost marker

    @property
    def message(self) -> str:
        return "" if not self.lost else "lost markers: " + "; ".join(self.lost)


def coverage(rgb: np.ndarray) -> np.ndarray:
    """Per marker hue, the fraction of each pixel it covers (4 x H x W), from an RGB uint8 image."""
    p = rgb.astype(np.float32) * (1.0 / 255.0)
    out = np.empty((len(HUES), *p.shape[:2]), dtype=np.float32)
    for k, hue in enumerate(HUES):
        lit = p[..., hue].min(axis=-1)
        dark = p[..., ~hue].max(axis=-1)
        np.subtract(lit, dark, out=out[k])
    return out


def detect_markers(rgb: np.ndarray, depth: np.ndarray, camera: CameraConfig,
                   settings: DetectorSettings = DetectorSettings()) -> MarkerDetection:
    h, w = rgb.shape[:2]
    alpha = coverage(rgb)
    alpha[alpha < settings.min_coverage] = 0.0
    np.minimum(alpha, 1.0, out=alpha)
    u = np.arange(w, dtype=np.float32) + 0.5  # pixel centres: pixel j spans [j, j + 1)
    vv = np.arange(h, dtype=np.float32) + 0.5
    n = len(HUES)
    s = np.zeros((n, 2))
    Z = np.ones(n)
    area = alpha.sum(axis=(1, 2), dtype=np.float64)
    reasons: list[str | None] = [None] * n
    for k in range(n):
        a = alpha[k]
        if area[k] < settings.min_area_px:
            reasons[k] = "not found"
            continue
        if a[0].any() or a[-1].any() or a[:, 0].any() or a[:, -1].any():
            reasons[k] = "at the image border"
        col = a.sum(axis=0, dtype=np.float64)
        row = a.sum(axis=1, dtype=np.float64)
        uc = float(col @ u) / area[k]
        vc = float(row @ vv) / area[k]
        solid = a > 0.5
        Z[k] = float(depth[solid].mean()) if solid.any() else float((a * depth).sum() / area[k])
        s[k] = ((uc - camera.cx) / camera.fx, (vc - camera.cy) / camera.fy)
    scaled = area * Z**2
    seen = [k for k in range(n) if reasons[k] != "not found"]
    if seen:
        reference = max(scaled[k] for k in seen)
        for k in seen:
            if reasons[k] is None and scaled[k] < settings.occluded_ratio * reference:
                reasons[k] = f"occluded ({100 * scaled[k] / reference:.0f} % of its expected area)"
    visible = np.array([r is None for r in reasons])
    lost = tuple(f"{NAMES[k]} {reasons[k]}" for k in range(n) if reasons[k] is not None)
    return MarkerDetection(FeatureMeasurement(s=s, Z=Z, visible=visible), area, lost)
