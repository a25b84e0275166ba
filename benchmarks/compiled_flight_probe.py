"""Experimental probe (issue 8, round 5): what the flight costs with its loop compiled.

NOT part of the package and not used by the env.  It answers one question for the
team's decision in docs/performance.md (section 4, "The floors"): how close to raw JSBSim does the
env's flight get once the per-simulation-step Python work -- 23 property reads, the
envelope check and the autopilot law -- leaves the interpreter?

JSBSim's Python bindings have no batched "run n steps and record these properties"
call, so the probe calls JSBSim's C++ directly from a numba kernel:
``JSBSim::FGFDMExec::Run()``, ``SGPropertyNode::getDoubleValue()`` and
``setDoubleValue(double)`` are exported symbols of the wheel's ``_jsbsim.so``, and the
C++ object addresses are read from the Cython objects of the bindings -- a *private*
layout (``python/jsbsim.pyx.in`` of jsbsim 1.3.3: ``FGFDMExec`` holds
``PyObject_HEAD, FGJSBBase* baseptr, FGFDMExec* thisptr``; ``FGPropertyNode`` holds
``PyObject_HEAD, vtable, SGSharedPtr<SGPropertyNode>``).  That is why this is a
probe and not a feature: the layout is checked only for the version it was read from,
and a C++ exception inside ``Run()`` would abort the process instead of raising.

Checks before timing anything: the version is 1.3.3, ``baseptr == thisptr``, every
property read through the C++ pointer equals the bindings' ``get_double_value()``,
and the compiled flight's rows are bit for bit those of ``alignenv.sim.flight.Flight``
for a twin aircraft flown from the same reset (level flight, the autopilot's altitude
and airspeed hold, which is what the compiled law implements).

Then, interleaved per repeat in one process: raw JSBSim (``bench_env.RawJSBSim``),
the Python flight (``bench_env.FlightFloor``) and the compiled flight, each for the
same number of agent steps (24 simulation steps each).

Usage::

    python benchmarks/compiled_flight_probe.py            # 5 repeats of 2000 agent steps
    python benchmarks/compiled_flight_probe.py --quick    # smoke run (the checks, few steps)

Writes JSON to ``reports/benchmarks/compiled_flight_probe_<YYYYmmdd-HHMMSS>.json`` by default
(git-ignored), or ``--out PATH`` (an existing file only with ``--overwrite``), checked before
anything runs (``benchmarks/_reports.py``).  Keys: ``jsbsim``, ``quick``; ``skipped`` (the
reason) and nothing more off jsbsim 1.3.3 or without numba; otherwise
``rows_bit_identical``, ``rows_max_abs_difference`` (compiled rows against
``Flight.step``), ``repeats``, ``agent_steps_per_repeat``, and medians over the repeats of
``raw_us_per_agent_step``, ``python_flight_us_per_agent_step``,
``compiled_flight_us_per_agent_step`` (us per agent step), ``python_flight_ratio`` and
``compiled_flight_ratio`` (each flight / raw JSBSim of the same repeat; ``*_runs`` the lists).
"""

from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
from typing import Any

import numpy as np
from _reports import add_out_arguments, check_out, write_json

LAYOUT_VERSION = "1.3.3"  # the jsbsim release whose Cython layout the offsets come from
_PTR = 8  # bytes per pointer (64-bit builds)
_HEAD = 16  # sizeof(PyObject) on 64-bit CPython builds without the debug refcounts


def _word(obj: Any, offset: int) -> int:
    return int(ctypes.c_uint64.from_address(id(obj) + offset).value)


def _functions() -> tuple[Any, Any, Any]:
    import jsbsim._jsbsim as ext

    lib = ctypes.CDLL(ext.__file__)

    def fn(name: str, restype: Any, *argtypes: Any) -> Any:
        addr = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
        if addr is None:
            raise RuntimeError(f"{name} is not exported by {ext.__file__}")
        return ctypes.CFUNCTYPE(restype, *argtypes)(addr)

    # Itanium C++ ABI: a member function takes `this` as its first argument.
    run = fn("_ZN6JSBSim9FGFDMExec3RunEv", ctypes.c_bool, ctypes.c_uint64)
    get = fn("_ZNK14SGPropertyNode14getDoubleValueEv", ctypes.c_double, ctypes.c_uint64)
    set_ = fn("_ZN14SGPropertyNode14setDoubleValueEd", ctypes.c_bool, ctypes.c_uint64,
              ctypes.c_double)
    return run, get, set_


