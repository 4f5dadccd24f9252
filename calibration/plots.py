"""Pictures of a calibration: residual vectors over the frame, error histograms, per view."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig import __version__

SOFTWARE = f"lumirig {__version__}"  # the PNG's Software text: how a rerun knows its own plots


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def residual_plot(path: Path, uv: np.ndarray, residuals: np.ndarray, width: int, height: int,
                  title: str) -> Path:
    """Residual vectors (M, 2) px at pixels ``uv`` (M, 2), magnified to be seen, beside a
    histogram of their lengths; written as PNG to ``path``."""
    plt = _figure()
    fig, (ax, hist) = plt.subplots(1, 2, figsize=(12, 4.5), width_ratios=[1.6, 1])
    norm = np.linalg.norm(residuals, axis=1)
    scale = 0.05 * max(width, height) / max(float(np.percentile(norm, 95)), 1e-6)
    ax.quiver(uv[:, 0], uv[:, 1], residuals[:, 0] * scale, residuals[:, 1] * scale, norm,
              angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.002)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_aspect("equal")
    ax.set_title(f"{title}: residuals x{scale:.0f}")
    ax.set_xlabel("u, px")
    ax.set_ylabel("v, px")
    hist.hist(norm, bins=40, color="#3b6ea8")
    rms = float(np.sqrt(np.mean(norm**2)))
    hist.axvline(rms, color="k", ls="--", label=f"RMS {rms:.3f} px")
    hist.set_xlabel("residual length, px")
    hist.set_ylabel("points")
    hist.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, metadata={"Software": SOFTWARE})
    plt.close(fig)
    return path


def written_by_lumirig(path: Path) -> bool:
    """Whether the PNG at ``path`` carries lumirig's Software text."""
    from PIL import Image

    try:
        with Image.open(path) as image:
            return str(image.info.get("Software", "")).startswith("lumirig")
    except (OSError, ValueError):
        return False


def view_plot(path: Path, names: list[str], rms_px: list[float], title: str) -> Path:
    """Bar chart of the RMS reprojection error per view."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(max(6, 0.25 * len(names)), 3.5))
    ax.bar(range(len(names)), rms_px, color="#3b6ea8")
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=7)
    ax.set_ylabel("RMS reprojection error, px")
    ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, metadata={"Software": SOFTWARE})
    plt.close(fig)
    return path
