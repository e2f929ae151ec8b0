"""One capsule: its geometry, and the smallest capsule that encloses a point set (or most of it).

Each capsule must enclose its link's mesh (or the real links touch while the controller's constraint holds)
without being fat (or the reachable workspace shrinks for nothing): hence a global search over axis directions,
polished locally, rather than a bounding shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from app.tools.capsule_fit.options import FitOptions

INSIDE_TOL = 1e-6  # m: a point this close outside a capsule counts as enclosed (round-off of the fit)


@dataclass
class Capsule:
    """Segment p1-p2 swept by a sphere of `radius`, in whatever frame its points are in."""

    p1: np.ndarray
    p2: np.ndarray
    radius: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p2 - self.p1))

    @property
    def volume(self) -> float:
        return capsule_volume(self.radius, self.length)

    def outside(self, points: np.ndarray) -> np.ndarray:
        """Distance of each point outside the capsule (negative inside)."""
        return point_segment_distance(points, self.p1[None], self.p2[None])[:, 0] - self.radius


def capsule_volume(radius: float, length: float) -> float:
    return math.pi * radius * radius * length + 4.0 / 3.0 * math.pi * radius**3


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (M x K) from M points to K segments a-b."""
    ab = b - a  # K x 3
    ap = points[:, None, :] - a[None, :, :]  # M x K x 3
    denom = np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-18)
    t = np.clip(np.einsum("mkj,kj->mk", ap, ab) / denom, 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab[None], axis=2)



def _perpendicular_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w1, w2 = _perpendicular_bases(u[None, :])
    return w1[0], w2[0]


def _enclosing_along(points: np.ndarray, u: np.ndarray, c: np.ndarray, extra: float) -> tuple[float, float, float]:
    """Shortest capsule with axis (c, u) and radius max radial distance + `extra` that encloses all points:
    (radius, t0, t1), the segment being c + t u for t in [t0, t1].

    A point at axial t and radial rho < r is inside iff the segment reaches t - sqrt(r^2 - rho^2) on one side or
    t + sqrt(r^2 - rho^2) on the other, so both segment ends follow in closed form.
    """
    d = points - c
    t = d @ u
    rho2 = np.maximum(np.einsum("ij,ij->i", d, d) - t * t, 0.0)
    r = math.sqrt(float(rho2.max())) + abs(extra)
    s = np.sqrt(np.maximum(r * r - rho2, 0.0))
    t0, t1 = float(np.min(t + s)), float(np.max(t - s))
    if t1 < t0:  # a sphere is enough
        t0 = t1 = 0.5 * (t0 + t1)
    return r, t0, t1


def _sphere_directions(n: int) -> np.ndarray:
    """About uniformly spread unit vectors on a hemisphere (an axis and its opposite are the same axis)."""
    i = np.arange(n) + 0.5
    z = i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    rxy = np.sqrt(1.0 - z * z)
    return np.column_stack([rxy * np.cos(phi), rxy * np.sin(phi), z])


