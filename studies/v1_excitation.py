"""Why the learned v1 flights work: what they excite, and which states they separate from
the heading (issue 17, Must show 4).

Velocity matching sees the slave's attitude error ``psi`` through the velocity error it
builds, ``d(dv)/dt = f_n x psi + C_ns df_s + ...`` (the specific force ``f_n`` in NED; the
velocity-matching form of Lipton's vector matching, eq. 2.4-21).  The tilt is seen through
gravity at once; the heading ``psi_D`` only through the *horizontal* specific force
``f_h``: its information rate is proportional to ``|f_h|^2`` (``|f_n x e_D|^2``).  But
``f_h x psi_D`` has the same form as the horizontal part of a constant accelerometer error
in slave axes carried along by the attitude, so a flight also has to *change* ``f_h``
relative to the slave's axes (turn reversals, load-factor changes) to separate the heading
from the accelerometer's bias, scale and cross-coupling states.

This study flies each policy on the same seeds as one batch (v1, information bound on,
instrument frame) and reads at every agent step (5 Hz) the information bound's filter
(``AlignmentBatch.bound``: the estimator's model with the truth's message noise, along the
flight; docs/estimation.md):

- the excitation: bank angle, the lateral specific force ``f_lat = f_h . r`` (``r`` the
  unit vector to the right of the ground track; a right turn has ``f_lat > 0``), and its
  running integral ``int |f_h|^2 dt`` [g^2 s];
- the bound's 1-sigma of the instrument-frame heading ``h x`` (``h``: the NED-down row of
  ``C_ni J``, J = ``NavFilterBatch.frame_jacobian("instrument")``) and tilt;
- per state block k, the share of the heading variance that knowing block k exactly would
  remove (the squared multiple correlation of the heading with the block):

      R2_k = (h P_.k) P_kk^-1 (P_k. h^T) / (h P h^T)

  A block with a large R2_k is what the heading is still confounded with; a maneuver that
  separates the two drives R2_k down as it drives the heading sigma down.

    python studies/v1_excitation.py reports/v1_excitation               # about 4 min
    python studies/v1_excitation.py reports/v1_excitation --episodes 16 \\
        --policies models/v1 baseline:s_turn baseline:wing_rock

Seeds 100000.. by default (the README's evaluation seeds: nothing is trained or selected
here, the study only looks at the flights the README scores).  Writes ``results.json``,
``results.md`` and ``excitation.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "alignenv/TransferAlign-v1"
POLICIES = ("models/v1", "baseline:s_turn")
#: The blocks whose R2 is reported (the attitude and velocity blocks are the heading's own
#: and the INS's; the rest are the candidates the heading can be confused with).
BLOCKS = ("accel_bias", "accel_scale", "accel_cross", "gyro_bias", "gyro_scale", "gyro_cross",
          "mounting", "latency", "lever_arm", "flexure", "droop", "master_attitude",
          "master_velocity")
TIMES = (5.0, 10.0, 20.0, 30.0, 60.0)
G = 9.80665


#: The error components analysed: rows of the NED error ``e_n = C_nb e`` (first order).
COMPONENTS = {"heading": [2], "tilt": [0, 1]}


def ned_rows(filt: Any, frame: str = "instrument") -> np.ndarray:
    """(N, 3, n): ``H`` with ``H x`` = the frame's error rotation vector in NED axes
    (``e_n = C_nb e``, e = ``J x``; first order)."""
    return filt.ins.C_nb @ filt.frame_jacobian(frame)


def explained_share(P: np.ndarray, H: np.ndarray, block: slice) -> np.ndarray:
    """(N,) the share of ``tr(H P H^T)`` that knowing the states of *block* exactly would
    remove: ``tr(H P_.k P_kk^-1 P_k. H^T) / tr(H P H^T)`` (for one row, the squared
    multiple correlation R2 of ``H x`` with the block)."""
    PH = P @ np.swapaxes(H, 1, 2)                      # (N, n, m)
    total = np.einsum("nmi,nim->n", H, PH)
    c = PH[:, block, :]                                # (N, k, m): cov(block, H x)
    Pkk = P[:, block, block]
    gain = np.linalg.solve(Pkk + 1e-30 * np.eye(Pkk.shape[-1]), c)
    return np.einsum("nkm,nkm->n", c, gain) / total


def lateral_force(f_n: np.ndarray, v_n: np.ndarray) -> np.ndarray:
    """(N,) the horizontal specific force to the right of the ground track [m/s^2]."""
    u = v_n[:, :2] / np.linalg.norm(v_n[:, :2], axis=1, keepdims=True)
    right = np.stack([-u[:, 1], u[:, 0]], axis=1)
    return np.einsum("ni,ni->n", f_n[:, :2], right)


def fly(spec: str, seeds: list[int], duration: float) -> dict[str, np.ndarray]:
    """Fly *spec* on *seeds* as one batch; per agent step the excitation and the bound's
    heading and R2 series, each (steps, N)."""
    from alignenv.evaluation.episodes import batch_actions, fly_batch, make_vector_env
    from alignenv.evaluation.policies import build_policy, parse_policy
    from alignenv.evaluation.runner import make_env

    kwargs = {"information_bound": True, "error_frame": "instrument", "duration": duration}
    single = make_env(ENV_ID, kwargs)          # what the policy is built against
    policy = build_policy(parse_policy(spec), single)
    venv = make_vector_env(ENV_ID, len(seeds), kwargs)
    rec: dict[str, list[np.ndarray]] = defaultdict(list)

    def read(info: dict[str, Any]) -> None:
        batch = venv.unwrapped.batch
        ins = batch.bound.ins
        C = ins.C_nb
        rec["t"].append(np.asarray(info["time"], dtype=float))
        rec["bank"].append(np.degrees(np.arctan2(C[:, 2, 1], C[:, 2, 2])))
        rec["f_lat"].append(lateral_force(ins.f_n, ins.v_n) / G)
        rec["f_h2"].append(np.sum(ins.f_n[:, :2] ** 2, axis=1) / G**2)
        rec["load_factor"].append(np.linalg.norm(ins.f_n, axis=1) / G)
        for src, filt in (("filter", batch.filter), ("bound", batch.bound)):
            P, H_all = filt.P, ned_rows(filt)
            for comp, rows in COMPONENTS.items():
                H = H_all[:, rows, :]
                rec[f"{src}:sigma_{comp}"].append(np.sqrt(np.einsum(
                    "nmi,nij,nmj->n", H, P, H)))
                for blk in BLOCKS:
                    rec[f"{src}:{comp}:R2_{blk}"].append(
                        explained_share(P, H, filt.blocks[blk]) if blk in filt.blocks
                        else np.full(len(P), np.nan))
        e_n = np.einsum("nij,nj->ni", C, batch.error_axes("instrument"))
        rec["error_heading"].append(np.abs(e_n[:, 2]))
        rec["error_tilt"].append(np.linalg.norm(e_n[:, :2], axis=1))
        rec["track"].append(np.arctan2(ins.v_n[:, 1], ins.v_n[:, 0]))

    fly_batch(venv, batch_actions(policy, venv.single_action_space.shape[0]), seeds,
              on_step=lambda obs, a, r, running, info: read(info), on_reset=read)
    venv.close()
    single.close()
    out = {k: np.array(v) for k, v in rec.items()}
    dt = np.diff(out["t"], axis=0, prepend=out["t"][:1])
    out["f_h2_integral"] = np.cumsum(out["f_h2"] * dt, axis=0)
    turn = np.abs(np.diff(np.unwrap(out["track"], axis=0), axis=0, prepend=out["track"][:1]))
    out["turned_deg"] = np.degrees(np.cumsum(turn, axis=0))
    return out


def reversals(bank: np.ndarray, t: np.ndarray, level: float = 30.0) -> list[float]:
    """Times [s] at which one seed's bank crosses from beyond +-*level* deg to beyond the
    other sign's."""
    out, side = [], 0
    for ti, b in zip(t, bank, strict=True):
        s = 1 if b > level else -1 if b < -level else 0
        if s and side and s != side:
            out.append(float(ti))
        side = s or side
    return out


