"""Side-by-side benchmark of ``alignenv/TransferAlign-v0`` against raw JSBSim (issue 8).

Measured in ONE process, interleaved per repeat so that machine noise hits
both sides alike:

(a) raw JSBSim: the env's aircraft (f16), time step (1/120 s) and initial
    condition (5000 m, 220 m/s, 45 deg N, heading 0, trimmed straight and
    level), stepped the same number of simulation steps as the env, with the
    four control properties set through cached property nodes once per
    autopilot interval (every 3 steps), like the env's autopilot does, and a
    JSBSim reset-to-initial-conditions (not timed) every 60 s of flight, like
    the env's episodes;
(b) ``env.step()`` of ``gym.make("alignenv/TransferAlign-v0")`` with seeded
    random actions, auto-reset on episode end; step calls and reset calls are
    timed apart (the overhead ratio uses the step time only, as the peer table
    in ``anchors.md`` does);
(c) ``env.reset()``;
(d) stable-baselines3 PPO (``MlpPolicy``, default hyperparameters, one env,
    ``torch.set_num_threads(1)``) training throughput, and the time per env step
    spent inside ``env.step``/``env.reset`` during that training (``ppo_env_ms_per_step``;
    it is higher than in (b), likely because torch's work between the steps leaves the
    env colder caches);
(e) memory growth (resident set size, ``VmRSS`` of ``/proc/self/status``)
    over 2,000 short episodes (``duration=1`` s) after 100 warm-up episodes.

Two floors put the targets in perspective (round 5 of issue 8; docs/performance.md, section 4):

(f) the env's own flight alone (``alignenv.sim.flight.Flight``: the aircraft with its
    23 property reads per simulation step, its envelope check and the autopilot at
    40 Hz, holding level flight), no sensors, no filter, no env: ``floor_ratio`` is its
    cost over raw JSBSim in the same repeats.  Everything the env does on top of it
    (two IMUs, lever arm, flexure, two filter updates, the Lipton reference,
    observation, reward) adds to this ratio;
(g) SB3 PPO (same settings as (d)) on a do-nothing env with the env's observation and
    action spaces and episode length: ``ppo_null_steps_per_s``, SB3's own cost per
    env step, the ceiling of (d) whatever the env costs.

(a)-(d), (f) and (g) are repeated ``--repeats`` times (default 5); min and median
are reported.  (e) is one run (a growth, not a rate).  Prints a table and writes JSON.

Output: ``reports/benchmarks/bench_env_<YYYYmmdd-HHMMSS>.json`` by default (``bench_env_quick_...``
with ``--quick``; ``reports/`` is git-ignored: results are not committed, the README's table
is the record), or ``--out PATH`` (an existing file only with ``--overwrite``).  The path is
checked before anything is measured (``benchmarks/_reports.py``).

Usage::

    python benchmarks/bench_env.py                 # full run, ~5 min on 2 cores
    python benchmarks/bench_env.py --quick         # CI smoke run (seconds, no thresholds)
    python benchmarks/bench_env.py --out /tmp/b.json --overwrite

JSON keys (times are wall-clock; "summary" is ``{"min", "median", "max"}`` over the repeats;
"per agent step" means the ``sim_steps_per_agent_step`` = 24 JSBSim steps of one
``env.step()``):

- ``quick`` (bool), ``env_id``, ``repeats``, ``agent_steps_per_repeat``,
  ``sim_steps_per_agent_step``, ``ppo_total_steps`` (env steps of each PPO run): the run's
  settings.
- ``overhead_ratio``: median over the repeats of (env step time / raw JSBSim time for the
  same simulation steps), step calls only, auto-resets excluded -- (b) over (a);
  ``overhead_ratio_min`` its best repeat; ``overhead_ratio_runs`` the list, one per repeat.
- ``raw_ms_per_agent_step``: summary of (a), ms per agent step's worth of simulation.
- ``env_step_ms``: summary of (b), ms per ``env.step()`` call;
  ``env_step_incl_autoreset_ms`` the same with the auto-reset calls added in.
- ``raw_s_per_sim_s``, ``env_s_per_sim_s``: medians of (a) and (b) as wall seconds per
  simulated second.
- ``reset_ms``: median over the repeats of (c), each repeat the median of 200 resets
  (5 with ``--quick``), ms; ``reset_ms_runs`` its summary.
- ``ppo_steps_per_s``: median of (d), env steps per wall second of ``model.learn``;
  ``ppo_steps_per_s_runs`` its summary; ``ppo_env_ms_per_step``: summary of (d)'s ms per
  env step spent inside ``env.step``/``env.reset`` (the rest is SB3).  ``null`` with
  ``--skip-ppo``.
- ``ppo_null_steps_per_s``: median of (g), steps/s of SB3 on the do-nothing env;
  ``ppo_null_steps_per_s_runs`` its summary (``null`` with ``--skip-ppo``).
- ``floor_ratio``: median of (f) / (a) per repeat; ``floor_ratio_runs`` the list;
  ``floor_ms_per_agent_step``: summary of (f), ms.
- ``memory``: (e) -- ``method`` ("RSS (VmRSS, /proc/self/status)"), ``episodes``,
  ``episode_duration_s``, ``warmup_episodes``, ``rss_start_mb``, ``rss_end_mb``,
  ``growth_mb``, ``trace_mb`` (RSS after the warm-up and after every eighth of the run);
  ``memory_growth_mb`` is ``memory["growth_mb"]``.
- ``machine``: ``cpu``, ``cores``, ``platform``, ``python``, ``numpy``, ``jsbsim``,
  ``gymnasium``, ``loadavg_at_start`` (1, 5 and 15 min load averages).
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from typing import Any

import numpy as np
from _reports import add_out_arguments, check_out, write_json

ENV_ID = "alignenv/TransferAlign-v0"
EPISODE_SECONDS = 60.0  # the env's default duration


# ----------------------------------------------------------------- machine
def machine() -> dict[str, Any]:
    import gymnasium
    import jsbsim

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover - not Linux
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jsbsim": jsbsim.__version__,
        "gymnasium": gymnasium.__version__,
    }
    try:
        info["loadavg_at_start"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        pass
    return info


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux ``/proc``; 0 elsewhere)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover
        pass
    return 0.0


# ------------------------------------------------------------- raw JSBSim
class RawJSBSim:
    """Bare JSBSim at the env's aircraft, dt and initial condition (trimmed once)."""

    def __init__(self, env: Any) -> None:
        import jsbsim

        from alignenv.units import FT

        scen = env.unwrapped.scenario
        ac = scen.aircraft
        ic = ac.ic
        self.substeps = int(round(ac.sim_rate_hz / scen.autopilot.rate_hz))
        self.dt = 1.0 / ac.sim_rate_hz
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        fdm.load_model(ac.name)
        fdm.set_dt(self.dt)
        fdm["ic/lat-geod-rad"] = ic.latitude
        fdm["ic/long-gc-rad"] = ic.longitude
        fdm["ic/h-sl-ft"] = ic.altitude / FT
        fdm["ic/vt-fps"] = ic.airspeed / FT
        fdm["ic/psi-true-rad"] = ic.heading
        fdm["ic/gamma-rad"] = 0.0
        fdm.run_ic()
        fdm.get_propulsion().init_running(-1)
        fdm["simulation/do_simple_trim"] = 1
        pm = fdm.get_property_manager()
        names = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                 "fcs/throttle-cmd-norm")
        self.trim = [float(fdm[n]) for n in names]
        self.nodes = [pm.get_node(n, False) for n in names]
        self.fdm = fdm

    def reset(self) -> None:
        self.fdm.reset_to_initial_conditions(0)
        self.fdm.get_propulsion().init_running(-1)

    def fly(self, n_steps: int) -> float:
        """Seconds of wall time for *n_steps* simulation steps (resets every 60 s, untimed)."""
        run = self.fdm.run
        sets = [n.set_double_value for n in self.nodes]
        a, e, r, t = self.trim
        m = self.substeps
        per_episode = int(round(EPISODE_SECONDS / self.dt))
        total = 0.0
        done = 0
        while done < n_steps:
            self.reset()
            chunk = min(per_episode, n_steps - done)
            t0 = time.perf_counter()
            for k in range(0, chunk, m):
                sets[0](a)
                sets[1](e)
                sets[2](r)
                sets[3](t)
                for _ in range(min(m, chunk - k)):
                    run()
            total += time.perf_counter() - t0
            done += chunk
        return total


