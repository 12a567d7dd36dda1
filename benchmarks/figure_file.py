"""Writing a benchmark's figure: one place for the folder, the resolution and the closing."""
from __future__ import annotations

from pathlib import Path


def save_figure(fig, path: Path, dpi: int = 80) -> Path:
    """Save ``fig`` to ``path`` (its folder made if missing), close it and say where it went."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    print(f"wrote {path}")
    return path
