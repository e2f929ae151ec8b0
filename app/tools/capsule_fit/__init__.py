"""`orbit-teleop capsules ROBOT`: fit capsules to a robot's visual meshes and propose its collision pairs.

The controller keeps capsules apart, so each capsule must enclose its link's mesh without being fat; pairs are
chosen by sampling the joint ranges. Which links get a capsule is chosen per robot in
`robot_models/<robot>/capsule_fit.toml`; without that file every link group gets a capsule.

One module per step, each below the next: `options` (what is asked: tightness, `capsule_fit.toml`), `meshes`
(the URDF's visual meshes in joint frames), `capsule` (one capsule around a point set), `result` (what a fit
produces), `pairs` (the collision pairs, by sampling), `robot` (a robot's capsules), `output` (the file and the
report), `cli` (the command).
"""

from app.tools.capsule_fit.cli import build_parser, main

__all__ = ["build_parser", "main"]
