"""What a fit writes: `capsules.toml` (read by `app.config.robot`, with a `[report]` of how well the capsules fit
and why each pair is listed) and the report a person checks before committing it."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin

from app.model.robot_model import RobotModel
from app.tools.capsule_fit.result import FitResult


def _f(x: float, digits: int = 5) -> str:
    """A TOML float (always with a decimal point or exponent)."""
    return repr(float(round(float(x), digits)))


def _s(x: str) -> str:
    return json.dumps(x)


def _value(x: str | float | int) -> str:
    return _s(x) if isinstance(x, str) else _f(x, 6) if isinstance(x, float) else str(x)


def to_toml(result: FitResult, model: pin.Model, command: str, settings: dict[str, str | float | int]) -> str:
    """The capsule file read by `app.config.robot._load_capsules`, with the fit and sampling report; `settings`
    (the command's options) go into its `[report]`."""
    pairs = result.pairs
    kept, adjacent = pairs.select("kept"), pairs.select("adjacent")
    lines = [
        "# Capsule model and self-collision pairs, generated from the URDF's visual meshes. Regenerate with the",
        "# command below rather than editing by hand; `report` records how well the capsules fit and why each",
        "# pair is listed.",
        f"generated_by = {_s(command)}",
        "",
        "# Pairs the controller keeps apart: on different bodies, not adjacent, and closer than the threshold",
        "# somewhere in range.",
        "pairs = [",
        *[f"  [{_s(pairs.names[k][0])}, {_s(pairs.names[k][1])}]," for k in kept],
        "]",
        "# Not constrained: bodies next to each other in the tree of capsule bodies (only capsule-less links in",
        "# between) that touch (closer than d_s) at q_d or in every sample, and pairs closer than the threshold in",
        "# every sample: in contact by construction.",
        "adjacent_pairs = [",
        *[f"  [{_s(pairs.names[k][0])}, {_s(pairs.names[k][1])}]," for k in adjacent],
        "]",
        "",
        "[report]",
        *[f"{key} = {_value(value)}" for key, value in settings.items()],
        f"candidate_pairs = {len(pairs.names)}",
        f"same_body_pairs = {pairs.same_body}",
        f"kept_pairs = {len(kept)}",
        f"adjacent_pairs = {len(adjacent)}",
        f"adjacent_neighbours = {sum(pairs.reason[k] == 'neighbours' for k in adjacent)}",
        f"adjacent_always_close = {sum(pairs.reason[k] == 'always close' for k in adjacent)}",
        f"far_pairs = {len(pairs.select('far'))}",
        f"refined_pairs = {pairs.refined}",
    ]
    if kept:
        k_min = min(kept, key=lambda k: pairs.at_q_d[k])
        lines += [f"min_distance_at_q_d_m = {_f(pairs.at_q_d[k_min])}",
                  f"closest_pair_at_q_d = {_s('/'.join(pairs.names[k_min]))}"]
    lines.append(f"min_mesh_coverage = {_f(min(c.coverage for c in result.capsules), 4)}")
    lines.append("skipped_links = [" + ", ".join(_s("+".join(g.links)) for g in result.skipped) + "]")
    lines += ["", "[report.capsules]"]
    for c in result.capsules:
        lines.append(
            f"{c.name} = {{ coverage = {_f(c.coverage, 4)}, vertex_coverage = {_f(c.vertex_coverage, 4)}, "
            f"max_outside_m = {_f(c.max_outside)}, volume_over_hull = {_f(c.volume_ratio, 3)}, "
            f"parts = [{', '.join(_s(p) for p in c.parts)}]"
            + (f", swept = [{', '.join(_s(p) for p in c.swept)}]" if c.swept else "") + " }"
        )
    lines += ["", "# Links without a capsule: at worst, how much of their surface the other capsules hold.",
              "[report.skipped]"]
    for g in result.skipped:
        lines.append(f"{_s('+'.join(g.links))} = {{ hull_volume_m3 = {_f(g.hull_volume, 7)}, "
                     f"covered_by_other_capsules = {_f(g.covered, 3)}, max_outside_m = {_f(g.max_outside)} }}")
    lines += ["", "# Per listed pair: minimum distance found in range and distance at q_d, m.", "[report.pairs]"]
    for k in kept:
        lines.append(f"{_s('/'.join(pairs.names[k]))} = {{ min_m = {_f(pairs.min_d[k])}, "
                     f"at_q_d_m = {_f(pairs.at_q_d[k])} }}")
    lines += ["", "# Per adjacent pair: why, joints between the two bodies, smallest and largest distance found, m.",
              "[report.adjacent]"]
    for k in adjacent:
        lines.append(f"{_s('/'.join(pairs.names[k]))} = {{ reason = {_s(pairs.reason[k])}, "
                     f"joints_between = {int(pairs.chain[k])}, min_m = {_f(pairs.min_d[k])}, "
                     f"max_m = {_f(pairs.max_d[k])} }}")
    for c in result.capsules:
        spec = c.spec(model)
        lines += [
            "",
            "[[capsule]]",
            f"name = {_s(spec.name)}",
            f"frame = {_s(spec.frame)}",
            f"p1 = [{', '.join(_f(x) for x in spec.p1)}]",
            f"p2 = [{', '.join(_f(x) for x in spec.p2)}]",
            f"radius = {_f(spec.radius)}",
            f"mesh_coverage = {_f(c.coverage, 4)}",
        ]
    return "\n".join(lines) + "\n"


def format_report(result: FitResult, robot: RobotModel, threshold: float, d_s: float) -> str:
    """What a person checks before committing the file."""
    model = robot.model
    out = [f"{robot.config.name}: {len(result.capsules)} capsules"]
    out.append(f"  {'capsule':24s} {'frame':26s} {'radius':>7s} {'length':>7s} {'cover':>6s} {'vert':>6s} "
               f"{'out mm':>6s} {'V/hull':>6s}")
    for c in result.capsules:
        spec = c.spec(model)
        out.append(f"  {c.name:24s} {c.frame:26s} {spec.radius:7.4f} {np.linalg.norm(spec.p2 - spec.p1):7.4f} "
                   f"{c.coverage:6.3f} {c.vertex_coverage:6.3f} {1e3 * c.max_outside:6.1f} {c.volume_ratio:6.2f}"
                   + (f"  (+ swept {', '.join(c.swept)})" if c.swept else ""))
    for g in result.skipped:
        out.append(f"  skipped {'+'.join(g.links)}: hull {1e6 * g.hull_volume:.0f} cm^3, at least "
                   f"{100 * g.covered:.0f}% inside other capsules, at most {1e3 * g.max_outside:.1f} mm out")
    p = result.pairs
    if p is not None:
        kept = p.select("kept")
        adjacent = p.select("adjacent")
        touching = [k for k in adjacent if p.reason[k] == "neighbours"]
        out.append(f"  pairs: {len(p.names)} sampled over {p.samples} configurations ({p.same_body} same-body "
                   f"pairs not sampled): {len(kept)} kept (closer than {threshold:.3f} m, {p.refined} found by "
                   f"local descent), {len(adjacent)} adjacent ({len(touching)} neighbours touching at q_d or "
                   f"in every sample, {len(adjacent) - len(touching)} others always within the threshold), "
                   f"{len(p.select('far'))} far")
        out.append("  adjacent: " + ", ".join('/'.join(p.names[k]) for k in adjacent))
        structural = [k for k in adjacent if not p.neighbours[k]]
        if structural:
            out.append(f"  note: {len(structural)} adjacent pairs are not neighbours in the capsule tree (always "
                       "within the threshold, not constrained): " + ", ".join('/'.join(p.names[k]) for k in structural))
        if kept:
            order = sorted(kept, key=lambda k: p.at_q_d[k])
            out.append(f"  min distance at q_d over listed pairs: {p.at_q_d[order[0]]:.4f} m "
                       f"({'/'.join(p.names[order[0]])}); next: " + ", ".join(
                           f"{'/'.join(p.names[k])} {p.at_q_d[k]:.4f} m" for k in order[1:4]))
            bad = [k for k in order if p.at_q_d[k] <= d_s]
            for k in bad:
                out.append(f"  ERROR: {'/'.join(p.names[k])} is {p.at_q_d[k]:.4f} m apart at q_d, not more than "
                           f"d_s = {d_s} m: change q_d in robot.toml or the capsules")
    out.append("  times: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items()))
    return "\n".join(out)

