"""Figures of trained likelihoods, like the paper's Figure 3: `plot_likelihoods` writes one PNG per object ×
feature (`avp train-likelihoods --plot DIR`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from avp_cli.models.likelihood import LikelihoodTable

if TYPE_CHECKING:
    from matplotlib.projections.polar import PolarAxes

MAX_PLOTTED = 12  # viewpoints drawn per figure


def plot_likelihoods(table: LikelihoodTable, cfg, out_dir: str | Path) -> list[Path]:
    """One PNG ``<object>_<feature>.png`` in ``out_dir`` per fitted object × feature; returns their paths.

    Left, in the x–y plane over the viewpoints: per viewpoint the 2σ ellipse of its likelihood
    moment-matched to one Gaussian (`GaussianMixture.merged`, eq. 9), and dashed the components of
    viewpoint 0. Right, polar: the angular extent μθ ± 2σθ of the same, at radius viewpoint index + 1. Of
    more than `MAX_PLOTTED` viewpoints, every k-th is drawn (at most `MAX_PLOTTED`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    vps = np.asarray(table.metadata["viewpoints"])
    V = len(vps)
    shown = range(0, V, -(-V // MAX_PLOTTED))  # every k-th viewpoint, k = ceil(V / MAX_PLOTTED)
    colours = plt.get_cmap("tab20")(np.arange(V) % 20)
    paths = []
    (x0, x1), (y0, y1) = cfg.likelihood.region["x"], cfg.likelihood.region["y"]
    for c, obj in enumerate(table.objects):
        for f, feat in enumerate(table.features):
            if not np.isfinite(table.log_weights[c, :, f]).any():
                continue
            fig = plt.figure(figsize=(11, 5.2))
            ax = fig.add_subplot(1, 2, 1)
            pax = cast("PolarAxes", fig.add_subplot(1, 2, 2, projection="polar"))
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="grey", label="region"))
            for v in shown:  # at most MAX_PLOTTED viewpoints
                mix = table.mixture(c, v, f)
                merged = mix.merged()
                parts = [(mix, 0.35, 0.8, "--")] if v == 0 else []
                for gm, a, lw, ls in [*parts, (merged, 1.0, 1.8, "-")]:
                    for m, S in zip(gm.means, gm.covariances, strict=True):
                        ev, evec = np.linalg.eigh(S[:2, :2])
                        ang = np.degrees(np.arctan2(evec[1, 1], evec[0, 1]))
                        ax.add_patch(
                            Ellipse(
                                m[:2],
                                4 * np.sqrt(ev[1]),
                                4 * np.sqrt(ev[0]),
                                angle=ang,
                                fill=False,
                                color=colours[v],
                                alpha=a,
                                lw=lw,
                                ls=ls,
                            )
                        )
                        sd = 2 * np.sqrt(S[2, 2])
                        arc = np.linspace(m[2] - min(sd, np.pi), m[2] + min(sd, np.pi), 90)
                        pax.plot(
                            arc,
                            np.full_like(arc, v + 1.0 - (0.3 if ls == "--" else 0.0)),
                            color=colours[v],
                            alpha=a,
                            lw=lw * 1.6,
                            ls=ls,
                        )
                hx, hy = np.cos(vps[v, 2]), np.sin(vps[v, 2])
                ax.annotate(
                    "",
                    xy=(vps[v, 0] + 0.4 * hx, vps[v, 1] + 0.4 * hy),
                    xytext=(vps[v, 0], vps[v, 1]),
                    arrowprops={"arrowstyle": "->", "color": colours[v]},
                )
                ax.text(vps[v, 0] - 0.3 * hx, vps[v, 1] - 0.3 * hy, str(v), color=colours[v], ha="center", va="center")
            centre = vps[:, :2].mean(axis=0)
            r = float(np.hypot(*(vps[:, :2] - centre).T).max()) + 2.5
            ax.set(
                xlim=(centre[0] - r, centre[0] + r),
                ylim=(centre[1] - r, centre[1] + r),
                aspect="equal",
                xlabel="x (m)",
                ylabel="y (m)",
            )
            ax.set_title("2σ ellipse per viewpoint (merged; dashed: components of viewpoint 0)", fontsize=9)
            pax.set_title("angular extent μθ ± 2σθ per viewpoint (radius: viewpoint index + 1)", fontsize=9)
            pax.set_rticks([v + 1 for v in shown])
            pax.tick_params(labelsize=7)
            fig.suptitle(f"{obj}: likelihood P({feat} detected | q, viewpoint)")
            fig.tight_layout()
            path = out_dir / f"{obj}_{feat}.png"
            fig.savefig(path, dpi=90)
            plt.close(fig)
            paths.append(path)
    return paths
