"""Static figures (PNG) drawn with matplotlib's non-interactive Agg backend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from corrmeas.dynamics.transfer import AxleboxTransfer


def plot_transfer(path: Path, t: AxleboxTransfer, title: str) -> None:
    """Esveld (1997), Fig. 23: moduli of the three contributions of H_ÿ and of H_ÿ, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=120)
    ax.loglog(t.f_hz, np.abs(t.wheel), label="wheel  $M_w H_w = 1/\\omega^2$", lw=1.4)
    ax.loglog(t.f_hz, np.abs(t.rail), label="rail  $M_w H_r$", lw=1.4)
    ax.loglog(t.f_hz, np.abs(t.hertz), label="Hertz  $M_w / k_H$", lw=1.4)
    ax.loglog(t.f_hz, np.abs(t.total), "k", label="total  $|H_{\\ddot y}|$", lw=2.0)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("modulus (m per m/s²)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
