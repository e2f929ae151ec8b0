"""What a capsule fit is asked for: the tightness options and `capsule_fit.toml`, the per-robot list of the links
that get a capsule (a coarse model keeps the controller's collision rows few)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from app.config.errors import ConfigError
from app.config.fields import Table, read_toml


@dataclass(frozen=True)
class FitOptions:
    """How tight the capsules are, and when a link group gets several capsules or none."""

    coverage: float = 1.0  # fraction of sampled surface points each capsule must enclose (< 1: see max_outside)
    max_outside: float = 0.0  # m: with coverage < 1, how far a mesh point may stick out of its capsule
    # A link group with a convex hull under `min_volume` (m^3) gets no capsule if the other capsules hold its
    # surface to within `skip_tolerance` (m) at q_d and in `skip_check_samples` random postures.
    min_volume: float = 1.5e-4
    skip_tolerance: float = 0.003
    skip_check_samples: int = 50
    merge_ratio: float = 1.0  # merge two parts of a link group if one capsule is at most this much bigger than two
    split_gain: float = 0.15  # split a part in two capsules if their union takes this fraction less space
    split_min_volume: float = 5e-3  # m^3 (convex hull): only parts this large are considered for a split
    split_depth: int = 2  # at most 2**split_depth capsules per part
    surface_density: float = 2e4  # surface samples per m^2 of mesh
    max_edge: float = 0.02  # m: longer mesh edges are subdivided before fitting
    min_surface_samples: int = 300
    max_surface_samples: int = 6000
    sweep_step_deg: float = 2.5  # joint angle step when a mesh is swept over the joints to its capsule's body
    sweep_max_poses: int = 2500


FIT_CONFIG = "capsule_fit.toml"


@dataclass(frozen=True)
class CapsuleGroup:
    """One entry of `capsule_fit.toml`: a capsule attached to the body frame `link`, enclosing the meshes of
    `link` and `links` (fixed children: the same joint) and of `sweep` (links one or two joints away, enclosed
    over those joints' whole range: a wrist roll link around its forearm's axis). `split = 2`: two capsules."""

    name: str
    link: str
    links: tuple[str, ...] = ()
    sweep: tuple[str, ...] = ()
    split: int = 1


def load_fit_config(path: Path) -> list[CapsuleGroup]:
    """Read a `capsule_fit.toml`: ``[[capsule]]`` tables with `name`, `link` and optional `links`, `sweep`,
    `split`. Links of the URDF that no entry names get no capsule."""
    source = str(path)
    t = Table(read_toml(path), source=source)
    groups = []
    for ct in t.tables("capsule"):

        def names(key: str, ct: Table = ct) -> tuple[str, ...]:
            value = ct.raw(key, [])
            if not (isinstance(value, list) and all(isinstance(x, str) for x in value)):
                raise ct.error(key, f"expected a list of link names, got {value!r}")
            return tuple(value)

        group = CapsuleGroup(ct.str("name"), ct.str("link"), names("links"), names("sweep"), ct.int("split", 1, 1))
        if group.split > 2:
            raise ct.error("split", f"1 or 2 capsules, got {group.split}")
        ct.finish()
        groups.append(group)
    t.finish()
    if not groups:
        raise ConfigError("capsule", "no [[capsule]] entries", source)
    seen_names, seen_links = set(), set()
    for k, g in enumerate(groups):
        if g.name in seen_names:
            raise ConfigError(f"capsule[{k}].name", f"{g.name!r} is used twice", source)
        seen_names.add(g.name)
        for link in (g.link, *g.links, *g.sweep):
            if link in seen_links:
                raise ConfigError(f"capsule[{k}]", f"link {link!r} is enclosed by two entries", source)
            seen_links.add(link)
    return groups
