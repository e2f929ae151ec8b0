"""Saving a matplotlib figure the way every report of the project does: PNG and SVG side by side."""

from __future__ import annotations

from pathlib import Path


def save_figure(fig, directory: Path, name: str) -> list[Path]:
    """Writes `directory/name.png` and `.svg`, closes the figure, and returns the two paths."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    paths = [Path(directory) / f"{name}.{ext}" for ext in ("png", "svg")]
    for path in paths:
        fig.savefig(path, dpi=130)
    plt.close(fig)
    return paths
