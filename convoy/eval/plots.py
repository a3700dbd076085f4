"""Figures written to files: matplotlib on its Agg backend (no display), imported only when one is drawn."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    return plt


def save_figure(plt, fig, path: Path, **savefig) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder made, ``savefig`` passed on), close it; ``path``."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, **savefig)
    plt.close(fig)
    return path
