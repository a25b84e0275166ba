"""The thesis' figures regenerated from the theory functions (matplotlib, Agg canvas only).

Figures 2-8, 2-17, 2-20, 2-23, 2-26, 3-3 and 4-4 of Lipton (1967).  Each
``figure_*`` function returns a :class:`matplotlib.figure.Figure` built on an
Agg canvas (no pyplot, no window, the global backend is left alone);
:func:`save_all` writes them as PNG files.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .composite import composite_misalignment_ms, composite_quality_factor
from .constants import ARCMIN, DEG, MILE, MPH
from .multi_system import multi_system_posterior_var
from .rotations import axis_angle_from_whole_angle
from .techniques import coriolis_deflection_per_speed, path_radius_deflection
from .vector_seeker import equal_misalignment_mismatch, triad_magnitude_ratio

__all__ = [
    "figure_2_8",
    "figure_2_17",
    "figure_2_20",
    "figure_2_23",
    "figure_2_26",
    "figure_3_3",
    "figure_4_4",
    "FIGURES",
    "save_all",
]


def _new(figsize: tuple[float, float] = (6.4, 4.6)) -> tuple[Figure, Axes]:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def figure_2_8() -> Figure:
    """Figure 2-8: phi_i as a function of Phi for fixed psi_i (eq. 2.4-7)."""
    fig, ax = _new()
    P = np.linspace(0, np.pi, 361)
    for psi in (15, 30, 45, 60, 75, 90):
        ax.plot(P / DEG, axis_angle_from_whole_angle(P, psi * DEG) / DEG, label=f"psi = {psi} deg")
    ax.set(xlabel="whole angle Phi [deg]", ylabel="axis angle phi_i [deg]",
           title="Fig. 2-8  sin(phi/2) = sin(psi) sin(Phi/2)  (eq. 2.4-7)", xlim=(0, 180),
           ylim=(0, 180))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def figure_2_17() -> Figure:
    """Figure 2-17: the orientation factor ``1 - sum cos^4 psi_i`` of eq. 2.4-66 over one octant."""
    fig, ax = _new()
    az = np.linspace(0, 90, 181) * DEG
    el = np.linspace(0, 90, 181) * DEG
    A, E = np.meshgrid(az, el)
    u = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)
    f = 1.0 - np.sum(u ** 4, axis=-1)
    cs = ax.contourf(A / DEG, E / DEG, f, levels=np.linspace(0, 2 / 3, 15), cmap="viridis")
    ax.contour(A / DEG, E / DEG, f, levels=[0.1, 0.3, 0.5, 0.6], colors="w", linewidths=0.6)
    fig.colorbar(cs, ax=ax, label="1 - sum cos^4 psi_i")
    ax.plot(45, np.arcsin(1 / np.sqrt(3)) / DEG, "r*", ms=10, label="triad centre (max 2/3)")
    ax.set(xlabel="azimuth of V in the triad [deg]", ylabel="elevation of V [deg]",
           title="Fig. 2-17  triad scale-factor weight (eq. 2.4-66)")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def figure_2_20() -> Figure:
    """Figure 2-20: triad versus single-instrument magnitude error, bounds of eq. 2.4-70."""
    fig, ax = _new()
    r = np.logspace(-2, 2, 300)
    up = triad_magnitude_ratio(r, np.array([0.0, np.pi / 2, np.pi / 2]))
    lo = triad_magnitude_ratio(r, np.full(3, np.arccos(1 / np.sqrt(3))))
    ax.semilogx(r, up, label="upper bound: V on an instrument axis")
    ax.semilogx(r, lo, label="lower bound: V at the triad centre")
    ax.fill_between(r, lo, up, alpha=0.15)
    ax.axhline(1 / 3, ls=":", c="k", lw=0.8)
    ax.set(xlabel="r = sigma_da1 / (sigma_a0 / V)", ylabel="mean-square ratio triad / single",
           title="Fig. 2-20  magnitude estimation, triad vs single instrument (eq. 2.4-70)",
           ylim=(0, 1.05))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def figure_2_23() -> Figure:
    """Figure 2-23: orthogonality error and instrument mismatch causing equal misalignment."""
    fig, ax = _new()
    e = np.linspace(1e-4, 0.1, 300)
    ax.plot(100 * e, 100 * equal_misalignment_mismatch(e), label="thesis (2.4-79 = 2.4-80)")
    ax.plot(100 * e, 100 * equal_misalignment_mismatch(e, model="worst"), "--",
            label="exact geometry, worst signs")
    ax.plot(100 * e, 100 * equal_misalignment_mismatch(e, model="rms"), ":",
            label="exact geometry, mean square")
    ax.plot([2], [100 * equal_misalignment_mismatch(0.02)], "ko")
    ax.annotate("2 % <-> 3 % (text)", (2, 100 * equal_misalignment_mismatch(0.02)),
                xytext=(3.5, 1.5), fontsize=8, arrowprops=dict(arrowstyle="->"))
    ax.set(xlabel="orthogonality error 100 (1 - theta / 90 deg) [%]",
           ylabel="instrument mismatch 100 (n - 1) [%]",
           title="Fig. 2-23  null-seeking pair: equal-misalignment curve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def figure_2_26() -> Figure:
    """Figure 2-26: composite misalignment for two-vector measurement, sqrt of eq. 2.4-96."""
    fig, ax = _new()
    th = np.linspace(10, 170, 321) * DEG
    for n in (1, 2, 3, 5, 10):
        ax.semilogy(th / DEG, composite_quality_factor(n, th), label=f"n = {n} (2.4-96)")
    for n in (1, 5):
        cones = np.sqrt(composite_misalignment_ms(1.0, n * n, th, model="cones"))
        ax.semilogy(th / DEG, cones, "k:", lw=0.9, label="cone model" if n == 1 else None)
    ax.set(xlabel="angle between the measured vectors theta [deg]",
           ylabel="RMS Phi / RMS alpha (better measurement)",
           title="Fig. 2-26  composite misalignment, two-vector measurement")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def figure_3_3() -> Figure:
    """Figure 3-3: deflection of the vertical by horizontal speed and path radius of curvature."""
    fig, ax = _new()
    v = np.logspace(0, 3.3, 300)  # mph
    for radius_mi in (0.1, 1, 10, 100, 1000):
        ax.loglog(v, path_radius_deflection(v * MPH, radius_mi * MILE) / ARCMIN,
                  label=f"radius {radius_mi:g} mi")
    cor = coriolis_deflection_per_speed(90 * DEG) * v * MPH / ARCMIN
    ax.loglog(v, cor, "k--", label="Coriolis, constant velocity (lat 90 deg)")
    ax.plot([5], [path_radius_deflection(5 * MPH, MILE) / ARCMIN], "ko")
    ax.set(xlabel="horizontal speed [mph]", ylabel="deflection beta [arc min]",
           title="Fig. 3-3  vertical deflection vs speed and path radius", ylim=(1e-2, 1e4))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def figure_4_4() -> Figure:
    """Figure 4-4: posterior variance vs relative noise, eqs. D-9/D-10 (equal systems)."""
    fig, ax = _new()
    r = np.logspace(-2, 2, 300)
    p, _ = multi_system_posterior_var(1.0, 1.0, r)
    ax.semilogx(r, p, label="sigma^2(alpha_hat - alpha) / sigma_alpha^2")
    ax.axhline(0.5, ls=":", c="k", lw=0.8, label="largest improvement: factor 2")
    ax.set(xlabel="sigma_v^2 / sigma_alpha^2", ylabel="relative error variance",
           title="Fig. 4-4  two systems after measuring the angle between them", ylim=(0, 1.05))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


#: File stem -> figure builder.
FIGURES: dict[str, Callable[[], Figure]] = {
    "fig_2_8": figure_2_8,
    "fig_2_17": figure_2_17,
    "fig_2_20": figure_2_20,
    "fig_2_23": figure_2_23,
    "fig_2_26": figure_2_26,
    "fig_3_3": figure_3_3,
    "fig_4_4": figure_4_4,
}


def save_all(out_dir: str | Path, dpi: int = 120) -> list[Path]:
    """Write every figure as ``<out_dir>/fig_X_Y.png``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, build in FIGURES.items():
        fig = build()
        p = out / f"{stem}.png"
        fig.savefig(p, dpi=dpi)
        paths.append(p)
    return paths
