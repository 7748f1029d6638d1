"""Every figure granflow draws. Functions return a matplotlib Figure; store.save_figure
writes it. The Agg backend is chosen here, so no figure ever needs a display."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _point_label(mu: float, h: float) -> str:
    return f"μ_rel={mu:g}, H={h:g} mm"


def simulate_profiles(mu_rel: list[float], fill_height: list[float], results,
                      max_rows: int = 6) -> plt.Figure:
    """One row per mu_rel (up to max_rows): omega/Omega(r) with its standard error, and the
    strain rate; colour codes H."""
    rows = min(len(mu_rel), max_rows)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 3.2 * rows + 0.4), squeeze=False,
                             constrained_layout=True)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(fill_height)))
    for a in range(rows):
        ax_w, ax_s = axes[a]
        for b, colour in enumerate(colours):
            res = results[a * len(fill_height) + b]
            lat = res.lattice
            ax_w.plot(lat.r, res.omega_norm, color=colour, label=f"H = {fill_height[b]:g} mm")
            ax_w.fill_between(lat.r, res.omega_norm - 2 * res.omega_norm_err,
                              res.omega_norm + 2 * res.omega_norm_err, color=colour,
                              alpha=0.25, linewidth=0)
            ax_s.plot(lat.r, res.end_distribution / lat.dr, color=colour, drawstyle="steps-mid")
        ax_w.set(ylabel="ω/Ω", ylim=(-0.02, 1.02), title=f"μ_rel = {mu_rel[a]:g}")
        ax_s.set(ylabel="−d(ω/Ω)/dr (1/mm)", title=f"strain rate, μ_rel = {mu_rel[a]:g}")
        if len(fill_height) <= 12:
            ax_w.legend(fontsize=7, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("r (mm)")
    shown = "" if rows == len(mu_rel) else f" (first {rows} of {len(mu_rel)} μ_rel shown)"
    fig.suptitle(f"fluctuating band model, {results[0].slips} slips per point; "
                 f"band = ±2 s.e.{shown}", fontsize=10)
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


def piv_profile(r, omega_norm, err_norm, flag, lag, source: str,
                truth_norm=None) -> plt.Figure:
    """omega/Omega with error bars (and the truth of a synthetic scene), the strain rate,
    and the lag used per ring."""
    fig, (ax_w, ax_s, ax_l) = plt.subplots(
        3, 1, figsize=(7, 8), sharex=True, constrained_layout=True,
        gridspec_kw={"height_ratios": [3, 2, 1]})
    ok = flag == 0
    ax_w.errorbar(r[ok], omega_norm[ok], yerr=2 * err_norm[ok], fmt="o", ms=3, capsize=2,
                  label="PIV (±2 s.e.)")
    if truth_norm is not None:
        ax_w.plot(r, truth_norm, "k-", lw=0.8, label="synthetic truth")
    if (~ok).any():
        ax_w.plot(r[~ok], np.zeros((~ok).sum()), "rx", label="flagged ring")
    ax_w.set(ylabel="ω/Ω", title=f"surface profile: {source}")
    ax_w.legend(fontsize=8)
    mid, rate, rate_err = strain_rate(r[ok], omega_norm[ok], err_norm[ok])
    ax_s.errorbar(mid, rate, yerr=2 * rate_err, fmt="s", ms=3, capsize=2)
    ax_s.set(ylabel="−d(ω/Ω)/dr (1/mm)")
    ax_l.semilogy(r[ok], lag[ok], "k.", drawstyle="steps-mid")
    ax_l.set(xlabel="r (mm)", ylabel="lag (frames)")
    return fig


def strain_rate(r, omega, err):
    """−dω/dr between neighbouring points, with its propagated error."""
    dr = np.diff(r)
    return (0.5 * (r[1:] + r[:-1]), -np.diff(omega) / dr,
            np.hypot(err[1:], err[:-1]) / dr)


def piv_series(t, r, omega_norm) -> plt.Figure:
    """omega/Omega over time and radius (time-resolved PIV), and its course at a few radii
    (switching between wall zones, the paper's Fig. 5, shows there)."""
    fig, (ax_map, ax_t) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    mesh = ax_map.pcolormesh(r, t, omega_norm, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax_map, label="ω/Ω")
    ax_map.set(xlabel="r (mm)", ylabel="t (s)", title="time-resolved surface profile")
    for k in np.linspace(0, len(r) - 1, 4).astype(int):
        ax_t.plot(t, omega_norm[:, k], "o-", ms=3, label=f"r = {r[k]:.1f} mm")
    ax_t.set(xlabel="t (s)", ylabel="ω/Ω", title="at four radii")
    ax_t.legend(fontsize=8)
    return fig