SOURCES = {"filter": "the estimator", "bound": "the information bound"}


def _med(x: np.ndarray) -> float:
    return float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan")


def _at(s: dict[str, np.ndarray], src: str, comp: str, i: int) -> dict[str, Any]:
    r2 = {b: _med(s[f"{src}:{comp}:R2_{b}"][i]) for b in BLOCKS}
    return {"sigma_mrad": _med(s[f"{src}:sigma_{comp}"][i]) * 1e3,
            "R2": dict(sorted(((b, v) for b, v in r2.items() if np.isfinite(v)),
                              key=lambda kv: -kv[1]))}


def summary(series: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """Per policy, at each of :data:`TIMES` within the flight (medians over the seeds):
    the excitation so far, the true heading and tilt errors, and per source and component
    the 1-sigma and the blocks' R2 (largest first); and every seed's bank reversals."""
    res: dict[str, Any] = {}
    for name, s in series.items():
        t = s["t"][:, 0]
        rows = {}
        for T in (T for T in TIMES if T <= t[-1] + 1e-9):
            i = int(np.argmin(np.abs(t - T)))
            rows[f"{T:g}"] = {
                "f_h2_integral_g2s": _med(s["f_h2_integral"][i]),
                "turned_deg": _med(s["turned_deg"][i]),
                **{f"error_{c}_mrad": _med(s[f"error_{c}"][i]) * 1e3 for c in COMPONENTS},
                **{src: {c: _at(s, src, c, i) for c in COMPONENTS} for src in SOURCES}}
        rev = [reversals(s["bank"][:, j], t) for j in range(s["bank"].shape[1])]
        first = [r[0] if r else np.inf for r in rev]
        after = t > min(2.0, t[-1] / 2)                 # after the roll-in
        lo, hi = np.percentile(s["load_factor"][after], [5, 95], axis=0)
        res[name] = {"at": rows, "reversals_s": rev,
                     "load_factor_5_95": [float(np.median(lo)), float(np.median(hi))],
                     "median_first_reversal_s": float(np.median(first)),
                     "median_reversals": float(np.median([len(r) for r in rev]))}
    return res


def markdown(res: dict[str, Any], seeds: list[int]) -> str:
    lines = [f"# What the v1 flights excite ({len(seeds)} seeds {seeds[0]}..{seeds[-1]}, "
             "instrument frame)", "",
             "Medians over the seeds.  `int f_h^2`: running integral of the horizontal "
             "specific force squared [g^2 s]; `turned`: the ground track's accumulated "
             "change of direction [deg]; `true`: the true error of the component [mrad]; "
             "per source (the estimator's P, the information bound's P) the component's "
             "1-sigma [mrad] and R2: the share of its variance that knowing a block exactly "
             "would remove (the three largest).", ""]
    for src, title in SOURCES.items():
        lines += [f"## {title.capitalize()}", "",
                  "| policy | t [s] | int f_h^2 | turned | heading: true, 1-sigma | "
                  "largest R2 | tilt: true, 1-sigma | largest R2 |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, r in res.items():
            for T, row in r["at"].items():
                cells = []
                for c in COMPONENTS:
                    x = row[src][c]
                    cells.append(f"{row[f'error_{c}_mrad']:.2f}, {x['sigma_mrad']:.2f}")
                    cells.append(", ".join(f"{b} {v:.2f}" for b, v in list(x["R2"].items())[:3]))
                lines.append(f"| `{name}` | {T} | {row['f_h2_integral_g2s']:.1f} | "
                             f"{row['turned_deg']:.0f} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["Bank reversals (from beyond 30 deg on one side to beyond 30 deg on the "
              "other): " + "; ".join(
                  f"`{n}` median {r['median_reversals']:.0f}, the first at "
                  f"{r['median_first_reversal_s']:.1f} s (median; seed {seeds[0]}: "
                  + ", ".join(f"{x:.1f}" for x in r["reversals_s"][0]) + " s)"
                  for n, r in res.items()),
              "", "Load factor |f|/g after the roll-in (t > 2 s), 5th-95th percentile over "
              "the flight (median over the seeds): " + "; ".join(
                  f"`{n}` {r['load_factor_5_95'][0]:.2f}-{r['load_factor_5_95'][1]:.2f}"
                  for n, r in res.items())]
    return "\n".join(lines) + "\n"


def plot(series: dict[str, dict[str, np.ndarray]], path: Path, top: int = 3,
         src: str = "filter") -> None:
    """Six panels against time.  Top: the first seed's bank, and its lateral specific
    force with the load factor ``|f|``.
    Middle, heading and tilt: the estimator's 1-sigma (solid: median, band: 10-90 %), the
    bound's (dashed) and the true error (dotted), medians over the seeds.  Bottom: the
    *src*'s R2 of the *top* blocks that explain most of each component at 10 s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from alignenv.evaluation.report import policy_colors

    names = list(series)
    colors = policy_colors(names)
    fig, ax = plt.subplots(3, 2, figsize=(13, 10), sharex=True)
    for name in names:
        s, c = series[name], colors[name]
        t = s["t"][:, 0]
        ax[0, 0].plot(t, s["bank"][:, 0], color=c, label=name)
        ax[0, 1].plot(t, s["f_lat"][:, 0], color=c, label=f"{name}: lateral")
        ax[0, 1].plot(t, s["load_factor"][:, 0], color=c, ls="--", label=f"{name}: |f|")
        i10 = int(np.argmin(np.abs(t - 10.0)))
        for j, comp in enumerate(COMPONENTS):
            lo, med, hi = np.percentile(s[f"filter:sigma_{comp}"] * 1e3, [10, 50, 90], axis=1)
            ax[1, j].fill_between(t, lo, hi, color=c, alpha=0.15, lw=0)
            ax[1, j].plot(t, med, color=c, label=f"{name}: estimator 1-sigma")
            ax[1, j].plot(t, np.median(s[f"bound:sigma_{comp}"] * 1e3, axis=1), color=c,
                          ls="--", label=f"{name}: bound 1-sigma")
            ax[1, j].plot(t, np.median(s[f"error_{comp}"] * 1e3, axis=1), color=c, ls=":",
                          label=f"{name}: true error")
            at10 = {b: _med(s[f"{src}:{comp}:R2_{b}"][i10]) for b in BLOCKS}
            best = sorted((b for b in at10 if np.isfinite(at10[b])), key=lambda k: -at10[k])
            for b, ls in zip(best[:top], ("-", "--", ":"), strict=False):
                ax[2, j].plot(t, np.nanmedian(s[f"{src}:{comp}:R2_{b}"], axis=1), color=c,
                              ls=ls, label=f"{name}: {b}")
    n = next(iter(series.values()))["bank"].shape[1]
    ax[0, 0].set_ylabel("bank [deg] (first seed)")
    ax[0, 1].set_ylabel("specific force [g] (first seed)\nlateral (> 0: right), |f|")
    for a in ax[0]:
        a.axhline(0, color="0.6", lw=0.5)
        a.legend(fontsize=8, loc="upper right")
    for j, comp in enumerate(COMPONENTS):
        ax[1, j].set_yscale("log")
        ax[1, j].set_ylabel(f"{comp} [mrad] (median of {n} seeds)")
        ax[1, j].legend(fontsize=7, loc="upper right")
        ax[2, j].set_ylabel(f"share of the {comp} variance (R2,\n{SOURCES[src]})")
        ax[2, j].set_ylim(0, 1)
        ax[2, j].legend(fontsize=7, loc="upper right", ncol=2)
        ax[2, j].set_xlabel("time [s]")
    fig.suptitle("TransferAlign-v1: what the flights excite and what limits each error "
                 "component (instrument frame)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--seed", type=int, default=100_000)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--policies", nargs="+", default=list(POLICIES))
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error(f"--episodes={a.episodes} is invalid; allowed: int >= 1")
    sys.path.insert(0, str(ROOT / "src"))
    seeds = list(range(a.seed, a.seed + a.episodes))
    series = {Path(p).name if not p.startswith("baseline:") else p.split(":", 1)[1]:
              fly(p, seeds, a.duration) for p in a.policies}
    res = summary(series)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(
        {"seeds": [seeds[0], seeds[-1]], "policies": a.policies, "summary": res}, indent=1)
        + "\n")
    md = markdown(res, seeds)
    (a.out / "results.md").write_text(md)
    plot(series, a.out / "excitation.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
