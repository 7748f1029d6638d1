"""Every figure granflow draws. Functions return a matplotlib Figure; store.save_figure
writes it. The Agg backend is chosen here, so no figure ever needs a display."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _point_label(mu: float, h: float) -> str:
    return f"μ_rel={mu:g}, H={h:g} mm"


def simulate_profiles(mu_rel: list[float], fill_height: list[float], results) -> plt.Figure:
    """omega/Omega(r) with its standard error, and the strain rate, for every point."""
    fig, (ax_w, ax_s) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    n = len(results)
    colours = plt.cm.viridis(np.linspace(0, 0.9, n))
    for idx, (res, colour) in enumerate(zip(results, colours, strict=True)):
        a, b = divmod(idx, len(fill_height))
        lat = res.lattice
        label = _point_label(mu_rel[a], fill_height[b]) if n <= 12 else None
        ax_w.plot(lat.r, res.omega_norm, color=colour, label=label)
        ax_w.fill_between(lat.r, res.omega_norm - 2 * res.omega_norm_err,
                          res.omega_norm + 2 * res.omega_norm_err, color=colour, alpha=0.25,
                          linewidth=0)
        ax_s.plot(lat.r, res.end_distribution / lat.dr, color=colour, drawstyle="steps-mid")
    ax_w.set(xlabel="r (mm)", ylabel="ω/Ω", ylim=(-0.02, 1.02),
             title="surface profile (band ±2 s.e.)")
    ax_s.set(xlabel="r (mm)", ylabel="−d(ω/Ω)/dr (1/mm)",
             title="strain rate = distribution of band ends")
    if n <= 12:
        ax_w.legend(fontsize=7)
    slips = results[0].slips
    fig.suptitle(f"fluctuating band model, {slips} slips per point", fontsize=10)
    return fig


def simulate_fields(mu_rel: list[float], fill_height: list[float], results,
                    max_panels: int = 6) -> plt.Figure:
    """omega(r, h)/Omega in the radial cut, for up to max_panels points."""
    shown = results[:max_panels]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.6),
                             constrained_layout=True, squeeze=False)
    for idx, (res, ax) in enumerate(zip(shown, axes[0], strict=False)):
        a, b = divmod(idx, len(fill_height))
        lat = res.lattice
        extent = (lat.r_inner, lat.r_outer, 0, lat.fill_height)
        im = ax.imshow(res.field, origin="lower", extent=extent, vmin=0, vmax=1,
                       cmap="magma", aspect="equal")
        ax.contour(lat.r, lat.h, res.field, levels=[0.1, 0.5, 0.9], colors="w",
                   linewidths=0.7)
        ax.set(xlabel="r (mm)", ylabel="h (mm)", title=_point_label(mu_rel[a], fill_height[b]))
        ax.title.set_fontsize(8)
    fig.colorbar(im, ax=axes[0].tolist(), label="ω/Ω", shrink=0.8)
    return fig