class FlightFloor:
    """The env's flight without sensors, filter or env: a fresh :class:`Flight` of the
    env's scenario (aircraft, autopilot), holding level flight, reset every 60 s (untimed).

    *flight* replaces that Flight by anything with its ``reset(rng)``, ``step(cmd, n)``,
    ``substeps`` and ``aircraft`` (``compiled_flight_probe.CompiledFlight``)."""

    def __init__(self, env: Any, flight: Any = None) -> None:
        from alignenv.sim.autopilot import Command
        from alignenv.sim.flight import Flight

        un = env.unwrapped
        scen = un.scenario
        self.flight = flight or Flight(scen.aircraft, scen.autopilot)
        self.intervals = un.ap_intervals
        self.cmd = Command()
        agent_dt = self.intervals * self.flight.substeps * self.flight.aircraft.dt
        self.per_episode = int(round(EPISODE_SECONDS / agent_dt))
        self._rng = np.random.default_rng(0)

    def fly(self, n_agent_steps: int) -> float:
        """Seconds of wall time for *n_agent_steps* agent steps' worth of flight."""
        step, cmd, m = self.flight.step, self.cmd, self.intervals
        per_episode = self.per_episode
        total = 0.0
        done = 0
        while done < n_agent_steps:
            self.flight.reset(self._rng)
            chunk = min(per_episode, n_agent_steps - done)
            t0 = time.perf_counter()
            for _ in range(chunk):
                step(cmd, m)
            total += time.perf_counter() - t0
            done += chunk
        return total


