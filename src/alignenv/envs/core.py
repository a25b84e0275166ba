"""The episode logic of the transfer-alignment env, once, batched over N episodes.

:class:`EpisodeBatch` holds an :class:`~alignenv.scenario.batch.AlignmentBatch` and does
what an episode adds to the alignment pipeline: the reset draws (heading jitter, reset
options), the action (clip, autopilot command or stick), the termination reasons, the
reward terms (:func:`~alignenv.envs.rewards.reward_terms_batch`), the observation
(:func:`~alignenv.observation.encode`) and the values of the info dict.  Both envs are
thin layers over it: :class:`~alignenv.envs.transfer_align.TransferAlignEnv` is N = 1
(plain floats, exceptions, telemetry, render, pickling) and
:class:`~alignenv.envs.vector.TransferAlignVectorEnv` any N (gymnasium's vector API and
autoreset).  Neither computes an episode value itself.

A step in which a slot fails (the flight's ``SimulationDiverged``: crash or envelope, or
the filter's ``FilterDiverged``) is not reported from the failed computation: the slot's
readout (error, 1-sigma, estimate, reference, time and the truth samples the reward and
the telemetry read) stays that of its last good step, as the single env has always
reported a crash (its flight raised before the sensors saw the rows).  The observation's
flight values are the aircraft's last good row.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from alignenv.envs.rewards import TERM_NAMES, RewardState, reward_terms_batch
from alignenv.estimation.filter import FRAMES, rotation_sigma, rotation_sigma_axes
from alignenv.observation import encode
from alignenv.scenario.batch import AlignmentBatch, CommandBatch
from alignenv.sim.aircraft import COL
from alignenv.sim.truth import TruthBatch
from alignenv.units import FT, G0, LBF, SLUG

if TYPE_CHECKING:
    from alignenv.envs.transfer_align import EnvSetup

Array = NDArray[np.float64]

_OBS_COLS = [COL[k] for k in ("phi-rad", "theta-rad", "psi-rad", "pi-rad_sec", "qi-rad_sec",
                              "ri-rad_sec", "vtrue-fps", "geod-alt-ft", "fbz-total-lbs",
                              "mass-slugs")]
_TRIM_KEYS = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm")


def clip_actions(actions: Array) -> tuple[Array, Array]:
    """Finite actions (N, n_act) -> (``clip(a, -1, 1)``, ``max_i |a_i - clip(a_i)|`` (N,)):
    the clip and by how much it moved each slot's action (0 inside the bounds)."""
    a = np.asarray(actions, dtype=float)
    return np.clip(a, -1.0, 1.0), np.maximum(np.max(np.abs(a), axis=1) - 1.0, 0.0)


@dataclass
class Readout:
    """What the episodes report after a reset or a step (N leading): in the env's
    ``error_frame``, the true error ``error`` (N,) and its axes (N, 3), the filter's
    ``sigma`` (N,), ``sigma_axes`` (N, 3) and ``covariance`` (N, 3, 3); the filter's
    ``estimate`` (N, 3) (the case frame's misalignment); both frames' errors and
    1-sigmas ``error_case``, ``error_instrument``, ``sigma_case``, ``sigma_instrument``
    (N,); the gyro frame's error ``gyro_error`` and 1-sigma ``gyro_sigma`` (N,); the
    Lipton reference ``lipton`` (N,), ``total`` misalignment (N,), ``time`` (N,), the
    step's truth samples ``load_factor``, ``alt``, ``airspeed`` (N, K) and the raw row
    ``end`` (N, N_RAW) the step's truth ends on; v1: the link's true ``latency`` and the
    filter's ``latency_estimate`` (N,) [s] (zeros on the v0 path)."""

    error: Array
    error_axes: Array
    sigma: Array
    sigma_axes: Array
    covariance: Array
    error_case: Array
    error_instrument: Array
    sigma_case: Array
    sigma_instrument: Array
    gyro_error: Array
    gyro_sigma: Array
    estimate: Array
    lipton: Array
    total: Array
    time: Array
    load_factor: Array
    alt: Array
    airspeed: Array
    end: Array
    latency: Array
    latency_estimate: Array
    #: the information bound's whole-angle 1-sigma (N,) in the env's frame and in each
    #: (NaN without the bound, ``information_bound=False``)
    bound: Array
    bound_case: Array
    bound_instrument: Array

    def take(self, other: Readout, slots: NDArray[np.bool_] | NDArray[np.intp]) -> None:
        """Overwrite the rows *slots* (a mask or indices) by *other*'s."""
        for f in fields(self):
            getattr(self, f.name)[slots] = getattr(other, f.name)[slots]

    def end_truth(self, slot: int) -> TruthBatch:
        """The truth (one row) the readout's step of *slot* ends on."""
        return TruthBatch.from_rows(self.end[slot][None])


