"""Figures of the analyses' results (matplotlib, Agg): the numerics return data, this draws it.

``hale_sitl.analysis`` computes and returns; the CLI and the tools call these to draw.
"""

from __future__ import annotations

from .analysis.flutter import FlutterPoint
from .analysis.response import FIGURES, Response


def plot_responses(lin: Response, nonlin: Response | None, out_dir, title_suffix: str = "") -> list:
    """Write the paper's Figs. 2-6 (``response.FIGURES``) as PNGs in ``out_dir``; returns the paths."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, title, panels in FIGURES:
        n = len(panels)
        ncol = 2 if n > 1 else 1
        nrow = (n + ncol - 1) // ncol
        fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 2.6 * nrow), squeeze=False)
        for ax, (key, label) in zip(axes.ravel(), panels):
            ax.plot(lin.t, lin.series[key], label="linear (Eq. 41)", lw=1.6)
            if nonlin is not None:
                ax.plot(nonlin.t, nonlin.series[key], "--", label="nonlinear (Eq. 2)", lw=1.2)
            ax.set_xlabel("t [s]")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        fig.suptitle(title + title_suffix)
        fig.tight_layout()
        p = out_dir / f"{stem}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_flutter(points: list[FlutterPoint], path):
    """Fig. 7: flutter speed and frequency against altitude, both models; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4.5))
    for m, mk in (("complete", "o-"), ("restrained", "s--")):
        h = [p.altitude_m / 1000 for p in points if getattr(p, m) and getattr(p, m).result]
        v = [getattr(p, m).result.speed_m_s for p in points if getattr(p, m) and getattr(p, m).result]
        w = [getattr(p, m).result.frequency_rad_s for p in points if getattr(p, m) and getattr(p, m).result]
        ax.plot(v, h, mk, label=f"{m} model")
        ax2.plot(w, h, mk, label=f"{m} model")
        hn = [p.altitude_m / 1000 for p in points if getattr(p, m) and getattr(p, m).result is None]
        vn = [getattr(p, m).searched_to_m_s for p in points if getattr(p, m) and getattr(p, m).result is None]
        if hn:
            ax.plot(vn, hn, "x" if m == "complete" else "+", label=f"{m}: no flutter up to (trim/Mach limit)")
    ax.set_xlabel("flutter speed V_X [m/s]")
    ax.set_ylabel("altitude [km]")
    ax.set_title("Flutter speed (cf. Fig. 7)")
    ax2.set_xlabel("flutter frequency [rad/s]")
    ax2.set_ylabel("altitude [km]")
    ax2.set_title("Flutter frequency")
    for a_ in (ax, ax2):
        a_.grid(True, alpha=0.3)
        a_.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["plot_flutter", "plot_responses"]