def _perpendicular_bases(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each row of u (D x 3), and to each other."""
    helper = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    w1 = np.cross(u, helper)
    w1 /= np.linalg.norm(w1, axis=1, keepdims=True)
    return w1, np.cross(u, w1)


def _coarse_axes(points: np.ndarray, n_directions: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsule volume over a spread of axis directions (vectorized), each with a near-minimal enclosing circle
    of the projected points as axis offset and the best of a few radii: the start points for the polish.

    Returns (u, c, r) for the directions sorted by volume.
    """
    m = points.mean(axis=0)
    p = points - m
    _, vecs = np.linalg.eigh(np.cov(p.T))
    u = np.vstack([vecs.T[::-1], _sphere_directions(n_directions)])
    w1, w2 = _perpendicular_bases(u)
    x, y, t = w1 @ p.T, w2 @ p.T, u @ p.T  # D x N
    # Badoiu-Clarkson: step towards the farthest point; converges to the minimal enclosing circle's centre.
    cx = 0.5 * (x.max(axis=1) + x.min(axis=1))
    cy = 0.5 * (y.max(axis=1) + y.min(axis=1))
    rows = np.arange(len(u))
    for k in range(40):
        far = np.argmax((x - cx[:, None]) ** 2 + (y - cy[:, None]) ** 2, axis=1)
        cx += (x[rows, far] - cx) / (k + 2)
        cy += (y[rows, far] - cy) / (k + 2)
    rho2 = (x - cx[:, None]) ** 2 + (y - cy[:, None]) ** 2
    rmax = np.sqrt(rho2.max(axis=1))
    best_v, best_r = np.full(len(u), np.inf), rmax.copy()
    for f in (0.0, 0.03, 0.08, 0.15, 0.25, 0.4, 0.6):
        r = rmax * (1.0 + f)
        s = np.sqrt(np.maximum(r[:, None] ** 2 - rho2, 0.0))
        length = np.maximum((t - s).max(axis=1) - (t + s).min(axis=1), 0.0)
        v = np.pi * r * r * length + 4.0 / 3.0 * np.pi * r**3
        better = v < best_v
        best_v[better], best_r[better] = v[better], r[better]
    order = np.argsort(best_v)
    return [(u[k], m + cx[k] * w1[k] + cy[k] * w2[k], float(best_r[k])) for k in order]


def fit_enclosing(points: np.ndarray, n_directions: int = 300, polish: int = 3) -> Capsule:
    """Smallest-volume capsule enclosing all `points` (pass hull vertices).

    A coarse search over axis directions avoids the local minima a local optimizer alone falls into (mirror
    links would get different capsules); the best few are polished with Nelder-Mead over the axis direction,
    its offset and the radius. The segment ends follow in closed form.
    """
    scale = float(np.ptp(points, axis=0).max())
    best, best_volume = None, math.inf
    for u0, c0, r0 in _coarse_axes(points, n_directions)[: max(polish, 1)]:
        w1, w2 = _perpendicular_basis(u0)
        rho_max = _enclosing_along(points, u0, c0, 0.0)[0]

        def axis_of(x, u0=u0, c0=c0, w1=w1, w2=w2):
            u = u0 + x[0] * w1 + x[1] * w2
            return u / math.sqrt(float(u @ u)), c0 + scale * (x[2] * w1 + x[3] * w2)

        def volume(x, axis_of=axis_of):
            u, c = axis_of(x)
            r, t0, t1 = _enclosing_along(points, u, c, scale * x[4] * x[4])
            return capsule_volume(r, t1 - t0)

        x0 = np.array([0.0, 0.0, 0.0, 0.0, math.sqrt(max(r0 - rho_max, 0.0) / scale) + 1e-3])
        if polish > 0:
            simplex = np.vstack([x0, x0 + np.diag([0.03, 0.03, 0.01, 0.01, 0.05])])
            res = minimize(volume, x0, method="Nelder-Mead",
                           options={"initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-12, "maxiter": 1000})
            x_best, v_best = res.x, float(res.fun)
        else:
            x_best, v_best = x0, volume(x0)
        if v_best < best_volume:
            u, c = axis_of(x_best)
            r, t0, t1 = _enclosing_along(points, u, c, scale * x_best[4] * x_best[4])
            best, best_volume = Capsule(c + t0 * u, c + t1 * u, r), v_best
    return best


def fit_trimmed(start: Capsule, hull_points: np.ndarray, samples: np.ndarray, options: FitOptions) -> Capsule:
    """Shrink an enclosing capsule so it still holds `coverage` of the surface samples and no hull vertex is more
    than `max_outside` out: a few protruding points (a connector, a screw head) must not set the radius."""
    if options.max_outside <= 0.0 or options.coverage >= 1.0:
        return start
    u0 = (start.p2 - start.p1) / max(start.length, 1e-12)
    if start.length < 1e-9:
        u0 = np.array([0.0, 0.0, 1.0])
    w1, w2 = _perpendicular_basis(u0)
    c0 = 0.5 * (start.p1 + start.p2)
    half = 0.5 * start.length
    allowed_out = math.floor((1.0 - options.coverage) * len(samples))

    def build(x):
        u = u0 + x[0] * w1 + x[1] * w2
        u = u / np.linalg.norm(u)
        c = c0 + x[2] * w1 + x[3] * w2
        lo, hi = sorted((x[5], x[6]))
        return Capsule(c + lo * u, c + hi * u, abs(x[4]))

    def cost(x):
        cap = build(x)
        worst = float(np.max(cap.outside(hull_points)))
        n_out = int(np.count_nonzero(cap.outside(samples) > INSIDE_TOL))
        if worst > options.max_outside or n_out > allowed_out:
            return start.volume * (2.0 + worst + n_out / len(samples))
        return cap.volume

    x0 = np.array([0.0, 0.0, 0.0, 0.0, start.radius, -half, half])
    steps = np.array([0.05, 0.05, 0.005, 0.005, 0.1 * start.radius, 0.1 * half + 0.002, 0.1 * half + 0.002])
    simplex = np.vstack([x0, x0 + np.diag(steps)])
    res = minimize(cost, x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-12, "maxiter": 1200})
    cap = build(res.x)
    return cap if cost(res.x) < start.volume else start