@dataclass
class StepResult:
    """One step of N episodes: ``reward`` (N,), the ``terms`` (name -> (N,)),
    ``terminated`` and ``truncated`` (N,) bools, ``reason`` (N,) object (None or the
    termination reason) and ``clipped`` (N,)."""

    reward: Array
    terms: dict[str, Array]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    reason: NDArray[np.object_]
    clipped: Array


class EpisodeBatch:
    """N episodes of one env configuration (*setup*, :func:`~alignenv.envs.transfer_align.
    env_setup`): reset, step, observation and readout, batched (see the module docs)."""

    def __init__(self, setup: EnvSetup, n: int) -> None:
        self.setup, self.options, self.n = setup, setup.options, int(n)
        self.ap_intervals, self.max_steps, self.dt_agent = (setup.ap_intervals,
                                                            setup.max_steps, setup.dt_agent)
        self.prior = np.asarray(setup.prior_sigma, dtype=float)
        self.n_act = 3 if self.options.action.mode == "autopilot" else 4
        self.batch = AlignmentBatch(setup.scenario, self.n, reference=True)
        self.k = self.ap_intervals * self.batch.substeps  # simulation steps per agent step
        n = self.n
        self.steps = np.zeros(n, dtype=np.int64)
        self.h0, self.v0, self.psi0 = np.zeros(n), np.zeros(n), np.zeros(n)
        self.trim = np.zeros((n, 4))
        self.rstate = RewardState(*(np.ones(n) for _ in range(4)))
        self.frame = self.options.episode.error_frame
        self.readout = Readout(*(np.zeros(s) for s in (
            n, (n, 3), n, (n, 3), (n, 3, 3), n, n, n, n, n, n, (n, 3), n, n, n,
            (n, self.k), (n, self.k), (n, self.k), self.batch.last_rows.shape, n, n,
            n, n, n)))

    # ------------------------------------------------------------------ reset
    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator],
              options: Sequence[Mapping[str, Any]]) -> None:
        """New episodes in *slots*: slot ``slots[j]`` draws from ``rngs[j]`` (first its
        heading jitter, then the alignment's streams) with the validated reset options
        ``options[j]`` (``heading_rad``, ``misalignment``: see ``TransferAlignEnv``).
        A failed reset is in ``batch.failed`` (its first step terminates)."""
        idx = np.asarray([int(i) for i in slots], dtype=np.intp)
        ep, ic = self.options.episode, self.setup.scenario.aircraft.ic
        ics, mis = [], []
        for rng, opt in zip(rngs, options, strict=True):  # per-slot draws, in order
            jitter = float(rng.uniform(-ep.heading_jitter, ep.heading_jitter))
            heading = opt["heading_rad"] if "heading_rad" in opt else ic.heading + jitter
            heading = (heading + math.pi) % (2 * math.pi) - math.pi
            ics.append(replace(ic, heading=heading))
            mis.append(opt.get("misalignment"))
        rows = self.batch.reset(idx, list(rngs), ics, mis)
        start = TruthBatch.from_rows(rows)
        self.h0[idx], self.v0[idx] = start.alt, start.airspeed
        self.psi0[idx] = start.euler[:, 2]
        self.steps[idx] = 0
        if self.options.action.mode == "stick":
            for i in idx.tolist():  # per-aircraft JSBSim reads
                trim = self.batch.trim_controls(i)
                self.trim[i, :3] = [trim[k] for k in _TRIM_KEYS]
        self.readout.take(self._read(), idx)
        r, st = self.readout, self.rstate
        st.sigma[idx], st.error[idx] = r.sigma[idx], r.error[idx]
        st.sigma0[idx], st.error0[idx] = r.sigma[idx], np.maximum(r.error[idx], 1e-9)

    # ------------------------------------------------------------------- step
    def step(self, actions: Array, clipped: Array) -> StepResult:
        """One agent step of every slot with the clipped actions (N, n_act)
        (:func:`clip_actions`; *clipped* is reported in the info)."""
        a, c = actions, self.options.action
        if c.mode == "autopilot":
            self.batch.advance(CommandBatch(bank=a[:, 0] * c.max_bank,
                                            load_factor_offset=a[:, 1] * c.max_load_factor_offset,
                                            airspeed_offset=a[:, 2] * c.max_airspeed_offset),
                               self.ap_intervals)
        else:
            controls = self.trim.copy()
            controls[:, :3] += a[:, :3]
            controls[:, 3] = 0.5 * (a[:, 3] + 1.0)
            self.batch.advance_controls(controls, self.k)
        self.steps += 1
        reason = np.array(self.batch.failed, dtype=object)
        failed = reason != None  # noqa: E711 (object array)
        new = self._read()
        new.take(self.readout, failed)  # a failed step reports the last good one
        self.readout = r = new
        off = np.abs(r.alt[:, -1] - self.h0) > self.options.episode.max_altitude_deviation
        reason[~failed & off] = "altitude_deviation"
        terminated = reason != None  # noqa: E711
        truncated = ~terminated & (self.steps >= self.max_steps)
        terms = reward_terms_batch(self.options.reward, self.rstate, r.sigma, r.error,
                                   r.load_factor, r.alt, r.airspeed, self.h0, a,
                                   self.dt_agent, terminated, terminated | truncated,
                                   r.bound if self.batch.bound is not None else None)
        reward = np.sum([terms[k] for k in TERM_NAMES], axis=0)
        return StepResult(reward, terms, terminated.astype(bool), truncated.astype(bool),
                          reason, clipped)

    # ---------------------------------------------------------------- readout
    def _read(self) -> Readout:
        """The alignment's current values (every slot)."""
        b, tb, n = self.batch, self.batch.truth, self.n
        est = (b.misalignment_estimate if self.options.episode.include_estimate
               else np.zeros((n, 3)))
        # Per frame: the true error, its axes, and the filter's covariance of them.
        err = {f: b.error(f) for f in FRAMES}
        cov = {f: b.covariance(f) for f in FRAMES}
        sig = {f: rotation_sigma(cov[f]) for f in FRAMES}
        f = self.frame
        bound = {fr: (rotation_sigma(b.bound_covariance(fr)) if b.bound is not None
                      else np.full(n, np.nan)) for fr in FRAMES}
        return Readout(
            error=err[f], error_axes=b.error_axes(f), sigma=sig[f],
            sigma_axes=rotation_sigma_axes(cov[f]), covariance=cov[f],
            error_case=err["case"], error_instrument=err["instrument"],
            sigma_case=sig["case"], sigma_instrument=sig["instrument"],
            gyro_error=b.gyro_frame_error, gyro_sigma=b.gyro_frame_sigma,
            estimate=np.array(est, dtype=float), lipton=b.lipton, total=b.total_misalignment,
            time=b.time.copy(),
            load_factor=np.broadcast_to(tb.load_factor, (n, self.k)).copy(),
            alt=np.broadcast_to(tb.alt, (n, self.k)).copy(),
            airspeed=np.broadcast_to(tb.airspeed, (n, self.k)).copy(),
            end=b.last_rows.copy(), latency=b.latency, latency_estimate=b.latency_estimate,
            bound=bound[f], bound_case=bound["case"], bound_instrument=bound["instrument"])

    def observation(self) -> NDArray[np.float32]:
        """The observations (N, size) float32 (:func:`alignenv.observation.encode`)."""
        phi, theta, psi, p, q, r, vt, alt, fz, mass = self.batch.last_rows[:, _OBS_COLS].T
        ro = self.readout
        return encode(roll=phi, pitch=theta, heading_change=psi - self.psi0,
                      body_rates=np.stack([p, q, r], axis=-1),
                      airspeed_change=vt * FT - self.v0, altitude_change=alt * FT - self.h0,
                      load_factor=-fz / mass * (LBF / SLUG) / G0,
                      sigma_axes=ro.sigma_axes, prior_sigma=self.prior,
                      time_fraction=self.steps / self.max_steps,
                      estimate=ro.estimate if self.options.episode.include_estimate else None)

    def info_values(self, slots: NDArray[np.intp] | slice) -> dict[str, Array]:
        """The readout's info values of *slots* (rows aligned with *slots*), keyed as the
        env's info."""
        r = self.readout
        return {"misalignment": r.error[slots], "misalignment_axes": r.error_axes[slots],
                "misalignment_sigma": r.sigma[slots],
                "misalignment_covariance": r.covariance[slots],
                "misalignment_case": r.error_case[slots],
                "misalignment_instrument": r.error_instrument[slots],
                "misalignment_sigma_case": r.sigma_case[slots],
                "misalignment_sigma_instrument": r.sigma_instrument[slots],
                "gyro_frame_error": r.gyro_error[slots], "gyro_frame_sigma": r.gyro_sigma[slots],
                "lipton_reference": r.lipton[slots],
                "total_misalignment": r.total[slots], "time": r.time[slots],
                **({"latency": r.latency[slots], "latency_estimate": r.latency_estimate[slots]}
                   if self.batch.v1 else {}),
                **({"information_bound": r.bound[slots],
                    "information_bound_case": r.bound_case[slots],
                    "information_bound_instrument": r.bound_instrument[slots]}
                   if self.batch.bound is not None else {})}


__all__ = ["TERM_NAMES", "EpisodeBatch", "Readout", "StepResult", "clip_actions"]
