"""Beyond the Lipton reference: does the transfer-alignment filter beat a single vector match?

Issue 5, "Beyond the reference".  A tactical-grade slave (full ``tactical``
error model: white noise, turn-on and Gauss-Markov biases, scale factors,
sensitive-axis cones) against a navigation-grade master, rigid mount, no
lever arm, on recorded f16 flights.  The filter matches specific force and
angular rate at 10 Hz with slave accelerometer and gyro bias states (its
assumed models equal the truth presets); the same filter without bias states
is run for contrast.  Each flight is flown once and replayed with fresh sensor
errors and mounting for every seed.

References, from a :class:`~alignenv.estimation.LiptonReference` fed the
flight's master-frame interval means (of the first seed; the vectors hardly
depend on the seed), defaults (cone model of the sensitive axes, prior 1 deg
per axis, thresholds 1 m/s^2 and 1 deg/s):

* **single match** ``Phi_1(t) = min_k sqrt(E alpha_m^2 + E alpha_s^2)``
  (eq. 3.6-7, Tables 2-2/2-3) over the vectors accepted so far: the rms error
  of the best single vector match, in the two axes normal to its vector (the
  rotation about the vector is not bounded by one match);
* **composite**: the reference's value, eq. 2.4-95 of the best pair (one
  vector plus the prior when the flight offers only one direction).

Reported per maneuver and filter, at 10, 30 and 60 s: the RMS over seeds of
the whole-angle error of the estimate (with its standard error, delta method)
and per slave axis, the RMS of the error normal to the single-match vector
(the like-for-like comparison with Phi_1), the mean filter sigma
``sqrt(tr P_mumu)``, and the ratios to Phi_1 and to the composite.

    python studies/beyond_reference.py                  # 100 seeds, reports/beyond_reference/
    python studies/beyond_reference.py --seeds 30 --out /tmp/br

Writes ``beyond_reference.md`` (the table and the command) and
``beyond_reference.png`` (RMS misalignment vs time with both references; the
filter's whole angle, its error normal to the single-match vector and its
mean sigma).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from alignenv.estimation.filter import FilterConfig
from alignenv.estimation.lipton_reference import LiptonReference
from alignenv.nav.rotations import rotvec_from_dcm
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.sensors import FlexureConfig, MasterInsConfig, MountingConfig, navigation, tactical
from alignenv.sim.flight import record_flight
from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    Schedule,
    Sequence,
    StraightAndLevel,
    STurn,
    WingRock,
)

D = math.radians
CHUNK = 240  # rows per process_rows call (2 s of the f16's 120 Hz simulation)

MANEUVERS: dict[str, tuple[str, Schedule]] = {
    "straight": ("straight and level", StraightAndLevel()),
    "s_turn": ("S-turn +-45 deg, 20 s period", STurn(D(45.0), 20.0)),
    "rock_turn": ("wing rock +-20 deg 0.5 Hz 30 s, then 45 deg turn",
                  Sequence(((WingRock(D(20.0), 0.5), 30.0), (CoordinatedTurn(D(45.0)), 30.0)))),
}
FILTERS: dict[str, tuple[str, ...]] = {
    "bias states": ("accel_bias", "gyro_bias"),
    "no bias states": (),
}


def scenario(states: tuple[str, ...]) -> ScenarioConfig:
    """Tactical slave, navigation master, rigid mount, no lever arm; filter model = truth."""
    zero = (0.0, 0.0, 0.0)
    return ScenarioConfig(
        slave=tactical(), master=MasterInsConfig(imu=navigation()),
        mounting=MountingConfig(lever_arm_m=zero), flexure=FlexureConfig(),
        filter=FilterConfig(states=states, slave_model=tactical(), master_model=navigation(),
                            lever_arm_m=zero))


@dataclass
class References:
    """Per update: single-match Phi_1 [rad] and its vector (master axes), composite [rad]."""

    single: np.ndarray  # (n,)
    single_dir: np.ndarray  # (n, 3)
    composite: np.ndarray  # (n,)
    composite_axes: np.ndarray  # (n, 3)
    mode: list[str]


class SingleMatch:
    """Tracks the best single vector match (eq. 3.6-7) over the accepted vectors."""

    def __init__(self, ref: LiptonReference) -> None:
        self.ref = ref
        self.best = math.inf
        self.direction = np.full(3, np.nan)

    def update(self, f_m: np.ndarray, omega_m: np.ndarray) -> None:
        for kind, v, vmin in (("f", f_m, self.ref.min_specific_force),
                              ("omega", omega_m, self.ref.min_rate)):
            V = float(np.linalg.norm(v))
            if V >= vmin:
                g = sum(self.ref.alpha_ms(kind, v))
                if g < self.best:
                    self.best, self.direction = g, v / V


@dataclass
class Result:
    """Final-error statistics of one (maneuver, filter) over the seeds."""

    err: np.ndarray  # (N, n_updates, 3) error rotation vectors, slave axes
    sigma: np.ndarray  # (N, n_updates) filter sqrt(tr P_mumu)


def run_case(first: np.ndarray, rows: np.ndarray, states: tuple[str, ...], seeds: list[int],
             progress: tqdm | None = None, with_reference: bool = False
             ) -> tuple[Result, References | None]:
    """Replay the flight for every seed; the references from the first seed's vectors."""
    run = AlignmentRun(scenario(states))
    n_up = (rows.shape[0] - 1) // run.filter.M  # the last interval waits for one more sample
    err = np.empty((len(seeds), n_up, 3))
    sig = np.empty((len(seeds), n_up))
    refs: References | None = None
    for i, seed in enumerate(seeds):
        run.reset_sensors(np.random.default_rng(seed), first)
        if with_reference and i == 0:
            lip = LiptonReference(navigation(), tactical())
            one = SingleMatch(lip)
            rs, rd, rc, ra, rm = [], [], [], [], []
        k = 0
        for j in range(0, rows.shape[0], CHUNK):
            run.process_rows(rows[j:j + CHUNK])
            C = run.mounting.C_ms_true
            for u in run.updates:
                err[i, k] = rotvec_from_dcm(u.C_ms_est.T @ C)
                sig[i, k] = u.sigma
                k += 1
                if with_reference and i == 0:
                    lip.update(u.f_m, u.omega_m)
                    one.update(u.f_m, u.omega_m)
                    v = lip.value()
                    rs.append(math.sqrt(one.best))
                    rd.append(one.direction.copy())
                    rc.append(v.whole_angle)
                    ra.append(v.per_axis.copy())
                    rm.append(v.mode)
        assert k == n_up, (k, n_up)
        if with_reference and i == 0:
            refs = References(np.array(rs), np.array(rd), np.array(rc), np.array(ra), rm)
        if progress is not None:
            progress.update(1)
    return Result(err, sig), refs