# -------------------------------------------------------------------- env
def env_steps(env: Any, actions: np.ndarray) -> tuple[float, float, int]:
    """(step seconds, reset seconds, resets) for ``len(actions)`` steps with auto-reset."""
    t_step = t_reset = 0.0
    resets = 0
    clock = time.perf_counter
    step = env.step
    for a in actions:
        t0 = clock()
        _, _, term, trunc, _ = step(a)
        t1 = clock()
        t_step += t1 - t0
        if term or trunc:
            env.reset()
            t_reset += clock() - t1
            resets += 1
    return t_step, t_reset, resets


def reset_cost(env: Any, n: int, seed: int) -> float:
    """Median wall time of one ``env.reset()`` [ms] over *n* resets (after one warm-up)."""
    env.reset(seed=seed)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        env.reset()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


class _EnvClock:
    """Wraps an env to add up the wall time of its ``step`` and ``reset`` calls."""

    def __init__(self, env: Any) -> None:
        import gymnasium as gym

        clock = time.perf_counter
        outer = self

        class Timed(gym.Wrapper):
            def step(self, action: Any) -> Any:
                t0 = clock()
                try:
                    return self.env.step(action)
                finally:
                    outer.seconds += clock() - t0

            def reset(self, **kwargs: Any) -> Any:
                t0 = clock()
                try:
                    return self.env.reset(**kwargs)
                finally:
                    outer.seconds += clock() - t0

        self.seconds = 0.0
        self.env = Timed(env)


