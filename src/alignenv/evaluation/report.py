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
    EpisodeResult,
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
    """One row per (policy name, summary); angles in mrad, times in s."""
    th_cols = [threshold_key(t) for t in thresholds]
    head = ["policy", "RMS final [mrad]", "median", "p90", "RMS tilt", "RMS heading",
            "RMS 1-sigma", "RMS Lipton ref", "median ratio"]
    head += [f"median t({t * 1e3:g} mrad) [s] (reached)" for t in thresholds]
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
              "ratio = achieved / Lipton reference of the same flight.", "",
              markdown_table(rows, thresholds)]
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
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_misalignment_vs_time(path: Path, named: Sequence[tuple[str, dict[str, Any]]]) -> Path:
    """RMS over episodes of the true error, with the filter's 1-sigma and the Lipton reference."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5))
    for i, (name, s) in enumerate(named):
        ser = s["series"]
        c = f"C{i % 10}"
        t = np.asarray(ser["t"])
        ax.semilogy(t, np.asarray(ser["misalignment"]) * 1e3, color=c, lw=2,
                    label=f"{name}: true error (RMS)")
        ax.semilogy(t, np.asarray(ser["sigma"]) * 1e3, color=c, lw=1, ls=":",
                    label=f"{name}: filter 1-sigma (RMS)")
        ax.semilogy(t, np.asarray(ser["lipton"]) * 1e3, color=c, lw=1, ls="--",
                    label=f"{name}: Lipton reference (RMS)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("whole-angle misalignment [mrad]")
    ax.set_title("Misalignment versus time (RMS over episodes)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=1 if len(named) < 3 else 2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(path: Path, named: Sequence[tuple[str, dict[str, Any]]]) -> Path:
    """Bars: RMS final misalignment per policy; markers: RMS Lipton reference and 1-sigma."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(named) + 3), 4.5))
    x = np.arange(len(named))
    err = [s["rms_final_misalignment"] * 1e3 for _, s in named]
    p90 = [s["p90_final_misalignment"] * 1e3 for _, s in named]
    ref = [s["rms_lipton_reference"] * 1e3 for _, s in named]
    sig = [s["rms_final_sigma"] * 1e3 for _, s in named]
    ax.bar(x, err, color="C0", label="RMS final true error")
    ax.scatter(x, p90, marker="_", s=400, color="k", label="90th percentile", zorder=3)
    ax.scatter(x, ref, marker="D", color="C3", label="RMS Lipton reference", zorder=3)
    ax.scatter(x, sig, marker="o", color="C2", label="RMS filter 1-sigma", zorder=3)
    ax.set_yscale("log")
    ax.set_xticks(x, [n for n, _ in named], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("final misalignment [mrad]")
    ax.set_title("Policy comparison")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_example_flight(path: Path, result: EpisodeResult, name: str) -> Path:
    """Ground track, bank angle, load factor and misalignment of one episode."""
    plt = _plt()
    s = result.series
    t = np.asarray(s["t"])
    fig, axs = plt.subplots(2, 2, figsize=(10, 7))
    ax = axs[0, 0]
    ax.plot(np.asarray(s["east"]) / 1e3, np.asarray(s["north"]) / 1e3)
    ax.plot([s["east"][0] / 1e3], [s["north"][0] / 1e3], "go", label="start")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_title("ground track")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    axs[0, 1].plot(t, np.degrees(s["bank"]))
    axs[0, 1].set_ylabel("bank [deg]")
    axs[1, 0].plot(t, s["load_factor"])
    axs[1, 0].set_ylabel("load factor [g]")
    ax = axs[1, 1]
    ax.semilogy(t, np.asarray(s["misalignment"]) * 1e3, label="true error")
    ax.semilogy(t, np.asarray(s["sigma"]) * 1e3, ":", label="filter 1-sigma")
    ax.semilogy(t, np.asarray(s["lipton"]) * 1e3, "--", label="Lipton reference")
    ax.set_ylabel("misalignment [mrad]")
    ax.legend(fontsize=8)
    for a in (axs[0, 1], axs[1, 0], axs[1, 1]):
        a.set_xlabel("time [s]")
        a.grid(True, alpha=0.3)
    fig.suptitle(f"{name}: seed {result.seed}, final error "
                 f"{result.final_misalignment * 1e3:.3f} mrad ({result.termination_reason})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out: Path, title: str, meta: dict[str, Any],
                 results: dict[str, tuple[list[EpisodeResult], dict[str, Any]]],
                 thresholds: Sequence[float], json_path: Path | None = None,
                 stem: str = "report") -> dict[str, Path]:
    """Write ``<stem>.json``, ``<stem>.md`` and the PNG plots into *out*; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    named = [(name, summ) for name, (_, summ) in results.items()]
    paths: dict[str, Path] = {}
    paths["misalignment_vs_time"] = plot_misalignment_vs_time(
        out / "misalignment_vs_time.png", named)
    paths["comparison"] = plot_comparison(out / "comparison.png", named)
    for name, (eps, _) in results.items():
        if eps:
            key = "example_flight" if len(results) == 1 else f"example_flight_{slug(name)}"
            paths[key] = plot_example_flight(out / f"{key}.png", eps[0], name)
    md = markdown_report(title, meta, named, thresholds, [str(p) for p in paths.values()])
    paths["markdown"] = out / f"{stem}.md"
    paths["markdown"].write_text(md)
    return paths
