"""``alignenv fly``: fly a scripted maneuver through JSBSim and print a summary."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from alignenv.sim.aircraft import AircraftConfig, available_aircraft
from alignenv.sim.flight import Flight
from alignenv.sim.maneuvers import (
    CoordinatedTurn,
    PullUpPushOver,
    Schedule,
    SpeedChange,
    StraightAndLevel,
    STurn,
    WingRock,
    wing_rock_then_turn,
)

MANEUVERS: dict[str, Schedule] = {
    "straight_and_level": StraightAndLevel(),
    "coordinated_turn": CoordinatedTurn(),
    "s_turn": STurn(),
    "wing_rock": WingRock(),
    "pull_up_push_over": PullUpPushOver(),
    "speed_change": SpeedChange(),
    "wing_rock_then_turn": wing_rock_then_turn(),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a scripted maneuver and print a summary",
                       description=__doc__)
    p.add_argument("--aircraft", default="f16", help="JSBSim aircraft (default f16)")
    p.add_argument("--maneuver", default="wing_rock_then_turn", choices=sorted(MANEUVERS))
    p.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", default=None, metavar="PNG", help="write a plot of the flight")
    p.set_defaults(func=run)
    add_run_parser(sub)


def run(args: argparse.Namespace) -> int:
    if args.aircraft not in available_aircraft():
        raise SystemExit(f"--aircraft={args.aircraft!r}: not an installed jsbsim aircraft")
    if not args.duration > 0:
        raise SystemExit(f"--duration={args.duration}: must be > 0 s")
    fl = Flight(AircraftConfig(args.aircraft))
    fl.reset(np.random.default_rng(args.seed))
    t0 = time.perf_counter()
    tb = fl.fly(MANEUVERS[args.maneuver], args.duration)
    wall = time.perf_counter() - t0
    roll = np.degrees(tb.euler[:, 0])
    heading = np.degrees(np.unwrap(tb.euler[:, 2]))
    rows = [
        ("aircraft", args.aircraft),
        ("maneuver", args.maneuver),
        ("simulated time", f"{tb.t[-1] - tb.t[0]:.1f} s in {wall:.2f} s wall "
                           f"({(tb.t[-1] - tb.t[0]) / wall:.0f}x real time)"),
        ("bank angle", f"{roll.min():+.1f} .. {roll.max():+.1f} deg"),
        ("heading change", f"{heading[-1] - heading[0]:+.1f} deg"),
        ("load factor", f"{tb.load_factor.min():.2f} .. {tb.load_factor.max():.2f} g"),
        ("altitude", f"{tb.alt.min():.0f} .. {tb.alt.max():.0f} m (start {tb.alt[0]:.0f} m)"),
        ("true airspeed", f"{tb.airspeed.min():.1f} .. {tb.airspeed.max():.1f} m/s"),
        ("max |sideslip|", f"{np.degrees(np.abs(tb.beta)).max():.2f} deg"),
        ("max |omega_ib|", f"{np.linalg.norm(tb.omega_ib_b, axis=1).max():.2f} rad/s"),
    ]
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{w}}  {v}")
    if args.plot:
        _plot(tb, args.plot, f"{args.aircraft}: {args.maneuver}")
        print(f"{'plot':<{w}}  {args.plot}")
    return 0


def _plot(tb, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = tb.t - tb.t[0]
    fig, ax = plt.subplots(2, 2, figsize=(10, 6))
    lat0, lon0 = tb.lat[0], tb.lon[0]
    north = (tb.lat - lat0) * 6.371e6
    east = (tb.lon - lon0) * 6.371e6 * math.cos(lat0)
    ax[0, 0].plot(east / 1e3, north / 1e3)
    ax[0, 0].set(xlabel="east [km]", ylabel="north [km]", title="ground track")
    ax[0, 0].axis("equal")
    ax[0, 1].plot(t, np.degrees(tb.euler[:, 0]))
    ax[0, 1].set(xlabel="t [s]", ylabel="bank [deg]")
    ax[1, 0].plot(t, tb.load_factor)
    ax[1, 0].set(xlabel="t [s]", ylabel="load factor [g]")
    ax[1, 1].plot(t, tb.alt - tb.alt[0])
    ax[1, 1].set(xlabel="t [s]", ylabel="altitude change [m]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def add_run_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="the main job on its defaults (today: fly the default maneuver)",
        description="The main job.  Today it flies the default scripted maneuver (f16, wing "
                    "rock then a 60 deg turn, 60 s) and prints a summary; it grows into "
                    "train -> evaluate -> report as the estimation and env layers land.")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reports", help="output directory (default ./reports)")
    p.set_defaults(func=_run_main)


def _run_main(args: argparse.Namespace) -> int:
    import os

    os.makedirs(args.out, exist_ok=True)
    ns = argparse.Namespace(aircraft="f16", maneuver="wing_rock_then_turn", duration=60.0,
                            seed=args.seed, plot=os.path.join(args.out, "flight.png"))
    return run(ns)