def ppo_throughput(total_steps: int, n_steps: int, seed: int) -> tuple[float, float]:
    """(env steps/s of PPO training, ms per env step spent inside the env, resets included)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    import gymnasium as gym

    clock = _EnvClock(gym.make(ENV_ID))
    model = PPO("MlpPolicy", clock.env, n_steps=n_steps, batch_size=min(64, n_steps),
                seed=seed, device="cpu", verbose=0)
    clock.seconds = 0.0
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_steps)
    dt = time.perf_counter() - t0
    clock.env.close()
    return model.num_timesteps / dt, clock.seconds / model.num_timesteps * 1e3


def null_env(like: Any) -> Any:
    """A gymnasium env with *like*'s observation and action spaces and episode length
    that does nothing: zero observations and rewards (SB3's own cost per env step)."""
    import gymnasium as gym

    episode_steps = int(like.unwrapped.max_steps)

    class NullEnv(gym.Env):
        observation_space = like.observation_space
        action_space = like.action_space

        def __init__(self) -> None:
            self._t = 0
            self._obs = np.zeros(self.observation_space.shape, self.observation_space.dtype)

        def reset(self, *, seed: int | None = None,
                  options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
            super().reset(seed=seed)
            self._t = 0
            return self._obs.copy(), {}

        def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
            self._t += 1
            return self._obs.copy(), 0.0, False, self._t >= episode_steps, {}

    return NullEnv()


def ppo_null_throughput(like: Any, total_steps: int, n_steps: int, seed: int) -> float:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", null_env(like), n_steps=n_steps, batch_size=min(64, n_steps),
                seed=seed, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_steps)
    return model.num_timesteps / (time.perf_counter() - t0)


def memory_growth(episodes: int, warmup: int) -> dict[str, Any]:
    import gymnasium as gym

    env = gym.make(ENV_ID, duration=1.0)
    rng = np.random.default_rng(7)
    env.reset(seed=7)

    def episode() -> None:
        env.reset()
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
            done = term or trunc

    for _ in range(warmup):
        episode()
    gc.collect()
    start = rss_mb()
    trace = [round(start, 2)]
    every = max(1, episodes // 8)
    for i in range(1, episodes + 1):
        episode()
        if i % every == 0:
            gc.collect()
            trace.append(round(rss_mb(), 2))
    end = rss_mb()
    env.close()
    return {"method": "RSS (VmRSS, /proc/self/status)", "episodes": episodes,
            "episode_duration_s": 1.0, "warmup_episodes": warmup,
            "rss_start_mb": round(start, 2), "rss_end_mb": round(end, 2),
            "growth_mb": round(end - start, 2), "trace_mb": trace}


# ------------------------------------------------------------------- main
def summarize(xs: list[float]) -> dict[str, float]:
    return {"min": min(xs), "median": statistics.median(xs), "max": max(xs)}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="CI smoke run: few steps, no thresholds")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--steps", type=int, default=None, help="agent steps per repeat (>= 5000)")
    p.add_argument("--ppo-steps", type=int, default=None)
    p.add_argument("--episodes", type=int, default=None, help="episodes of the memory run")
    p.add_argument("--skip-ppo", action="store_true")
    add_out_arguments(p)
    args = p.parse_args(argv)
    q = args.quick
    out = check_out(args, "bench_env", quick=q)  # before anything is measured
    repeats = args.repeats or (2 if q else 5)
    steps = args.steps or (60 if q else 5000)
    ppo_steps = args.ppo_steps or (128 if q else 4096)
    ppo_n = 64 if q else 2048
    episodes = args.episodes or (10 if q else 2000)
    n_resets = 5 if q else 200

    import gymnasium as gym

    import alignenv  # noqa: F401  (registers the env ids)

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    un: Any = env.unwrapped
    sim_steps_per_agent = un.ap_intervals * un.run.flight.substeps
    raw = RawJSBSim(env)
    rng = np.random.default_rng(0)
    shape: tuple[int, ...] = env.action_space.shape or ()
    actions = rng.uniform(-1.0, 1.0, (steps, *shape)).astype(np.float32)
    env_steps(env, actions[: min(50, steps)])  # warm-up
    raw.fly(240)
    floor = FlightFloor(env)
    floor.fly(10)

    def series(n: int) -> list[list[float]]:
        return [[] for _ in range(n)]

    raw_ms, env_ms, ratios, reset_ms, env_loop_ms, ppo = series(6)
    floor_ms, floor_ratios, ppo_null, ppo_env_ms = series(4)
    n_sim = steps * sim_steps_per_agent
    for rep in range(repeats):
        t_raw = raw.fly(n_sim)
        raw_ms.append(t_raw / steps * 1e3)  # per agent step's worth of simulation
        t_floor = floor.fly(steps)
        floor_ms.append(t_floor / steps * 1e3)
        floor_ratios.append(t_floor / t_raw)
        env.reset(seed=rep)
        t_step, t_reset, _ = env_steps(env, actions)
        env_ms.append(t_step / steps * 1e3)
        env_loop_ms.append((t_step + t_reset) / steps * 1e3)
        ratios.append(t_step / t_raw)
        reset_ms.append(reset_cost(env, n_resets, seed=100 + rep))
    if not args.skip_ppo:
        for rep in range(repeats):
            rate, in_env = ppo_throughput(ppo_steps, ppo_n, seed=rep)
            ppo.append(rate)
            ppo_env_ms.append(in_env)
            ppo_null.append(ppo_null_throughput(env, ppo_steps, ppo_n, seed=rep))
    mem = memory_growth(episodes, warmup=5 if q else 100)
    env.close()

    sim_seconds_per_agent = sim_steps_per_agent * raw.dt
    result: dict[str, Any] = {
        "quick": q,
        "env_id": ENV_ID,
        "repeats": repeats,
        "agent_steps_per_repeat": steps,
        "sim_steps_per_agent_step": sim_steps_per_agent,
        "overhead_ratio": statistics.median(ratios),
        "overhead_ratio_min": min(ratios),
        "overhead_ratio_runs": ratios,
        "raw_ms_per_agent_step": summarize(raw_ms),
        "env_step_ms": summarize(env_ms),
        "env_step_incl_autoreset_ms": summarize(env_loop_ms),
        "raw_s_per_sim_s": statistics.median(raw_ms) / 1e3 / sim_seconds_per_agent,
        "env_s_per_sim_s": statistics.median(env_ms) / 1e3 / sim_seconds_per_agent,
        "reset_ms": statistics.median(reset_ms),
        "reset_ms_runs": summarize(reset_ms),
        "ppo_steps_per_s": statistics.median(ppo) if ppo else None,
        "ppo_steps_per_s_runs": summarize(ppo) if ppo else None,
        "ppo_total_steps": ppo_steps,
        "memory": mem,
        "memory_growth_mb": mem["growth_mb"],
        # Floors (round 5): the env's flight alone (JSBSim + property reads + envelope
        # check + autopilot, no sensors/filter/env) over raw JSBSim, and SB3 PPO on a
        # do-nothing env of the same spaces (SB3's own ceiling).
        "floor_ratio": statistics.median(floor_ratios),
        "floor_ratio_runs": floor_ratios,
        "floor_ms_per_agent_step": summarize(floor_ms),
        # Inside PPO training: ms per env step spent in env.step/reset (the rest is SB3).
        "ppo_env_ms_per_step": summarize(ppo_env_ms) if ppo_env_ms else None,
        "ppo_null_steps_per_s": statistics.median(ppo_null) if ppo_null else None,
        "ppo_null_steps_per_s_runs": summarize(ppo_null) if ppo_null else None,
        "machine": machine(),
    }
    print_table(result)
    write_json(out, result)
    return result


def print_table(r: dict[str, Any]) -> None:
    rows = [
        ("raw JSBSim, ms per agent step (24 sim steps)", r["raw_ms_per_agent_step"]),
        ("flight alone (no sensors/filter), ms", r["floor_ms_per_agent_step"]),
        ("floor ratio (flight alone / raw)", summarize(r["floor_ratio_runs"])),
        ("env.step(), ms", r["env_step_ms"]),
        ("env.step() incl. auto-reset, ms", r["env_step_incl_autoreset_ms"]),
        ("overhead ratio (env step / raw)", summarize(r["overhead_ratio_runs"])),
        ("env.reset(), ms", r["reset_ms_runs"]),
    ]
    if r["ppo_steps_per_s_runs"]:
        rows.append(("SB3 PPO, env steps/s", r["ppo_steps_per_s_runs"]))
        rows.append(("  of which in env.step/reset, ms per step", r["ppo_env_ms_per_step"]))
        rows.append(("SB3 PPO on a do-nothing env, steps/s", r["ppo_null_steps_per_s_runs"]))
    print(f"\n{'measurement':48s} {'min':>10s} {'median':>10s}   (n={r['repeats']})")
    for name, s in rows:
        print(f"{name:48s} {s['min']:10.3f} {s['median']:10.3f}")
    m = r["memory"]
    print(f"{'memory growth, MB over ' + str(m['episodes']) + ' episodes (RSS)':48s} "
          f"{m['growth_mb']:10.2f}")
    mc = r["machine"]
    print(f"machine: {mc['cpu']}, {mc['cores']} cores, python {mc['python']}, numpy "
          f"{mc['numpy']}, jsbsim {mc['jsbsim']}, gymnasium {mc['gymnasium']}")


if __name__ == "__main__":
    main(sys.argv[1:])
