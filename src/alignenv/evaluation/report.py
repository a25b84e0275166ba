"""Reports of evaluated policies: JSON, a Markdown table and PNG plots (matplotlib, Agg)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from alignenv.evaluation.episodes import (
    DEFAULT_THRESHOLDS,
    NEES_DOF,
    NEES_LEVEL,
    EpisodeResult,
    bound_comparison,
    nees_band,
    paired_differences,
    threshold_key,
)


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "policy"


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """NaN/inf -> None (strict JSON)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    return o


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(data), indent=1, default=_json_default,
                               allow_nan=False) + "\n")


def _mrad(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:.3f}"


def _num(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def markdown_table(rows: Sequence[tuple[str, dict[str, Any]]],
                   thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> str:
    """One row per (policy name, summary); angles in mrad, times in s.

    A threshold column gives the median, over the episodes that reached it, of the time
    after which the true error stays at or below the threshold, and the percentage of
    episodes that reached it (``- (0%)``: none did).
    """
    th_cols = [threshold_key(t) for t in thresholds]
    head = ["policy", "RMS final [mrad]", "median", "p90", "RMS tilt", "RMS heading",
            "RMS 1-sigma", "RMS Lipton ref", "median ratio"]
    head += [f"t <= {t * 1e3:g} mrad [s]: median (reached)" for t in thresholds]
    head += ["mean return", "violating episodes", "terminations"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in rows:
        term = {k: v for k, v in s.get("termination_reasons", {}).items() if k != "time_limit"}
        cells = [f"`{name}`", _mrad(s["rms_final_misalignment"]),
                 _mrad(s["median_final_misalignment"]), _mrad(s["p90_final_misalignment"]),
                 _mrad(s["rms_final_tilt"]), _mrad(s["rms_final_heading"]),
                 _mrad(s["rms_final_sigma"]), _mrad(s["rms_lipton_reference"]),
                 _num(s["median_ratio_to_reference"])]
        for k in th_cols:
            frac = s.get(f"fraction_reached_{k[len('time_to_'):]}")
            cells.append(f"{_num(s.get(f'median_{k}'), '{:.1f}')} "
                         f"({_num(None if frac is None else 100 * frac, '{:.0f}')}%)")
        cells += [_num(s["mean_return"], "{:.3f}"), str(s["episodes_with_violations"]),
                  ", ".join(f"{k}: {v}" for k, v in sorted(term.items())) or "none"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def error_frame(meta: dict[str, Any]) -> str:
    """The env's chosen frame of ``misalignment`` and the NEES: its ``error_frame`` kwarg
    (the env's default ``"case"`` when not given)."""
    return str((meta.get("env_kwargs") or {}).get("error_frame", "case"))


def frames_table(rows: Sequence[tuple[str, dict[str, Any]]], frame: str = "case") -> str:
    """One row per (policy name, summary): RMS final true error and RMS 1-sigma of the
    slave's case and instrument frames, the RMS gyro-frame error and 1-sigma [mrad], the mean
    final NEES of the chosen *frame* with its two-sided 95 % chi-square band (dof 3) for
    the number of episodes; ``in band`` says whether the mean lies inside."""
    head = ["policy", "RMS case [mrad]", "RMS 1-sigma case", "RMS instrument [mrad]",
            "RMS 1-sigma instrument", "RMS gyro frame [mrad]", "RMS 1-sigma gyro frame",
            f"mean NEES ({frame}, dof {NEES_DOF})",
            f"{NEES_LEVEL * 100:g}% band (episodes)", "in band"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in rows:
        band = s.get("nees_band")
        inside = s.get("nees_in_band")
        cells = [f"`{name}`", _mrad(s.get("rms_final_error_case")),
                 _mrad(s.get("rms_final_sigma_case")), _mrad(s.get("rms_final_error_instrument")),
                 _mrad(s.get("rms_final_sigma_instrument")),
                 _mrad(s.get("rms_final_gyro_frame_error")),
                 _mrad(s.get("rms_final_gyro_frame_sigma")),
                 _num(s.get("mean_nees_final"), "{:.2f}"),
                 "-" if band is None else f"{band[0]:.2f} .. {band[1]:.2f} ({s['nees_n']})",
                 "-" if inside is None else ("yes" if inside else "no")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_report(title: str, meta: dict[str, Any],
                    rows: Sequence[tuple[str, dict[str, Any]]],
                    thresholds: Sequence[float], plots: Sequence[str]) -> str:
    seeds = meta["seeds"]
    parts = [f"# {title}", "",
             f"- env: `{meta['env_id']}` kwargs `{json.dumps(meta.get('env_kwargs') or {})}`",
             f"- episodes: {len(seeds)}, evaluation seeds {seeds[0]}..{seeds[-1]}"
             if seeds else "- episodes: 0"]
    kinds = {e["name"]: e.get("kind") for e in meta.get("policies", [])}
    seen = {e["name"]: e.get("seen_seeds") or {} for e in meta.get("policies", [])}
    for name, ts in meta.get("train_seeds", {}).items():
        if kinds.get(name) == "baseline":
            continue
        other = {k: v for k, v in seen.get(name, {}).items() if k != "training"}
        parts.append(f"- `{name}` trained on seeds "
                     + ("unknown (no run.json)" if ts is None else f"{ts[0]}..{ts[1]}")
                     + ("; also saw " + ", ".join(f"{k} {a}..{b}" for k, (a, b) in other.items())
                        if other else ""))
    if meta.get("command"):
        parts.append(f"- command: `{meta['command']}`")
    parts += ["", "Final true whole-angle misalignment over the episodes (Lipton §2.4.1); "
              "ratio = achieved / Lipton reference of the same flight; t <= x: median time "
              "after which the true error stays at or below x, over the episodes that got "
              "there (their percentage in brackets).", "",
              markdown_table(rows, thresholds)]
    frame = error_frame(meta)
    parts += [f"The error in two frames (the table above is the env's chosen frame, "
              f"`error_frame` = `{frame}`): the true whole-angle error of the slave's case "
              f"(its mounting) and of its instrument frame (the accelerometer triad's axes, "
              f"which the slave navigates with), each with the filter's RMS 1-sigma; the "
              f"gyro triad's frame relative to the instrument frame; and the mean over the "
              f"episodes of the final NEES e^T P^-1 e of the `{frame}` frame, which a "
              f"consistent filter keeps inside the chi-square band around "
              f"dof = {NEES_DOF}.", "", frames_table(rows, frame)]
    bounds = bound_comparison(meta) if meta.get("policies") else {}
    if bounds:
        parts += ["The information bound (`information_bound`; docs/estimation.md): the "
                  "filter's model with the truth's message noise, run in covariance-only "
                  "mode along each flight, is the best 1-sigma any estimator of that model "
                  "could reach on it. RMS error / RMS bound: 1 for an estimator that "
                  "reaches it; ratio = final error / the bound of the episode's own flight "
                  "(median about 0.89 at the bound); bound / best baseline = per seed, the "
                  "bound of the policy's "
                  "flight over the lowest bound among the baselines' flights of that seed "
                  "(below 1: the policy's flight allows more).", "",
                  "| policy | RMS bound [mrad] | RMS error / RMS bound | "
                  "median error / own bound | median bound / best baseline bound (seeds) |",
                  "|---|---|---|---|---|"]
        for name, b in bounds.items():
            parts.append(f"| `{name}` | {_mrad(b['rms_bound'])} | "
                         f"{_num(b['rms_error_to_rms_bound'])} | "
                         f"{_num(b['median_ratio_to_bound'])} | "
                         f"{_num(b['median_bound_to_best_baseline'], '{:.3f}')} "
                         f"({b['n_paired']}) |")
        parts.append("")
    if len(rows) > 1:
        paired = paired_differences(meta)
        ref = next(iter(paired.values()))["reference"]
        parts += [f"Paired against `{ref}` on the same seeds: d(MS) = mean of "
                  f"e^2 - e_{{{ref}}}^2 [mrad^2] +- one standard error (negative: the policy "
                  f"ends lower); wins = seeds where the policy ends lower.", "",
                  "| policy | d(MS) [mrad^2] | wins |", "|---|---|---|"]
        for name, _ in rows[1:]:
            d = paired[name]
            dm = "-" if d["d_ms"] is None else f"{d['d_ms'] * 1e6:+.4f}"
            se = "" if d["d_ms_se"] is None else f" +- {d['d_ms_se'] * 1e6:.4f}"
            parts.append(f"| `{name}` | {dm}{se} | {d['wins']}/{d['n']} |")
        parts.append("")
    for p in plots:
        parts.append(f"![{Path(p).stem}]({Path(p).name})")
    return "\n".join(parts) + "\n"


# ------------------------------------------------------------------- plots
BAND_PERCENTILES = (10.0, 50.0, 90.0)
"""The band of the time plots: 10th to 90th percentile over the episodes, median line."""
OVERVIEW_POLICIES = 4
"""Policies in the overview panel of ``misalignment_vs_time.png``: the best few (by RMS
final error) plus the first policy, the reference of the paired differences."""
MAX_POLICY_PANELS = 16
"""Small panels (one per policy, best first) at most; the rest are named in the figure."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def percentile_bands(results: Sequence[EpisodeResult], key: str = "misalignment",
                     q: Sequence[float] = BAND_PERCENTILES) -> dict[str, np.ndarray]:
    """Percentiles *q* over episodes of ``series[key]`` at each step index.

    Like :func:`~alignenv.evaluation.episodes.rms_series`, the steps are those of the
    longest episode and an episode that ended early drops out of the later steps.
    Returns ``t``, ``n`` (episodes at each step) and ``p<q>`` (``p10``, ``p50``,
    ``p90``) as arrays, in the series' units (rad).
    """
    if not results:
        return {"t": np.zeros(0), "n": np.zeros(0, dtype=int),
                **{f"p{v:g}": np.zeros(0) for v in q}}
    longest = max(results, key=lambda r: len(r.series["t"]))
    n = len(longest.series["t"])
    m = np.full((len(results), n), np.nan)
    for i, r in enumerate(results):
        v = np.asarray(r.series[key], dtype=float)
        m[i, :v.size] = v
    out: dict[str, np.ndarray] = {"t": np.asarray(longest.series["t"], dtype=float),
                                  "n": np.sum(np.isfinite(m), axis=0)}
    pct = np.asarray(np.nanpercentile(m, list(q), axis=0))
    for i, level in enumerate(q):
        out[f"p{level:g}"] = pct[i]
    return out


def policy_colors(names: Sequence[str]) -> dict[str, Any]:
    """One colour per policy, by its position in *names* (the same in every plot)."""
    import matplotlib

    n = len(names)
    if n <= 10:
        cols = [matplotlib.colormaps["tab10"](i) for i in range(n)]
    elif n <= 20:
        cols = [matplotlib.colormaps["tab20"](i) for i in range(n)]
    else:
        cmap = matplotlib.colormaps["turbo"]
        cols = [cmap(0.05 + 0.9 * i / (n - 1)) for i in range(n)]
    return dict(zip(names, cols, strict=True))


def _rms_final(item: tuple[str, tuple[list[EpisodeResult], dict[str, Any]]]) -> float:
    v = item[1][1].get("rms_final_misalignment")
    return float("inf") if v is None or not math.isfinite(v) else float(v)


def rank_policies(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]]) -> list[str]:
    """Policy names by ascending RMS final misalignment (the JSON's ``ranking``)."""
    return [n for n, _ in sorted(results.items(), key=_rms_final)]


def overview_policies(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                      k: int = OVERVIEW_POLICIES) -> list[str]:
    """The *k* best policies plus the first one (the paired reference), best first."""
    names = rank_policies(results)[:k]
    first = next(iter(results), None)
    if first is not None and first not in names:
        names.append(first)
    return names


def _plain_log_ticks(ax: Any, minor: bool = False, axis: str = "y") -> None:
    """Log y ticks as plain numbers (0.3, 1, 10) instead of powers of ten; with *minor*,
    the minor ticks too when the axis spans less than about two decades."""
    from matplotlib import ticker

    class Plain(ticker.LogFormatter):
        def __call__(self, x: float, pos: int | None = None) -> str:
            return f"{x:g}" if super().__call__(x, pos) else ""

    a = ax.yaxis if axis == "y" else ax.xaxis
    a.set_major_formatter(Plain())
    if minor:
        a.set_minor_formatter(Plain(labelOnlyBase=False, minor_thresholds=(2, 0.5)))


def _band(ax: Any, t: np.ndarray, b: dict[str, np.ndarray], color: Any, lw: float = 2.0,
          label: str | None = None) -> None:
    ax.fill_between(t, b["p10"] * 1e3, b["p90"] * 1e3, color=color, alpha=0.2, lw=0)
    ax.plot(t, b["p50"] * 1e3, color=color, lw=lw, label=label)


def _style_handles() -> list[Any]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [Line2D([], [], color="0.2", lw=2, label="true error: median"),
            Patch(color="0.2", alpha=0.2, label="true error: 10-90 percentile"),
            Line2D([], [], color="0.2", lw=1.2, ls=":", label="filter 1-sigma: median"),
            Line2D([], [], color="k", lw=1, ls="--", label="Lipton reference: median")]


def _time_panel(ax: Any, eps: Sequence[EpisodeResult], color: Any) -> None:
    err = percentile_bands(eps, "misalignment")
    _band(ax, err["t"], err, color)
    for key, kw in (("sigma", {"color": color, "lw": 1.2, "ls": ":"}),
                    ("lipton", {"color": "k", "lw": 1.0, "ls": "--"})):
        b = percentile_bands(eps, key, q=(50.0,))
        ax.plot(b["t"], b["p50"] * 1e3, **kw)


def misalignment_figure(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                        colors: dict[str, Any] | None = None) -> Any:
    """The figure of ``misalignment_vs_time.png`` (see :func:`plot_misalignment_vs_time`)."""
    plt = _plt()
    colors = colors or policy_colors(list(results))
    ranked = rank_policies(results)
    n_pol = len(ranked)
    title = (f"Misalignment versus time: median over episodes, band 10-90 percentile "
             f"({max((len(e) for e, _ in results.values()), default=0)} episodes)")
    if n_pol <= 1:
        fig, ax = plt.subplots(figsize=(9, 4.8))
        for name in ranked:
            _time_panel(ax, results[name][0], colors[name])
            ax.set_title(name, fontsize=10)
        ax.set_yscale("log")
        _plain_log_ticks(ax, minor=True)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("whole-angle misalignment [mrad]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(handles=_style_handles(), fontsize=8, loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.suptitle(title, fontsize=11)
        fig.tight_layout()
        return fig
    shown = ranked[:MAX_POLICY_PANELS]
    ncols = min(4, len(shown))
    nrows = -(-len(shown) // ncols)
    height, width = 4.2 + 2.4 * nrows, 3.1 * ncols + 3.0
    fig = plt.figure(figsize=(width, height))
    gs = fig.add_gridspec(1 + nrows, ncols, height_ratios=[1.9] + [1.0] * nrows,
                          hspace=0.45, wspace=0.1, left=0.75 / width, right=1.0 - 2.6 / width,
                          top=1.0 - 0.75 / height, bottom=0.55 / height)
    ov = fig.add_subplot(gs[0, :])
    first = next(iter(results))
    lo, hi = math.inf, 0.0
    for name in overview_policies(results):
        s = results[name][1]
        b = percentile_bands(results[name][0], "misalignment", q=(50.0,))
        ov.plot(b["t"], b["p50"] * 1e3, color=colors[name], lw=2,
                label=f"{name}{' (ref)' if name == first else ''}: "
                      f"{_mrad(s.get('rms_final_misalignment'))} / "
                      f"{_mrad(s.get('median_final_misalignment'))}")
        late = b["p50"][b["t"] >= b["t"][0] + 0.25 * (b["t"][-1] - b["t"][0])] * 1e3
        late = late[np.isfinite(late) & (late > 0)]
        if late.size:
            lo, hi = min(lo, float(late.min())), max(hi, float(late.max()))
    if 0.0 < lo <= hi < math.inf:  # fit the last 75%; the initial transient runs off the top
        ov.set_ylim(lo / 1.25, hi * 1.6)
    ov.set_yscale("log")
    _plain_log_ticks(ov, minor=True)
    ov.set_ylabel("true error, median [mrad]")
    ov.set_xlabel("time [s]")
    ov.grid(True, which="both", alpha=0.3)
    which = (f"best {OVERVIEW_POLICIES} of {n_pol} policies by RMS final error and the first "
             f"one (ref)" if n_pol > OVERVIEW_POLICIES else f"all {n_pol} policies")
    ov.set_title(f"{which}; y range fits the last 75% of the flight", fontsize=9)
    ov.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              title="final RMS / median [mrad]", title_fontsize=8)
    axes: list[Any] = []
    for i, name in enumerate(shown):
        ax = fig.add_subplot(gs[1 + i // ncols, i % ncols],
                             sharex=axes[0] if axes else None, sharey=axes[0] if axes else None)
        axes.append(ax)
        _time_panel(ax, results[name][0], colors[name])
        s = results[name][1]
        ax.set_title(f"{i + 1}. {name}: {_mrad(s.get('rms_final_misalignment'))} / "
                     f"{_mrad(s.get('median_final_misalignment'))}", fontsize=8,
                     color=colors[name])
        ax.set_yscale("log")
        _plain_log_ticks(ax)
        ax.grid(True, which="both", alpha=0.25)
        ax.tick_params(labelsize=7)
        if i % ncols:
            ax.tick_params(labelleft=False)
        else:
            ax.set_ylabel("[mrad]", fontsize=8)
        if i + ncols >= len(shown):
            ax.set_xlabel("time [s]", fontsize=8)
    axes[0].legend(handles=_style_handles(), fontsize=7, loc="upper left",
                   bbox_to_anchor=(ncols + 0.04 + 0.12 * (ncols - 1), 1.0),
                   borderaxespad=0.0)
    if len(ranked) > len(shown):
        rest = ranked[len(shown):]
        more = ", ".join(rest[:6]) + (", ..." if len(rest) > 6 else "")
        fig.text(0.07, 0.1 / height, f"{len(rest)} more policies not shown (see the table): "
                 f"{more}", fontsize=7)
    fig.suptitle(title, fontsize=11, y=1.0 - 0.2 / height)
    return fig


def plot_misalignment_vs_time(path: Path,
                              results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                              colors: dict[str, Any] | None = None) -> Path:
    """Median and 10-90 percentile band over episodes of the true error versus time.

    One policy: its band, the median filter 1-sigma and the median Lipton
    reference.  Several: an overview of the best few policies and the first one
    (:func:`overview_policies`), then one small panel per policy, best first (at
    most :data:`MAX_POLICY_PANELS`), each with its band, 1-sigma and reference.
    Log scale, legends outside the data, colours from :func:`policy_colors`.
    """
    fig = misalignment_figure(results, colors)
    fig.savefig(path, dpi=110, bbox_inches="tight")  # legends outside the axes stay in
    _plt().close(fig)
    return path


#: The colour and label of each frame in the frame plots (the same in every figure).
FRAME_STYLE = {"case": ("C0", "case frame"), "instrument": ("C3", "instrument frame"),
               "gyro": ("C2", "gyro triad vs instrument")}
def plot_frame_errors(ax: Any, t: Any, series: dict[str, Any]) -> None:
    """One episode's true error and 1-sigma of both frames, the gyro triad's error against
    the instrument frame and the Lipton reference, against time *t* [s] on *ax* (mrad,
    log scale), from a telemetry series (``misalignment_<frame>``, ``sigma_<frame>``,
    ``gyro_frame_error``, ``lipton``; rad)."""
    for frame in ("case", "instrument"):
        c, lab = FRAME_STYLE[frame]
        ax.semilogy(t, np.asarray(series[f"misalignment_{frame}"]) * 1e3, color=c, lw=2,
                    label=f"{lab}: true error")
        ax.semilogy(t, np.asarray(series[f"sigma_{frame}"]) * 1e3, ":", color=c, lw=1.2,
                    label=f"{lab}: 1-sigma")
    c, lab = FRAME_STYLE["gyro"]
    ax.semilogy(t, np.asarray(series["gyro_frame_error"]) * 1e3, "-.", color=c, lw=1.2,
                label=f"{lab}: true error")
    ax.semilogy(t, np.asarray(series["lipton"]) * 1e3, "--", color="k", lw=1,
                label="Lipton reference")
    ax.legend(fontsize=7, loc="upper right", framealpha=0.8)


#: Fewest episodes for ``nees_vs_time.png``: below this the mean NEES and its band say
#: little (a 10-episode band is 1.68 .. 4.70 for dof 3).
NEES_MIN_EPISODES = 10


def _frame_handles() -> list[Any]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    out = []
    for frame in ("case", "instrument"):
        c, lab = FRAME_STYLE[frame]
        out += [Line2D([], [], color=c, lw=2, label=f"{lab}: true error, median"),
                Patch(color=c, alpha=0.2, label=f"{lab}: 10-90 percentile"),
                Line2D([], [], color=c, lw=1.2, ls=":", label=f"{lab}: filter 1-sigma, median")]
    c, lab = FRAME_STYLE["gyro"]
    out += [Line2D([], [], color=c, lw=1.2, ls="-.", label=f"{lab}: true error, median"),
            Line2D([], [], color=c, lw=1.0, ls=":", label=f"{lab}: filter 1-sigma, median")]
    return out


def _frames_panel(ax: Any, eps: Sequence[EpisodeResult]) -> None:
    for frame in ("case", "instrument"):
        c = FRAME_STYLE[frame][0]
        err = percentile_bands(eps, f"misalignment_{frame}")
        _band(ax, err["t"], err, c)
        sig = percentile_bands(eps, f"sigma_{frame}", q=(50.0,))
        ax.plot(sig["t"], sig["p50"] * 1e3, color=c, lw=1.2, ls=":")
    g = percentile_bands(eps, "gyro_frame_error", q=(50.0,))
    ax.plot(g["t"], g["p50"] * 1e3, color=FRAME_STYLE["gyro"][0], lw=1.2, ls="-.")
    g = percentile_bands(eps, "gyro_frame_sigma", q=(50.0,))
    ax.plot(g["t"], g["p50"] * 1e3, color=FRAME_STYLE["gyro"][0], lw=1.0, ls=":")


def frames_figure(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                  colors: dict[str, Any] | None = None) -> Any:
    """The figure of ``frames_vs_time.png`` (see :func:`plot_frames_vs_time`)."""
    plt = _plt()
    colors = colors or policy_colors(list(results))
    ranked = rank_policies(results)
    shown = ranked[:MAX_POLICY_PANELS]
    ncols = max(1, min(3, len(shown)))
    nrows = max(1, -(-len(shown) // ncols))
    pw, ph = (9.0, 4.8) if len(shown) <= 1 else (4.2, 3.0)
    width, height = pw * ncols + 3.4, ph * nrows + 1.0
    fig, axs = plt.subplots(nrows, ncols, figsize=(width, height), sharex=True, sharey=True,
                            squeeze=False)
    n_eps = max((len(e) for e, _ in results.values()), default=0)
    for i, ax in enumerate(axs.flat):
        if i >= len(shown):
            ax.set_visible(False)
            continue
        name = shown[i]
        eps, s = results[name]
        _frames_panel(ax, eps)
        ax.set_title(f"{i + 1}. {name}: RMS final case {_mrad(s.get('rms_final_error_case'))}"
                     f", instrument {_mrad(s.get('rms_final_error_instrument'))} mrad",
                     fontsize=9 if len(shown) <= 1 else 8, color=colors[name])
        ax.set_yscale("log")
        _plain_log_ticks(ax, minor=len(shown) <= 1)
        ax.grid(True, which="both", alpha=0.3)
        if i % ncols == 0:
            ax.set_ylabel("whole-angle error [mrad]")
        if i + ncols >= len(shown):
            ax.set_xlabel("time [s]")
    if len(ranked) > len(shown):
        rest = ranked[len(shown):]
        fig.text(0.01, 0.005, f"{len(rest)} more policies not shown (see the table): "
                 + ", ".join(rest[:6]) + (", ..." if len(rest) > 6 else ""), fontsize=7)
    fig.suptitle(f"Alignment error of the slave's case and instrument frames versus time: "
                 f"median over episodes, band 10-90 percentile ({n_eps} episodes)",
                 fontsize=11)
    legend_w = 3.3 / width  # the legend's column on the right, outside every panel
    fig.tight_layout(rect=(0.0, 0.02, 1.0 - legend_w, 1.0 - 0.35 / height))
    fig.legend(handles=_frame_handles(), fontsize=8, loc="upper left",
               bbox_to_anchor=(1.0 - legend_w + 0.005, 1.0 - 0.6 / height), borderaxespad=0.0)
    return fig


def plot_frames_vs_time(path: Path,
                        results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                        colors: dict[str, Any] | None = None) -> Path:
    """One panel per policy, best first (at most :data:`MAX_POLICY_PANELS`), on shared log
    axes: the true error of the case frame (blue) and of the instrument frame (red), each
    its median and 10-90 percentile band with the filter's median 1-sigma dotted, and the
    gyro triad's frame error relative to the instrument frame (green, dash-dot; its
    1-sigma dotted; zero, so not drawn, without the filter's cross-coupling states)."""
    fig = frames_figure(results, colors)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def nees_figure(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                colors: dict[str, Any] | None = None, frame: str = "case") -> Any:
    """The figure of ``nees_vs_time.png`` (see :func:`plot_nees_vs_time`)."""
    plt = _plt()
    colors = colors or policy_colors(list(results))
    names = overview_policies(results)
    fig, ax = plt.subplots(figsize=(10, 5))
    counts = set()
    for name in names:
        eps, s = results[name]
        ser = s.get("series") or {}
        t, m, n = (np.asarray(ser.get(k, []), dtype=float) for k in ("t", "nees", "n"))
        if not t.size:
            continue
        counts.update(int(c) for c in n)
        ax.plot(t, m, color=colors[name], lw=1.8,
                label=f"{name}: final {_num(s.get('mean_nees_final'))}")
    if counts:  # the band for the episodes still running at each step
        first = results[names[0]][1]["series"]
        t = np.asarray(first["t"], dtype=float)
        band = np.array([nees_band(int(c)) or (np.nan, np.nan) for c in first["n"]])
        ax.fill_between(t, band[:, 0], band[:, 1], color="0.5", alpha=0.25, lw=0,
                        label=f"{NEES_LEVEL * 100:g}% chi-square band of the mean "
                              f"({min(counts)} episodes)" if len(counts) == 1 else
                              f"{NEES_LEVEL * 100:g}% chi-square band of the mean")
    ax.axhline(NEES_DOF, color="k", lw=1, ls="--", label=f"expected: dof = {NEES_DOF}")
    ax.set_yscale("log")
    _plain_log_ticks(ax, minor=True)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"mean NEES of the {frame} frame [-]")
    ax.grid(True, which="both", alpha=0.3)
    which = ("" if len(names) == len(results) else
             f" (best {OVERVIEW_POLICIES} of {len(results)} policies and the first one)")
    ax.set_title(f"Filter consistency: mean over episodes of e^T P^-1 e, {frame} frame"
                 f"{which}", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              title="policy: mean final NEES", title_fontsize=8)
    fig.tight_layout()
    return fig


def plot_nees_vs_time(path: Path,
                      results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                      colors: dict[str, Any] | None = None, frame: str = "case") -> Path:
    """The mean NEES over the episodes versus time of the best few policies and the first
    (:func:`overview_policies`), with the two-sided 95 % chi-square band of a mean of that
    many episodes (dof 3; it widens where episodes have ended) and the expected value 3."""
    fig = nees_figure(results, colors, frame)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def comparison_figure(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                      colors: dict[str, Any] | None = None) -> Any:
    """The figure of ``comparison.png`` (see :func:`plot_comparison`)."""
    plt = _plt()
    colors = colors or policy_colors(list(results))
    ranked = rank_policies(results)
    first = next(iter(results), None)
    fig, ax = plt.subplots(figsize=(9.5, 1.4 + 0.38 * max(len(ranked), 2)))
    y = np.arange(len(ranked))[::-1]
    for yi, name in zip(y, ranked, strict=True):
        eps, s = results[name]
        finals = np.asarray([e.final_misalignment for e in eps], dtype=float)
        finals = finals[np.isfinite(finals)]
        c = colors[name]
        if finals.size:
            p10, p50, p90 = np.percentile(finals, BAND_PERCENTILES)
            ax.plot([p10 * 1e3, p90 * 1e3], [yi, yi], color=c, lw=5, alpha=0.35,
                    solid_capstyle="butt")
            ax.plot([p50 * 1e3], [yi], marker="|", ms=14, mew=2, color=c)
        if s.get("rms_final_misalignment") is not None:
            ax.plot([s["rms_final_misalignment"] * 1e3], [yi], "o", ms=8, color=c)
        if s.get("rms_lipton_reference") is not None:
            ax.plot([s["rms_lipton_reference"] * 1e3], [yi], "D", ms=6, mfc="none", mec="k")
        if s.get("rms_final_sigma") is not None:
            ax.plot([s["rms_final_sigma"] * 1e3], [yi], "x", ms=6, color="0.35")
        for frame, marker in (("case", "s"), ("instrument", "^")):
            v = s.get(f"rms_final_error_{frame}")
            if v is not None:
                ax.plot([v * 1e3], [yi + 0.22], marker, ms=5, mfc="none",
                        mec=FRAME_STYLE[frame][0])
    ax.set_yticks(y, [f"{n} (ref)" if n == first and len(ranked) > 1 else n for n in ranked],
                  fontsize=8)
    for lab, name in zip(ax.get_yticklabels(), ranked, strict=True):
        lab.set_color(colors[name])
    ax.set_ylim(-0.7, len(ranked) - 0.3)
    ax.set_xscale("log")
    _plain_log_ticks(ax, minor=True, axis="x")
    ax.set_xlabel("final misalignment [mrad]")
    ax.set_title("Final misalignment per policy, best (lowest RMS) first; squares / "
                 "triangles: RMS of the case / instrument frame", fontsize=10)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="o", ls="none", color="0.3", ms=8, label="RMS true error"),
               Line2D([], [], marker="|", ls="none", color="0.3", ms=12, mew=2,
                      label="median true error"),
               Line2D([], [], color="0.3", lw=5, alpha=0.35, label="10-90 percentile"),
               Line2D([], [], marker="D", ls="none", mfc="none", mec="k", ms=6,
                      label="RMS Lipton reference"),
               Line2D([], [], marker="x", ls="none", color="0.35", ms=6,
                      label="RMS filter 1-sigma"),
               Line2D([], [], marker="s", ls="none", mfc="none", mec=FRAME_STYLE["case"][0],
                      ms=5, label="RMS true error, case frame"),
               Line2D([], [], marker="^", ls="none", mfc="none",
                      mec=FRAME_STYLE["instrument"][0], ms=5,
                      label="RMS true error, instrument frame")]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0)
    fig.tight_layout()
    return fig


def plot_comparison(path: Path, results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                    colors: dict[str, Any] | None = None) -> Path:
    """One row per policy, best first: RMS final error (dot), median (tick) and 10-90
    percentile (bar) over the episodes, RMS Lipton reference and RMS filter 1-sigma."""
    fig = comparison_figure(results, colors)
    fig.savefig(path, dpi=110, bbox_inches="tight")  # legends outside the axes stay in
    _plt().close(fig)
    return path


def bound_figure(results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                 colors: dict[str, Any] | None = None) -> Any:
    """The figure of ``bound.png`` (see :func:`plot_bound`)."""
    plt = _plt()
    colors = colors or policy_colors(list(results))
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    lo, hi = math.inf, 0.0
    for name, (eps, _) in results.items():
        pts = np.asarray([(e.information_bound, e.final_misalignment) for e in eps
                          if math.isfinite(e.information_bound)
                          and math.isfinite(e.final_misalignment)], dtype=float)
        if pts.size == 0:
            continue
        pts = pts * 1e3
        ax.plot(pts[:, 0], pts[:, 1], "o", ms=4, alpha=0.6, color=colors[name],
                label=f"{name} (median ratio {np.median(pts[:, 1] / pts[:, 0]):.2f})")
        lo, hi = min(lo, pts.min()), max(hi, pts.max())
    if hi > 0:
        line = np.array([lo / 1.5, hi * 1.5])
        ax.plot(line, line, "k-", lw=1, label="error = bound")
        ax.plot(line, 2 * line, "k--", lw=0.8, label="error = 2 x bound")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log_ticks(ax, minor=True, axis="x")
        _plain_log_ticks(ax, minor=True)
    ax.set_xlabel("information bound of the episode's flight, 1-sigma [mrad]")
    ax.set_ylabel("final true error [mrad]")
    ax.set_title("Final error against the bound of its own flight (one dot per episode);\n"
                 "right: the flight allows less, up: the estimator is further from it",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return fig


def plot_bound(path: Path, results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
               colors: dict[str, Any] | None = None) -> Path:
    """Per episode, the final true error against the information bound of its own flight
    (log-log, the lines error = bound and 2 x bound), one colour per policy."""
    fig = bound_figure(results, colors)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def plot_example_flight(path: Path, result: EpisodeResult, name: str,
                        color: Any = "C0") -> Path:
    """Ground track, altitude, airspeed, bank angle, load factor and misalignment of one
    episode (the misalignment with the filter's 1-sigma and the Lipton reference)."""
    plt = _plt()
    s = result.series
    t = np.asarray(s["t"])
    fig, axs = plt.subplots(2, 3, figsize=(13, 6.8))
    ax = axs[0, 0]
    ax.plot(np.asarray(s["east"]) / 1e3, np.asarray(s["north"]) / 1e3, color=color)
    ax.plot([s["east"][0] / 1e3], [s["north"][0] / 1e3], "o", color="k", ms=5)
    ax.annotate("start", (s["east"][0] / 1e3, s["north"][0] / 1e3), fontsize=8,
                xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_title("ground track", fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    panels = [(axs[0, 1], np.asarray(s["altitude"]), "altitude change [m]"),
              (axs[0, 2], np.asarray(s["airspeed"]), "airspeed [m/s]"),
              (axs[1, 0], np.degrees(s["bank"]), "bank [deg]"),
              (axs[1, 1], np.asarray(s["load_factor"]), "load factor [g]")]
    for a, v, lab in panels:
        a.plot(t, v, color=color)
        a.set_ylabel(lab)
    ax = axs[1, 2]
    plot_frame_errors(ax, t, s)
    _plain_log_ticks(ax)
    ax.set_ylabel("misalignment [mrad]")
    for a in (axs[0, 1], axs[0, 2], axs[1, 0], axs[1, 1], axs[1, 2]):
        a.set_xlabel("time [s]")
        a.grid(True, which="both", alpha=0.3)
    axs[0, 0].grid(True, alpha=0.3)
    fig.suptitle(f"{name}: seed {result.seed} ({result.termination_reason})\nfinal error case "
                 f"{result.final_error_case * 1e3:.3f} mrad (1-sigma "
                 f"{result.final_sigma_case * 1e3:.3f}), instrument "
                 f"{result.final_error_instrument * 1e3:.3f} mrad (1-sigma "
                 f"{result.final_sigma_instrument * 1e3:.3f}), NEES "
                 f"{result.nees_final:.2f}; Lipton reference "
                 f"{result.lipton_reference * 1e3:.3f} mrad",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_report(out: Path, title: str, meta: dict[str, Any],
                 results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                 thresholds: Sequence[float], json_path: Path | None = None,
                 stem: str = "report") -> dict[str, Path]:
    """Write ``<stem>.json``, ``<stem>.md`` and the PNG plots into *out*; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    named = [(name, summ) for name, (_, summ) in results.items()]
    colors = policy_colors(list(results))
    paths: dict[str, Path] = {}
    paths["misalignment_vs_time"] = plot_misalignment_vs_time(
        out / "misalignment_vs_time.png", results, colors)
    paths["comparison"] = plot_comparison(out / "comparison.png", results, colors)
    paths["frames_vs_time"] = plot_frames_vs_time(out / "frames_vs_time.png", results, colors)
    if min((len(e) for e, _ in results.values()), default=0) >= NEES_MIN_EPISODES:
        paths["nees_vs_time"] = plot_nees_vs_time(out / "nees_vs_time.png", results, colors,
                                                  error_frame(meta))
    if any(math.isfinite(e.information_bound) for eps, _ in results.values() for e in eps):
        paths["bound"] = plot_bound(out / "bound.png", results, colors)
    for name, (eps, _) in results.items():
        if eps:
            key = "example_flight" if len(results) == 1 else f"example_flight_{slug(name)}"
            paths[key] = plot_example_flight(out / f"{key}.png", eps[0], name, colors[name])
    md = markdown_report(title, meta, named, thresholds, [str(p) for p in paths.values()])
    paths["markdown"] = out / f"{stem}.md"
    paths["markdown"].write_text(md)
    return paths
