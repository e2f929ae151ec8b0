"""What a fit produces, as the pair search, the file and the report read it: the fitted capsules with how well
they enclose their meshes, the links left without one, and the sampled distance of every capsule pair."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from app.config.robot import CapsuleSpec
from app.tools.capsule_fit.capsule import Capsule


@dataclass
class FittedCapsule:
    """A fitted capsule with the mesh points it stands for and how well it encloses them."""

    name: str
    frame: str
    joint: int
    capsule: Capsule  # joint frame
    parts: list[str]
    vertices: np.ndarray
    samples: np.ndarray
    hull_volume: float
    coverage: float = 1.0  # fraction of surface samples inside the capsules of its link group
    vertex_coverage: float = 1.0
    max_outside: float = 0.0  # m
    swept: list[str] = field(default_factory=list)  # links enclosed over the range of the joints in between

    @property
    def volume_ratio(self) -> float:
        return self.capsule.volume / self.hull_volume if self.hull_volume > 0 else math.inf

    def spec(self, model: pin.Model, digits: int = 5) -> CapsuleSpec:
        """The capsule in its frame, rounded for the file; the radius is rounded up to stay conservative."""
        placement = model.frames[model.getFrameId(self.frame)].placement
        p1 = placement.actInv(self.capsule.p1)
        p2 = placement.actInv(self.capsule.p2)
        step = 10.0**-digits
        radius = math.ceil(self.capsule.radius / step + 1.0) * step  # +1 step covers the end points' rounding
        return CapsuleSpec(self.name, self.frame, np.round(p1, digits), np.round(p2, digits), round(radius, digits))


@dataclass
class SkippedGroup:
    """A small link group left without a capsule, and how well the other capsules cover it anyway."""

    links: list[str]
    hull_volume: float
    covered: float = 0.0  # worst fraction of its surface inside the other capsules, over q_d and samples
    max_outside: float = 0.0  # m, worst protrusion of its surface out of every other capsule


@dataclass
class PairReport:
    """Sampled self-distances of every capsule pair on different bodies, and what was decided for each."""

    names: list[tuple[str, str]]
    index: np.ndarray  # P x 2 capsule indices
    min_d: np.ndarray  # minimum over the samples (and local descent), m
    max_d: np.ndarray
    at_q_d: np.ndarray
    kind: list[str]  # "kept", "adjacent", "far"
    chain: np.ndarray  # joints between the two bodies along the kinematic tree
    neighbours: np.ndarray  # bodies next to each other in the tree of capsule bodies
    reason: list[str]  # why adjacent: "neighbours" (touch at q_d or in every sample), "always close"; else ""
    refined: int = 0  # pairs brought under the threshold by local descent only
    same_body: int = 0
    samples: int = 0

    def select(self, kind: str) -> list[int]:
        return [k for k, x in enumerate(self.kind) if x == kind]


@dataclass
class FitResult:
    """A whole fit: the pairs are filled in after the capsules, the timings by the command."""

    capsules: list[FittedCapsule]
    skipped: list[SkippedGroup]
    pairs: PairReport | None = None
    timings: dict[str, float] = field(default_factory=dict)