def pointers(aircraft: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """(FGFDMExec*, the raw nodes' SGPropertyNode*, the control nodes' SGPropertyNode*),
    after checking the layout (raises RuntimeError when a check fails)."""
    fdm = aircraft._fdm
    base, this = _word(fdm, _HEAD), _word(fdm, _HEAD + _PTR)
    if base != this or this == 0:
        raise RuntimeError("FGFDMExec layout check failed (baseptr != thisptr)")
    raw = np.array([_word(n, _HEAD + _PTR) for n in aircraft._raw_nodes], dtype=np.uint64)
    ctrl = np.array([_word(n, _HEAD + _PTR) for n in aircraft._ctrl_nodes], dtype=np.uint64)
    if (raw == 0).any() or (ctrl == 0).any():
        raise RuntimeError("FGPropertyNode layout check failed (null pointer)")
    _, get, _ = _functions()
    for node, ptr in zip(aircraft._raw_nodes, raw, strict=True):
        if get(int(ptr)) != node.get_double_value():
            raise RuntimeError(f"read through the C++ pointer differs for {node.get_name()}")
    return this, raw, ctrl


def build_kernel() -> Any:
    """The compiled flight: per autopilot interval the level-flight law, four clipped
    controls, then *m* times ``Run()`` and the 23 reads; the envelope check per row."""
    import numba

    from alignenv.sim.aircraft import _ALT, _FZ, _MASS, _VT
    from alignenv.sim.autopilot import _BETA, _P, _PHI, _Q, _R, _THETA, _VD
    from alignenv.units import FT, G0

    run, get, set_ = _functions()
    lbf_slug = 4.4482216152605 / 14.593902937206364
    fs = 4.4482216152605 / (14.593902937206364 * 9.80665)  # = aircraft._FS
    pi, two_pi = np.pi, 2.0 * np.pi

    @numba.njit(cache=False)
    def fly(fdm: int, nodes: np.ndarray, ctrls: np.ndarray, p: np.ndarray, s: np.ndarray,
            envl: np.ndarray, last: np.ndarray, n_int: int, m: int, out: np.ndarray) -> int:
        # p: trim_a, trim_e, trim_r, trim_t, k_phi, k_p_ff, k_p, k_n, ki_n, k_q, k_beta, k_r,
        #    k_r_ff, k_h, k_hdot, max_acc, k_v, ki_v, max_rr, min_n, max_n, bank, bank_rate,
        #    v_c, dt, rudder_limit;  s: int_n, int_v, h_ref (the loops' state, updated)
        k = 0
        row = last
        for _ in range(n_int):
            # -- Autopilot.law, level mode, airspeed hold, no offsets (same operations) --
            phi = row[_PHI]
            theta = row[_THETA]
            pr, q, r = row[_P], row[_Q], row[_R]
            vt = row[_VT] * FT
            beta = row[_BETA]
            h = row[_ALT] * FT
            n = -row[_FZ] / row[_MASS] * lbf_slug / G0
            p_cmd = p[4] * ((p[21] - phi + pi) % two_pi - pi) + p[22]
            p_cmd = p_cmd if p_cmd > -p[18] else -p[18]
            p_cmd = p_cmd if p_cmd < p[18] else p[18]
            aileron = p[0] + p[5] * p_cmd + p[6] * (p_cmd - pr)
            hdot = -row[_VD] * FT
            cphi = np.cos(phi)
            cphi = 0.2 if 0.2 > cphi else cphi
            a_v = p[13] * (s[2] - h) - p[14] * hdot
            a_v = a_v if a_v > -p[15] else -p[15]
            a_v = a_v if a_v < p[15] else p[15]
            n_c = np.cos(theta) / cphi + a_v / G0 + 0.0
            n_c = n_c if n_c > p[19] else p[19]
            n_c = n_c if n_c < p[20] else p[20]
            e_n = n_c - n
            int_n = s[0] + e_n * p[24]
            int_n = int_n if int_n > -5.0 else -5.0
            int_n = int_n if int_n < 5.0 else 5.0
            s[0] = int_n
            elevator = p[1] - (p[7] * e_n + p[8] * int_n) + p[9] * q
            r_turn = G0 * np.sin(phi) * np.cos(theta) / (1.0 if 1.0 > vt else vt)
            rudder = p[2] + p[10] * beta + p[11] * (r - r_turn) + p[12] * r_turn
            e_v = p[23] - vt
            int_v = s[1] + e_v * p[24]
            int_v = int_v if int_v > -50.0 else -50.0
            int_v = int_v if int_v < 50.0 else 50.0
            s[1] = int_v
            throttle = p[3] + p[16] * e_v + p[17] * int_v
            # -- Aircraft.set_controls --
            rl = p[25]
            aileron = aileron if aileron > -1.0 else -1.0
            set_(ctrls[0], aileron if aileron < 1.0 else 1.0)
            elevator = elevator if elevator > -1.0 else -1.0
            set_(ctrls[1], elevator if elevator < 1.0 else 1.0)
            rudder = rudder if rudder > -rl else -rl
            set_(ctrls[2], rudder if rudder < rl else rl)
            throttle = throttle if throttle > 0.0 else 0.0
            set_(ctrls[3], throttle if throttle < 1.0 else 1.0)
            # -- Aircraft.run_rows + _fast_check --
            for _ in range(m):
                run(fdm)
                for j in range(nodes.shape[0]):
                    out[k, j] = get(nodes[j])
                o = out[k]
                alt = o[_ALT] * FT
                v = o[_VT] * FT
                fz = o[_FZ] / o[_MASS] * fs
                if not (envl[0] <= alt <= envl[1] and envl[2] <= v <= envl[3]
                        and abs(fz) <= envl[4] and np.isfinite(o.sum())):
                    return -1 - k
                k += 1
            row = out[k - 1]
        return k

    return fly


class CompiledFlight:
    """A :class:`~alignenv.sim.flight.Flight` whose level-flight step runs in the kernel."""

    def __init__(self, flight: Any, kernel: Any) -> None:
        from alignenv.sim.aircraft import N_RAW

        self.flight = flight
        self.kernel = kernel
        ac = flight.aircraft
        self.fdm, self.nodes, self.ctrls = pointers(ac)
        self.envl = np.array(ac._env_tuple)
        self.state = np.zeros(3)
        self.params = np.zeros(26)
        self._out = np.zeros((1024, N_RAW))
        self.last = np.zeros(N_RAW)

    def reset(self, rng: np.random.Generator) -> None:
        fl = self.flight
        row = fl.reset(rng)
        ap = fl.autopilot
        g, c, s, t = ap.gains, ap.config, ap._s, ap.trim
        self.params[:] = (
            t["fcs/aileron-cmd-norm"], t["fcs/elevator-cmd-norm"], t["fcs/rudder-cmd-norm"],
            t["fcs/throttle-cmd-norm"], g.k_phi, g.k_p_ff, g.k_p, g.k_n, g.ki_n, g.k_q,
            g.k_beta, g.k_r, g.k_r_ff, g.k_h, g.k_hdot, g.max_level_accel, g.k_v, g.ki_v,
            c.max_roll_rate, c.min_load_factor, c.max_load_factor,
            min(c.max_bank, max(-c.max_bank, 0.0)), 0.0, s.v_ref + 0.0, ap.dt,
            fl.aircraft._rudder_limit)
        self.state[:] = (s.int_n, s.int_v, s.h_ref)
        self.last[:] = row

    @property
    def substeps(self) -> int:
        return int(self.flight.substeps)

    @property
    def aircraft(self) -> Any:
        return self.flight.aircraft

    def step(self, cmd: Any, n_intervals: int) -> np.ndarray:
        """:meth:`Flight.step` for the level-flight hold ``Command()`` (the kernel's law)."""
        from alignenv.sim.autopilot import Command

        if cmd != Command():
            raise ValueError(f"cmd={cmd!r}: the probe's kernel flies only Command() "
                             "(level flight, altitude and airspeed hold)")
        m = self.flight.substeps
        n = n_intervals * m
        out = self._out[:n]
        k = self.kernel(np.uint64(self.fdm), self.nodes, self.ctrls, self.params, self.state,
                        self.envl, self.last, n_intervals, m, out)
        if k < 0:
            self.flight.aircraft.check(out[: -k])  # raises SimulationDiverged with the reason
        self.last[:] = out[n - 1]
        return out


def identical_rows(kernel: Any, agent_steps: int) -> tuple[bool, float]:
    """Twin fresh aircraft from the same reset: Flight.step (Python) vs the kernel."""
    from alignenv.sim.autopilot import Command
    from alignenv.sim.flight import Flight

    py, cf = Flight(), CompiledFlight(Flight(), kernel)
    py.reset(np.random.default_rng(7))
    cf.reset(np.random.default_rng(7))
    worst = 0.0
    same = True
    for _ in range(agent_steps):
        a = py.step(Command(), 8).copy()
        b = cf.step(Command(), 8)
        same = same and bool(np.array_equal(a, b))
        worst = max(worst, float(np.abs(a - b).max()))
    return same, worst


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None, help="agent steps per repeat")
    add_out_arguments(ap)
    args = ap.parse_args(argv)
    out = check_out(args, "compiled_flight_probe", quick=args.quick)  # before anything runs
    import jsbsim

    result: dict[str, Any] = {"jsbsim": jsbsim.__version__, "quick": args.quick}
    if jsbsim.__version__ != LAYOUT_VERSION or sys.maxsize != 2**63 - 1:
        result["skipped"] = (f"the Cython layout was read from jsbsim {LAYOUT_VERSION} on a "
                             f"64-bit build; this is jsbsim {jsbsim.__version__}")
        print("skipped:", result["skipped"])
        write_json(out, result)
        return result
    try:
        import numba  # noqa: F401
    except ImportError:
        result["skipped"] = "numba is not installed (pip install -e '.[fast]')"
        print("skipped:", result["skipped"])
        write_json(out, result)
        return result

    from bench_env import FlightFloor, RawJSBSim, make_env

    import alignenv  # noqa: F401
    from alignenv.sim.flight import Flight

    kernel = build_kernel()
    same, worst = identical_rows(kernel, 20 if args.quick else 300)
    result["rows_bit_identical"] = same
    result["rows_max_abs_difference"] = worst
    print(f"compiled flight rows bit-identical to Flight.step: {same} (max |diff| {worst:g})")

    env = make_env()
    env.reset(seed=0)
    raw = RawJSBSim(env)
    floor = FlightFloor(env)
    scen = env.unwrapped.scenario
    compiled = FlightFloor(env, flight=CompiledFlight(Flight(scen.aircraft, scen.autopilot),
                                                      kernel))
    repeats = args.repeats or (2 if args.quick else 5)
    steps = args.steps or (50 if args.quick else 2000)
    compiled.fly(10)
    floor.fly(10)
    raw.fly(240)
    n_sim = steps * floor.intervals * floor.flight.substeps
    raw_us: list[float] = []
    py_us: list[float] = []
    c_us: list[float] = []
    py_ratio: list[float] = []
    c_ratio: list[float] = []
    for rep in range(repeats):
        t_raw = raw.fly(n_sim)
        sides = [(floor.fly, py_us, py_ratio), (compiled.fly, c_us, c_ratio)]
        for fly, us, ratio in (sides if rep % 2 == 0 else sides[::-1]):
            t = fly(steps)
            us.append(t / steps * 1e6)
            ratio.append(t / t_raw)
        raw_us.append(t_raw / steps * 1e6)
    env.close()
    result.update({
        "repeats": repeats, "agent_steps_per_repeat": steps,
        "raw_us_per_agent_step": statistics.median(raw_us),
        "python_flight_us_per_agent_step": statistics.median(py_us),
        "compiled_flight_us_per_agent_step": statistics.median(c_us),
        "python_flight_ratio": statistics.median(py_ratio),
        "python_flight_ratio_runs": py_ratio,
        "compiled_flight_ratio": statistics.median(c_ratio),
        "compiled_flight_ratio_runs": c_ratio,
    })
    print(f"{'per agent step (24 sim steps)':34s} {'us':>8s} {'/ raw':>7s}   (median of {repeats})")
    print(f"{'raw JSBSim':34s} {result['raw_us_per_agent_step']:8.1f} {1.0:7.3f}")
    print(f"{'flight, Python (as in the env)':34s} {result['python_flight_us_per_agent_step']:8.1f}"
          f" {result['python_flight_ratio']:7.3f}")
    print(f"{'flight, compiled (this probe)':34s} "
          f"{result['compiled_flight_us_per_agent_step']:8.1f} "
          f"{result['compiled_flight_ratio']:7.3f}")
    write_json(out, result)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