def rms_se(e2: np.ndarray) -> tuple[float, float]:
    """RMS of squared errors *e2* (N,) and its standard error (delta method)."""
    m = float(np.mean(e2))
    se = float(np.std(e2, ddof=1)) / math.sqrt(e2.size) / (2.0 * math.sqrt(m))
    return math.sqrt(m), se


def summarize(res: Result, refs: References, k: int) -> dict[str, float]:
    """Statistics at update index *k*."""
    e = res.err[:, k]
    whole, whole_se = rms_se(np.sum(e * e, axis=1))
    u = refs.single_dir[k]
    perp2 = np.sum(e * e, axis=1) - (e @ u) ** 2  # slave ~ master axes (1-deg mount error)
    perp, perp_se = rms_se(perp2)
    axes = np.sqrt(np.mean(e * e, axis=0))
    return dict(whole=whole, whole_se=whole_se, perp=perp, perp_se=perp_se,
                x=axes[0], y=axes[1], z=axes[2], sigma=float(np.mean(res.sigma[:, k])),
                single=float(refs.single[k]), composite=float(refs.composite[k]),
                frac_below=float(np.mean(np.sqrt(np.sum(e * e, axis=1)) < refs.single[k])))


def table(stats: list[tuple[str, str, float, dict[str, float]]]) -> str:
    mr = 1e3
    lines = [
        "| maneuver | filter | t [s] | RMS whole angle [mrad] | per axis x, y, z [mrad] "
        "| RMS normal to the single-match vector [mrad] | mean filter sigma [mrad] "
        "| single match Φ₁ [mrad] | composite 2.4-95 [mrad] | whole / Φ₁ | normal / Φ₁ "
        "| whole / composite |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for man, filt, t, s in stats:
        lines.append(
            f"| {man} | {filt} | {t:.0f} | {s['whole'] * mr:.3f} ± {s['whole_se'] * mr:.3f} "
            f"| {s['x'] * mr:.3f}, {s['y'] * mr:.3f}, {s['z'] * mr:.3f} "
            f"| {s['perp'] * mr:.3f} ± {s['perp_se'] * mr:.3f} | {s['sigma'] * mr:.3f} "
            f"| {s['single'] * mr:.3f} | {s['composite'] * mr:.3f} "
            f"| {s['whole'] / s['single']:.2f} ± {s['whole_se'] / s['single']:.2f} "
            f"| {s['perp'] / s['single']:.2f} ± {s['perp_se'] / s['single']:.2f} "
            f"| {s['whole'] / s['composite']:.2f} |")
    return "\n".join(lines)


def plot(path: Path, curves: dict[str, dict[str, tuple[Result, References | None]]],
         dt: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(curves), figsize=(5.2 * len(curves), 4.2), sharey=True)
    axs = np.atleast_1d(axs)
    for ax, (man, by_filter) in zip(axs, curves.items(), strict=True):
        refs = next(r for _, r in by_filter.values() if r is not None)
        for (filt, (res, _)), style in zip(by_filter.items(), ("-", "--"), strict=False):
            t = dt * (np.arange(res.err.shape[1]) + 1)
            ax.semilogy(t, 1e3 * np.sqrt(np.mean(np.sum(res.err ** 2, axis=2), axis=0)), style,
                        color="C0" if style == "-" else "C3", label=f"filter RMS, {filt}")
            if style == "-":
                ax.semilogy(t, 1e3 * np.mean(res.sigma, axis=0), ":", color="C0",
                            label=f"filter mean sigma, {filt}")
                along = np.einsum("nkj,kj->nk", res.err, refs.single_dir)
                normal2 = np.sum(res.err ** 2, axis=2) - along ** 2
                ax.semilogy(t, 1e3 * np.sqrt(np.mean(normal2, axis=0)), "-", color="C1", lw=1.0,
                            label=f"filter RMS normal to the Φ₁ vector, {filt}")
        t = dt * (np.arange(refs.single.size) + 1)
        ax.semilogy(t, 1e3 * refs.single, color="k", lw=1.2, label="Lipton single match Φ₁ (3.6-7)")
        ax.semilogy(t, 1e3 * refs.composite, color="C2", lw=1.2,
                    label="Lipton composite (2.4-95)")
        ax.set_title(MANEUVERS[man][0], fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(True, which="both", alpha=0.3)
    axs[0].set_ylabel("misalignment error, whole angle [mrad]")
    axs[0].legend(fontsize=7, loc="center right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=100, help="Monte Carlo seeds per case")
    p.add_argument("--seed", type=int, default=0, help="first seed (seeds are seed, seed+1, ...)")
    p.add_argument("--duration", type=float, default=60.0, help="flight duration [s]")
    p.add_argument("--times", type=float, nargs="+", default=[10.0, 30.0, 60.0],
                   help="report times [s]")
    p.add_argument("--maneuvers", nargs="+", default=list(MANEUVERS), choices=list(MANEUVERS))
    p.add_argument("--out", type=Path, default=Path("reports/beyond_reference"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seed, args.seed + args.seeds))
    dt = 1.0 / FilterConfig().rate_hz
    curves: dict[str, dict[str, tuple[Result, References | None]]] = {}
    stats = []
    t0 = time.perf_counter()
    with tqdm(total=len(args.maneuvers) * len(FILTERS) * len(seeds), unit="run") as bar:
        for man in args.maneuvers:
            first, rows = record_flight(MANEUVERS[man][1], args.duration)
            curves[man] = {}
            refs = None
            for filt, states in FILTERS.items():
                bar.set_description(f"{man}, {filt}")
                res, r = run_case(first, rows, states, seeds, bar, with_reference=refs is None)
                refs = refs or r
                curves[man][filt] = (res, r)
            assert refs is not None
            for filt in FILTERS:
                res = curves[man][filt][0]
                for t in args.times:
                    k = min(int(round(t / dt)) - 1, res.err.shape[1] - 1)
                    stats.append((MANEUVERS[man][0], filt, t, summarize(res, refs, k)))
            if refs.mode[-1] != "two_vector":
                tqdm.write(f"{man}: reference mode at the end {refs.mode[-1]}")
    elapsed = time.perf_counter() - t0
    md = table(stats)
    cmd = "python studies/beyond_reference.py " + " ".join(sys.argv[1:] if argv is None else argv)
    text = (f"# Beyond the Lipton reference\n\n`{cmd.strip()}` ({len(seeds)} seeds per case, "
            f"seeds {seeds[0]}..{seeds[-1]}, {elapsed:.0f} s)\n\n{md}\n")
    (args.out / "beyond_reference.md").write_text(text)
    plot(args.out / "beyond_reference.png", curves, dt)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
