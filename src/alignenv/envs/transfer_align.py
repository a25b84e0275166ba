"""The transfer-alignment environment (``alignenv/TransferAlign-v0`` and its variants)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from alignenv.envs.config import (
    ACTION_MODES,
    ESTIMATORS,
    LINK_PRESETS,
    NAV_ESTIMATORS,
    REWARD_MODES,
    VIBRATION_PRESETS,
    ActionConfig,
    EnvOptions,
    EpisodeConfig,
    RewardConfig,
    check_keys,
    check_number,
    config_from,
)
from alignenv.envs.core import EpisodeBatch, clip_actions
from alignenv.errors import ConfigError, require
from alignenv.estimation.filter import (
    HONEST_CONSIDER,
    HONEST_STATES,
    MEASUREMENTS,
    STATE_BLOCKS,
    FilterConfig,
)
from alignenv.observation import OBS_BOUND, obs_size
from alignenv.observation import OBS_FIELDS as OBS_FIELDS  # re-exported (the old home)
from alignenv.observation import bounded_float32 as _bounded_float32  # noqa: F401 (tests)
from alignenv.scenario import AlignmentRun, ScenarioConfig
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    LinkConfig,
    MasterInsConfig,
    MountingConfig,
    VibrationConfig,
    preset,
)
from alignenv.sensors.mounting import DEFAULT_LEVER_ARM_M
from alignenv.sensors.presets import PRESETS
from alignenv.sim.aircraft import AircraftConfig, InitialConditions, available_aircraft
from alignenv.sim.autopilot import AutopilotConfig
from alignenv.telemetry import Telemetry

Array = NDArray[np.float64]

FLEXURE_PRESETS = ("rigid", "quasi_static", "flexible")
#: The keys of ``reset(options=...)`` (``heading`` is the deprecated name of ``heading_rad``).
RESET_OPTIONS = ("heading_deg", "heading_rad", "misalignment")
_RESET_OPTIONS_SHOWN = "heading_deg, heading_rad, misalignment"
_TWO_PI = 2.0 * math.pi
#: Aircraft the env is tuned and tested for (others of the jsbsim package may work).
TESTED_AIRCRAFT = ("f16", "c172p")
#: Numeric keyword arguments checked for their type at construction: what each allows
#: (the ranges are checked where each value is used; EpisodeConfig checks its own fields).
_NUMERIC_KWARGS: dict[str, str] = {
    "altitude": "None (the aircraft's cruise altitude) or a number in [100, 20000] m",
    "airspeed": "None (the aircraft's cruise speed) or a number in [10, 600] m/s",
    "latitude": "a number in [-85, 85] deg, given in rad",
    "sim_rate_hz": "an integer number in [20, 1000] Hz",
    "imu_rate_hz": "a number > 0 Hz that divides sim_rate_hz",
    "filter_rate_hz": "a number > 0 Hz that divides imu_rate_hz",
    "misalignment_sigma": "a number in (0, 10 deg], given in rad",
}


#: The info's floats of both frames and of the gyro frame (rad).
_FRAME_FLOAT_KEYS = ("misalignment_case", "misalignment_instrument", "misalignment_sigma_case",
                     "misalignment_sigma_instrument", "gyro_frame_error", "gyro_frame_sigma")
#: The info's floats of the v1 path only (the link's true latency and the filter's
#: estimate of it [s]); v0's info is unchanged.
V1_FLOAT_KEYS = ("latency", "latency_estimate")
#: The info keys of the information bound (``information_bound=True``; v1): its whole-angle
#: 1-sigma in the env's ``error_frame`` and in each frame [rad].
BOUND_KEYS = ("information_bound", "information_bound_case", "information_bound_instrument")


class ResetNeeded(gym.error.ResetNeeded, RuntimeError):
    """``step()`` before a successful ``reset()`` or after the episode ended.

    A gymnasium ``ResetNeeded`` (what ``OrderEnforcing`` raises) and a ``RuntimeError``.
    """


def _short(value: object, limit: int = 80) -> str:
    """``repr(value)`` on one line, at most *limit* characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _numeric_vector(field: str, value: object, n: int, allowed: str) -> Array:
    """*value* as a float64 array of shape (n,), refusing strings, bools, non-finite values."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged sequences
        arr = np.asarray(None)
    require(arr.dtype.kind in "iuf" and arr.shape == (n,) and bool(np.isfinite(arr).all()),
            field, value, allowed)
    return arr.astype(float)


def _names(field: str, value: object, allowed: tuple[str, ...], non_empty: bool) -> None:
    """A tuple or list of names, each one of *allowed*."""
    ok = isinstance(value, (tuple, list)) and all(isinstance(v, str) and v in allowed
                                                  for v in value)
    require(ok and (len(value) > 0 or not non_empty), field, value,  # type: ignore[arg-type]
            f"a {'non-empty ' if non_empty else ''}tuple of names from {', '.join(allowed)}")
# The observation's layout, scalings and encoding: alignenv.observation (OBS_FIELDS).


#: The presets of the configuration keywords ``flexure``, ``link`` and ``vibration``:
#: (the config class, {preset name: builder}).
_PRESETS: dict[str, tuple[type, dict[str, Callable[[], Any]]]] = {
    "flexure": (FlexureConfig, {
        "rigid": FlexureConfig,
        "quasi_static": lambda: FlexureConfig(droop_per_g=(-1e-3, 0.0, 0.0)),
        "flexible": FlexureConfig.flexible}),
    "link": (LinkConfig, {"ideal": LinkConfig.ideal, "v1": LinkConfig.v1}),
    "vibration": (VibrationConfig, {"off": VibrationConfig.off,
                                    "fighter_pylon": VibrationConfig.fighter_pylon}),
}
assert tuple(_PRESETS["flexure"][1]) == FLEXURE_PRESETS
assert tuple(_PRESETS["link"][1]) == LINK_PRESETS
assert tuple(_PRESETS["vibration"][1]) == VIBRATION_PRESETS


def _preset(field: str, value: Any) -> Any:
    """The config of keyword *field*: *value* itself when it is an instance of the field's
    config class, else the preset it names (a one-line error naming the presets)."""
    cls, builders = _PRESETS[field]
    if isinstance(value, cls):
        return value
    require(isinstance(value, str) and value in builders, field, value,
            f"one of {', '.join(map(repr, builders))} or a {cls.__name__}")
    return builders[value]()


def _nav_filter(imu_rate_hz: float, slave: ImuErrorModel, master: MasterInsConfig,
                prior_sigma: tuple[float, float, float], vibration: VibrationConfig) -> Any:
    """``estimator="v1"``: :meth:`NavFilterConfig.v1` with the env's IMU rate, the truth's
    slave and master IMU models, the mounting prior (the misalignment sigma) and the
    master INS's error sigmas as the priors of its consider states and the station's
    vibration spectrum in R (what the filter assumes; ``nav_filter_config`` gives another
    assumption).  The lever arm is the
    scenario's mounting's (:class:`AlignmentBatch` hands it to the filter).
    The filter's default ``rate_lag_samples`` (0.5): the scenario's station truth gives
    the slave's lever-arm velocity at a row with the mid-row rate
    (``SlaveStation._lever_increments``; it was ``(1.5 w_j - 0.5 w_{j-1}) x r`` plus a
    drift, which needed 1.5 and still biased the wing rock's latency)."""
    from alignenv.estimation.nav_filter import NavFilterConfig

    return NavFilterConfig.v1(
        imu_rate_hz=float(imu_rate_hz), slave_model=slave, master_model=master.imu,
        prior_mounting_sigma=tuple(prior_sigma),
        master_attitude_sigma=(master.level_sigma, master.level_sigma, master.heading_sigma),
        master_velocity_sigma=master.initial_velocity_sigma, vibration=vibration)


def _model(value: str | ImuErrorModel, field: str) -> ImuErrorModel:
    if isinstance(value, ImuErrorModel):
        return value
    require(isinstance(value, str) and value in PRESETS, field, value,
            f"a preset name ({', '.join(map(repr, sorted(PRESETS)))}) or an ImuErrorModel")
    return preset(value)


def _honest_filter(fkw: dict[str, Any], filter_states: tuple[str, ...], given: bool,
                   flex: FlexureConfig) -> FilterConfig:
    """``estimator="honest"``: :meth:`FilterConfig.honest` with the env's rates, models,
    lever arm and flexure (*fkw*).  Its states are :data:`HONEST_STATES` (plus
    ``"flexure"`` when the flexure is dynamic, as v0 adds it); *filter_states*, when
    *given*, replace them, and every block of :data:`HONEST_STATES` and
    :data:`HONEST_CONSIDER` not among them is carried as a consider state (so no
    constant error falls back into R)."""
    if given:
        states = tuple(filter_states)
    else:
        states = HONEST_STATES
        if not flex.is_rigid and any(s > 0 for s in flex.sigma):
            states = states + ("flexure",)
    consider = tuple(b for b in HONEST_STATES + HONEST_CONSIDER if b not in states)
    return FilterConfig.honest(states=states, consider=consider, **fkw)


@dataclass(frozen=True)
class EnvSetup:
    """What the keyword arguments of :class:`TransferAlignEnv` build (validated): shared by
    the single env and :class:`~alignenv.envs.vector.TransferAlignVectorEnv`."""

    scenario: ScenarioConfig
    options: EnvOptions
    ap_intervals: int
    max_steps: int
    dt_agent: float
    master_model: ImuErrorModel
    slave_model: ImuErrorModel
    prior_sigma: tuple[float, float, float]
    estimator: str = "v0"


def env_setup(*,
              aircraft: Any, altitude: Any, airspeed: Any, latitude: Any, heading: Any,
              sim_rate_hz: Any, imu_rate_hz: Any, filter_rate_hz: Any, agent_rate_hz: Any,
              duration: Any, slave: Any, master: Any, misalignment_sigma: Any, lever_arm:
              Any, flexure: Any, measurements: Any, filter_states: Any, filter_config: Any,
              action_mode: Any,
              reward_mode: Any, reward: Any, action: Any, heading_jitter: Any,
              max_altitude_deviation: Any, include_estimate: Any, error_frame: Any,
              estimator: Any, link: Any, vibration: Any, nav_filter_config: Any,
              information_bound: Any, render_mode: Any) -> EnvSetup:
    """Check every keyword argument of :class:`TransferAlignEnv` (all given, the defaults
    filled in) and build its configuration; a :class:`ConfigError` names the field."""
    kwargs = dict(locals())
    require(render_mode in (None, "rgb_array"), "render_mode", render_mode,
            "None or 'rgb_array'")
    for name, allowed in _NUMERIC_KWARGS.items():
        if not (kwargs[name] is None and name in ("altitude", "airspeed")):
            check_number(name, kwargs[name], allowed=allowed)
    check_number("heading", heading, -_TWO_PI, _TWO_PI,
                 allowed="a number in [-2*pi, 2*pi] rad (degrees: math.radians(...))")
    episode = EpisodeConfig(agent_rate_hz=agent_rate_hz, duration=duration,
                            max_altitude_deviation=max_altitude_deviation,
                            heading_jitter=heading_jitter, include_estimate=include_estimate,
                            error_frame=error_frame)
    # the estimators of the link: v0's of raw increments, or v1's of a navigation link
    link_cfg = _preset("link", link)
    nav = link_cfg.payload == "navigation"
    allowed_est = NAV_ESTIMATORS if nav else ESTIMATORS
    hint = ""
    if estimator in NAV_ESTIMATORS + ESTIMATORS:
        hint = (" with a navigation link (link='v1'); 'v0' and 'honest' with link='ideal'"
                if nav else " with link='ideal'; 'v1' with a navigation link (link='v1')")
    require(isinstance(estimator, str) and estimator in allowed_est, "estimator", estimator,
            f"one of {', '.join(map(repr, allowed_est))}{hint}")
    require(action_mode in ACTION_MODES, "action_mode", action_mode,
            f"one of {', '.join(map(repr, ACTION_MODES))}")
    require(reward_mode in REWARD_MODES, "reward_mode", reward_mode,
            f"one of {', '.join(map(repr, REWARD_MODES))}")
    installed = available_aircraft()
    require(isinstance(aircraft, str) and aircraft in installed, "aircraft", aircraft,
            f"{' or '.join(map(repr, TESTED_AIRCRAFT))} (tested), or another aircraft of "
            f"the installed jsbsim package: "
            f"{', '.join(a for a in installed if a not in TESTED_AIRCRAFT)}")
    require(0 < misalignment_sigma <= math.radians(10),
            "misalignment_sigma", misalignment_sigma, _NUMERIC_KWARGS["misalignment_sigma"])
    lever_allowed = "three finite numbers [m] with |r| <= 30 m"
    r = _numeric_vector("lever_arm", lever_arm, 3, lever_allowed)
    require(float(np.linalg.norm(r)) <= 30, "lever_arm", lever_arm, lever_allowed)
    _names("measurements", measurements, MEASUREMENTS, non_empty=True)
    if filter_states is not None:
        _names("filter_states", filter_states,
               tuple(k for k in STATE_BLOCKS if k != "misalignment"), non_empty=False)
    ratio = filter_rate_hz / agent_rate_hz if agent_rate_hz > 0 else 0.0
    require(agent_rate_hz > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
            "agent_rate_hz", agent_rate_hz,
            f"a divisor of filter_rate_hz={filter_rate_hz} Hz")
    require(duration >= 1.0 / filter_rate_hz if filter_rate_hz > 0 else False, "duration",
            duration, f">= one filter interval (1/filter_rate_hz = "
            f"{1.0 / filter_rate_hz if filter_rate_hz > 0 else float('inf')} s)")
    steps = duration * agent_rate_hz
    require(abs(steps - round(steps)) < 1e-9 and round(steps) >= 1, "duration", duration,
            f"a whole number (>= 1) of agent steps of 1/agent_rate_hz = "
            f"{1.0 / agent_rate_hz} s")
    ic = InitialConditions.for_aircraft(
        aircraft, latitude=latitude, heading=heading,
        **({"altitude": altitude} if altitude is not None else {}),
        **({"airspeed": airspeed} if airspeed is not None else {}))
    ac_cfg = AircraftConfig(aircraft, initial_conditions=ic, sim_rate_hz=sim_rate_hz)
    slave_m = _model(slave, "slave")
    master_m = _model(master, "master")
    flex = _preset("flexure", flexure)
    given_states = filter_states is not None
    if filter_states is None:
        filter_states = ("accel_bias", "gyro_bias", "droop")
        if not flex.is_rigid and any(s > 0 for s in flex.sigma):
            filter_states = filter_states + ("flexure",)
    sig = (float(misalignment_sigma),) * 3
    fkw: dict[str, Any] = dict(
        rate_hz=filter_rate_hz, imu_rate_hz=imu_rate_hz, measurements=tuple(measurements),
        prior_misalignment_sigma=sig, slave_model=slave_m, master_model=master_m,
        lever_arm_m=tuple(float(v) for v in r),
        flexure=flex if not flex.is_rigid else FlexureConfig.flexible())
    if estimator in ("v0", "v1"):  # v1: v0's filter config, unused (the rates checked)
        fcfg = FilterConfig(states=tuple(filter_states), **fkw)
    else:
        fcfg = _honest_filter(fkw, filter_states, given_states, flex)
    # filter_config: the filter's assumption given apart from the truth (error budget).
    require(filter_config is None or (isinstance(filter_config, FilterConfig) and kwargs[
        "filter_states"] is None and (filter_config.rate_hz, filter_config.imu_rate_hz) == (
        filter_rate_hz, imu_rate_hz)), "filter_config", _short(filter_config), "None or a "
        "FilterConfig with rate_hz=filter_rate_hz, imu_rate_hz=imu_rate_hz, filter_states=None")
    fcfg = filter_config or fcfg
    # v1: the master's navigation solution over the link, the slave's INS and its filter
    vib = _preset("vibration", vibration)
    nav_cfg = None
    if nav:
        from alignenv.estimation.nav_filter import NavFilterConfig

        require(nav_filter_config is None or isinstance(nav_filter_config, NavFilterConfig),
                "nav_filter_config", _short(nav_filter_config), "None or a NavFilterConfig")
        nav_cfg = nav_filter_config or _nav_filter(
            imu_rate_hz, slave_m, MasterInsConfig(imu=master_m, imu_rate_hz=imu_rate_hz), sig,
            vib)
        require(filter_config is None, "filter_config", _short(filter_config),
                "None with estimator='v1' (its filter is nav_filter_config)")
    else:
        require(nav_filter_config is None, "nav_filter_config", _short(nav_filter_config),
                "None unless estimator='v1'")
    require(isinstance(information_bound, bool) and (nav or not information_bound),
            "information_bound", information_bound,
            "True or False (True only with estimator='v1': the bound is its filter's)")
    require(reward_mode != "final_bound" or information_bound, "reward_mode", reward_mode,
            "'final_bound' only with information_bound=True (estimator 'v1'); or one of "
            + ", ".join(repr(m) for m in REWARD_MODES if m != "final_bound"))
    ap_rate = 40.0 if sim_rate_hz % 40 == 0 else sim_rate_hz
    scenario = ScenarioConfig(
        aircraft=ac_cfg, autopilot=AutopilotConfig.for_aircraft(aircraft, rate_hz=ap_rate),
        imu_rate_hz=imu_rate_hz, slave=slave_m,
        master=MasterInsConfig(imu=master_m, imu_rate_hz=imu_rate_hz),
        mounting=MountingConfig(misalignment_sigma=sig,
                                lever_arm_m=tuple(float(v) for v in r)),
        flexure=flex, vibration=vib, filter=fcfg, link=link_cfg, nav_filter=nav_cfg,
        information_bound=information_bound)
    act = config_from(ActionConfig, action, "action", mode=action_mode)
    rew = config_from(RewardConfig, reward, "reward", mode=reward_mode)
    if aircraft == "c172p" and reward is None:
        rew = replace(rew, min_airspeed=30.0, load_factor_limit=3.0)
    options = EnvOptions(action=act, reward=rew, episode=episode)
    ap_sub = scenario.autopilot.rate_hz / agent_rate_hz  # type: ignore[union-attr]
    require(abs(ap_sub - round(ap_sub)) < 1e-9 and round(ap_sub) >= 1, "agent_rate_hz",
            agent_rate_hz, f"a divisor of the autopilot rate {ap_rate} Hz")
    ap_intervals = int(round(ap_sub))
    max_steps = int(round(duration * agent_rate_hz))
    dt_agent = 1.0 / agent_rate_hz
    return EnvSetup(scenario=scenario, options=options, ap_intervals=ap_intervals,
                    max_steps=max_steps, dt_agent=dt_agent, master_model=master_m,
                    slave_model=slave_m, prior_sigma=sig, estimator=estimator)


class TransferAlignEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Fly maneuvers that make a slave IMU's mounting misalignment observable.

    A JSBSim aircraft carries a pre-aligned master INS and a slave IMU on a
    wing pylon whose mounting is misaligned by about 1 deg per axis.  A
    vector-matching Kalman filter (specific force and angular rate, Lipton
    1967 §3.6) estimates the misalignment; the agent chooses the maneuver.

    Action space
    ------------
    ``Box(-1, 1, (3,), float32)`` (``action_mode="autopilot"``, default):
    ``[bank, load, speed]`` -> bank command ``bank * max_bank`` (60 deg),
    load factor ``n_level(bank) + load * max_load_factor_offset`` (2 g; 0 flies
    a coordinated level turn), airspeed ``v0 + speed * max_airspeed_offset``
    (30 m/s).  ``action_mode="stick"``: ``Box(-1, 1, (4,))`` raw aileron,
    elevator, rudder and throttle (``(a + 1) / 2``) added to the trim and held
    over the agent step.  Out-of-range actions are clipped to [-1, 1] (SB3's
    Gaussian policies sample beyond the bounds) and ``info["action_clipped"]``
    records by how much: ``max_i |a_i - clip(a_i, -1, 1)|``, 0.0 inside the
    bounds (and at reset).  Anything but a finite numeric array of the action
    size (strings, bools, NaN, another shape) raises :class:`ConfigError` (a
    ``ValueError``) naming ``action`` and the expected shape and bounds.

    Observation space
    -----------------
    ``Box(-10, 10, (16,), float32)`` (19 with ``include_estimate=True``):
    sin/cos of roll, pitch and of the heading change since the start; body
    rates [rad/s]; airspeed change / 50 m/s; altitude change / 500 m;
    (load factor - 1) / 3; ``log(sigma_i / prior_i) / log(1000)`` for the
    filter's per-axis 1-sigma of the error in ``error_frame``; fraction of the
    episode elapsed; optionally the (case frame's misalignment) estimate /
    prior.  Never the true misalignment; never NaN (clipped to the bounds).  The
    layout, the scalings, :func:`~alignenv.observation.encode` and
    :func:`~alignenv.observation.decode` live in :mod:`alignenv.observation`.

    Telemetry
    ---------
    ``env.telemetry`` (:class:`alignenv.telemetry.Telemetry`) keeps the episode's
    per-agent-step series (time, true error and 1-sigma in ``error_frame``, Lipton
    reference, track, altitude, bank, load factor, airspeed): ``render()`` draws it and
    the evaluation's ``EpisodeResult.series`` is a copy of it.

    Rewards
    -------
    Named terms in ``info["reward_terms"]`` whose sum is the reward:
    ``alignment`` (mode ``"error"``, the default: decrease of the true
    whole-angle error over the initial error -- the best of the three
    telescoping modes trained from scratch, see docs/agents.md; ``"sigma"``:
    decrease of the filter's whole-angle 1-sigma over its initial value;
    ``"log_sigma"``: decrease of ln sigma over
    ``ln(sigma_0 / sigma_ref)``; ``"log_error"``: decrease of ln e over
    ``ln(e_0 / sigma_ref)``; each telescopes to the episode's total
    reduction; ``"final_error"``: ``-(e_T / error_scale)^2`` at the episode's
    last step only, whose mean over episodes is the evaluation's mean square),
    ``load_factor``, ``altitude``, ``airspeed`` (envelope
    penalties, per second outside the limits), ``effort`` (off by default) and
    ``termination`` (once, on termination).  Every mode's error e and 1-sigma are
    those of ``error_frame``.

    Episode end
    -----------
    ``terminated`` on a crash or any envelope breach of the simulation
    (``SimulationDiverged``), filter divergence, or the altitude leaving
    ``h0 +- max_altitude_deviation``, with ``info["termination_reason"]``;
    ``truncated`` only at the time limit (``duration``, 60 s).  After either,
    ``step()`` raises :class:`ResetNeeded` (a gymnasium ``ResetNeeded`` and a
    ``RuntimeError``) until ``reset()`` succeeds; so it does before the first
    reset and after a ``reset()`` that raised (e.g. on invalid options).

    Error frames and estimator
    --------------------------
    ``error_frame`` chooses the frame whose alignment error ``misalignment``,
    ``misalignment_axes``, ``misalignment_sigma``, ``misalignment_covariance``, the
    reward's alignment term and the observation's sigma entries are: ``"case"``
    (default, v0) the slave's case, i.e. the mounting estimate ``C_ms_est`` against the
    true mounting ``C_ms``; ``"instrument"`` the slave's instrument frame, the
    accelerometer triad's axes which the slave INS navigates with, ``C_mi = C_ms
    exp([phi(E_a) x])`` (:func:`alignenv.nav.rotations.instrument_rotation` of the
    accelerometer triad's error matrix), against the filter's estimate of it
    (:meth:`~alignenv.estimation.filter.FilterBatch.frame_estimate`).  ``estimator``:
    ``"v0"`` (default: the v0 filter, constant instrument errors in R) or ``"honest"``
    (:meth:`~alignenv.estimation.filter.FilterConfig.honest`: cross-coupling and
    scale-factor states, the master's constant errors as consider states; with
    ``filter_states`` given, those are the states and the other honest blocks consider
    states).  Without cross-coupling
    states (``"v0"``) the filter's instrument-frame estimate and covariance are the
    case frame's, so only the true error differs (by the truth's ``phi(E_a)``, to
    first order).  The case frame's error has an unobservable part (a common rotation
    of the case and both triads changes no measurement); the instrument frame's is
    observable.

    Info keys (plain floats in radians, arrays, strings)
    -----------------------------------------------------
    ``misalignment`` true whole-angle error of the current estimate (in
    ``error_frame``); ``misalignment_axes`` its rotation vector ``e`` (``C_est^T C_true
    = exp([e x])``, the estimated frame's axes); ``misalignment_sigma`` the filter's
    whole-angle 1-sigma ``sqrt(tr misalignment_covariance)``;
    ``misalignment_covariance`` (3, 3) the filter's covariance of ``misalignment_axes``
    [rad^2]; ``misalignment_case``, ``misalignment_instrument`` the true whole-angle
    error of each frame and ``misalignment_sigma_case``,
    ``misalignment_sigma_instrument`` each frame's 1-sigma (whatever ``error_frame``);
    ``gyro_frame_error`` the norm of the error of the filter's estimate of the gyro
    triad's frame relative to the instrument frame (truth ``phi(E_g) - phi(E_a)``; the
    truth's norm without cross states) and ``gyro_frame_sigma`` its 1-sigma (0 without
    cross states); ``lipton_reference`` the thesis' analytic
    misalignment for the match vectors flown so far; ``total_misalignment`` the
    slave's attitude error in the navigation frame (master memory error
    included); ``reward_terms``; ``time`` [s]; ``action_clipped`` (see Action
    space; 0.0 at reset); ``termination_reason``.  With ``information_bound=True`` (v1):
    ``information_bound`` the whole-angle 1-sigma of the information bound in
    ``error_frame`` (the best the filter's model could know on this flight with the
    truth's message noise, docs/estimation.md) and ``information_bound_case``,
    ``information_bound_instrument`` that of each frame.

    Arguments
    ---------
    aircraft ("f16"), altitude (5000 m), airspeed (220 m/s), latitude (45 deg,
    given in rad), heading (0, in rad, |heading| <= 2 pi), sim_rate_hz (120),
    imu_rate_hz (120),
    filter_rate_hz (10), agent_rate_hz (5), duration (60 s), slave
    ("tactical"), master ("navigation"), misalignment_sigma (1 deg, rad),
    lever_arm (f16 mid-wing pylon, m), flexure ("quasi_static" | "rigid" |
    "flexible"), measurements (("specific_force", "angular_rate")),
    filter_states (("accel_bias", "gyro_bias", "droop")), filter_config (None: the
    filter assumes the truth's slave, master and flexure models; a FilterConfig: that
    assumption instead, with filter_states None), action_mode,
    reward_mode, reward (RewardConfig or dict of its fields), action
    (ActionConfig or dict), heading_jitter (0 rad, at most pi),
    max_altitude_deviation (2000 m), include_estimate (False), error_frame
    ("case" | "instrument"), estimator ("v0" | "honest" | "v1"), link ("ideal" |
    "v1" | a LinkConfig), vibration ("off" | "fighter_pylon" | a VibrationConfig),
    nav_filter_config (None | a NavFilterConfig, with estimator "v1"),
    information_bound (False; True: the information bound beside the v1 filter, in the
    info, at about twice the filter's cost), render_mode
    (None | "rgb_array").  All are checked at construction: an unknown name, a
    key of ``reward``/``action`` that is not a field of the config, a string or
    bool where a number belongs, NaN or inf, or a value out of range raises
    :class:`ConfigError` (a ``ValueError``) whose one-line message names the
    field and lists the allowed values (``durration=20 is invalid (unknown
    keyword argument ...; did you mean 'duration'?); allowed: aircraft, ...``).

    Reset options
    -------------
    ``reset(options=...)`` takes None or a dict with the keys
    ``misalignment`` ((3,) [rad, slave axes], |mu| < 0.5 rad; None: drawn),
    ``heading_deg`` (initial true heading [deg], |h| <= 360) or
    ``heading_rad`` (the same in rad, |h| <= 2 pi), at most one heading
    (default: ``heading`` + jitter).  ``heading`` (radians) is the deprecated
    name of ``heading_rad``: accepted with a ``DeprecationWarning``, and
    refused beyond 2 pi with a message pointing to ``heading_deg`` (``{"heading":
    90}`` was taken as 90 rad).  Other keys or types raise :class:`ConfigError`
    naming ``options`` and listing the keys.

    Randomness comes from ``self.np_random`` only: sensor errors of both IMUs,
    mounting misalignment, flexure, master memory error, JSBSim's seed, and
    (if ``heading_jitter > 0``) the initial heading.  Same seed, same actions:
    bit-identical episodes.  One caveat of JSBSim: its initial-condition
    object keeps round-off (~1e-10) of the previous initial conditions, so
    with heading jitter on, an episode repeated *within one env* after other
    headings agrees to ~1e-10 only (two envs with the same history, and
    copies, stay bit-identical).  Heading jitter is therefore off by default.

    Version history
    ---------------
    * v0: initial release; reward modes ``"log_error"`` and ``"final_error"`` added
      later (defaults and the other modes unchanged); keyword arguments ``error_frame``
      and ``estimator`` and the info keys ``misalignment_covariance``,
      ``misalignment_case``, ``misalignment_instrument``, ``misalignment_sigma_case``,
      ``misalignment_sigma_instrument``, ``gyro_frame_error``, ``gyro_frame_sigma`` added
      (issue 15; with the defaults every other value is unchanged, bit for bit);
      keyword arguments ``link``, ``vibration``, ``nav_filter_config`` and the estimator
      ``"v1"`` added (issue 16; the defaults are v0's); ``information_bound`` (v1
      only, default off; issue 17).
    * v1 (``alignenv/TransferAlign-v1``, issue 16): the master INS's navigation solution
      over a 50 Hz data link with latency, the slave's strapdown INS aligned by velocity
      and attitude matching (``estimator="v1"``), dynamic flexure and pylon vibration;
      the case-frame error is the slave INS's attitude error in slave axes; info keys
      ``latency`` and ``latency_estimate`` (docs/envs.md).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        *,
        aircraft: str = "f16",
        altitude: float | None = None,
        airspeed: float | None = None,
        latitude: float = math.radians(45.0),
        heading: float = 0.0,
        sim_rate_hz: float = 120.0,
        imu_rate_hz: float = 120.0,
        filter_rate_hz: float = 10.0,
        agent_rate_hz: float = 5.0,
        duration: float = 60.0,
        slave: str | ImuErrorModel = "tactical",
        master: str | ImuErrorModel = "navigation",
        misalignment_sigma: float = math.radians(1.0),
        lever_arm: tuple[float, float, float] = DEFAULT_LEVER_ARM_M,
        flexure: str | FlexureConfig = "quasi_static",
        measurements: tuple[str, ...] = ("specific_force", "angular_rate"),
        filter_states: tuple[str, ...] | None = None,
        filter_config: FilterConfig | None = None,
        action_mode: str = "autopilot",
        reward_mode: str = "error",
        reward: RewardConfig | dict[str, Any] | None = None,
        action: ActionConfig | dict[str, Any] | None = None,
        heading_jitter: float = 0.0,
        max_altitude_deviation: float = 2000.0,
        include_estimate: bool = False,
        error_frame: str = "case",
        estimator: str = "v0",
        link: str | LinkConfig = "ideal",
        vibration: str | VibrationConfig = "off",
        nav_filter_config: Any = None,
        information_bound: bool = False,
        render_mode: str | None = None,
        **unknown: Any,
    ) -> None:
        self._kwargs = {k: v for k, v in locals().items()
                        if k not in ("self", "__class__", "unknown")}
        # Every keyword argument is checked here, before anything is built: unknown names,
        # types (no strings for numbers, no bools), then the ranges.
        check_keys(unknown, self._kwargs, what="keyword argument of TransferAlignEnv")
        setup = env_setup(**self._kwargs)
        self.render_mode = render_mode
        self.scenario, self.options = setup.scenario, setup.options
        self.ap_intervals, self.max_steps = setup.ap_intervals, setup.max_steps
        self.dt_agent = setup.dt_agent
        # The episode logic is the batched core's (N = 1); ``run`` is the single-run view
        # of its alignment (what the baselines, the evaluation and the export read).
        self.core = EpisodeBatch(setup, 1)
        self.run = AlignmentRun.of_batch(self.core.batch)
        self.reference = self.run.reference

        n_act = self.core.n_act
        self._n_act = n_act
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float32)
        self.obs_size = obs_size(include_estimate)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (self.obs_size,),
                                            dtype=np.float32)
        self._prior = self.core.prior
        #: The per-agent-step telemetry of the current episode (alignenv.telemetry): the
        #: render history, the evaluation's series and the export's custom properties.
        self.telemetry = Telemetry()
        self._renderer: Any = None
        self._episode: dict[str, Any] | None = None
        self._actions: list[Array] = []
        # None while step() may be called; otherwise why not (the message of ResetNeeded).
        self._refusal: str | None = "step() called before reset(); call reset() first"

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        # Not steppable until this reset has succeeded (a failed reset leaves no episode).
        self._refusal = "step() called after a failed reset(); call reset() again"
        self._episode = None
        opts = self._check_options(options)
        super().reset(seed=seed)
        episode = {
            "rng_state": self.np_random.bit_generator.state,
            "options": opts,
            "log_mark": len(self.run.flight.aircraft.reset_log),
        }
        self._actions = []
        out = self._reset_episode(opts)
        self._episode = episode
        return out

    @staticmethod
    def _check_options(options: object) -> dict[str, Any]:
        """The reset options, validated, as ``{"heading_rad": float, "misalignment": (3,)}``
        (each key only if given)."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise ConfigError(f"options={_short(options)} is invalid; allowed: None or a dict "
                              f"with keys {_RESET_OPTIONS_SHOWN}")
        options = dict(options)
        if "heading" in options:
            check_number("options.heading", options["heading"], -_TWO_PI, _TWO_PI,
                         allowed=f"a number in [-2*pi, 2*pi] rad -- 'heading' is in radians "
                         f"(deprecated: use heading_rad, or heading_deg="
                         f"{_short(options['heading'])} for degrees)")
            warnings.warn("reset option 'heading' is in radians and deprecated; use "
                          "'heading_rad' (or 'heading_deg' for degrees)", DeprecationWarning,
                          stacklevel=3)
            require("heading_rad" not in options, "options.heading", options["heading"],
                    "not together with heading_rad")
            options["heading_rad"] = options.pop("heading")
        check_keys(options, RESET_OPTIONS, prefix="options.", what="reset option",
                   shown=_RESET_OPTIONS_SHOWN)
        out: dict[str, Any] = {}
        if "heading_rad" in options and "heading_deg" in options:
            raise ConfigError(f"options={_short(options)} is invalid; allowed: at most one of "
                              f"heading_deg, heading_rad")
        if "heading_rad" in options:
            check_number("options.heading_rad", options["heading_rad"], -_TWO_PI, _TWO_PI,
                         allowed="a number in [-2*pi, 2*pi] rad (degrees: heading_deg)")
            out["heading_rad"] = float(options["heading_rad"])
        if "heading_deg" in options:
            check_number("options.heading_deg", options["heading_deg"], -360.0, 360.0,
                         unit="deg")
            out["heading_rad"] = math.radians(float(options["heading_deg"]))
        mis = options.get("misalignment")
        if mis is not None:
            allowed = "None or three finite numbers [rad, slave axes] with |mu| < 0.5 rad"
            arr = _numeric_vector("options.misalignment", mis, 3, allowed)
            require(float(np.linalg.norm(arr)) < 0.5, "options.misalignment", mis, allowed)
            out["misalignment"] = arr
        return out

    def _reset_episode(self, options: dict[str, Any]) -> tuple[NDArray[np.float32],
                                                              dict[str, Any]]:
        """Reset to the validated *options* (:meth:`_check_options`)."""
        core = self.core
        core.reset([0], [self.np_random], [options])
        exc = self.run.flight.batch.errors[0]
        if exc is not None:
            raise exc
        self._start = self.run.truth
        self._terminated_reason: str | None = None
        err, sigma, lipton = self._values()
        self.telemetry.start(self.run, err, sigma, lipton, frames=self._frames())
        out = self._observation(), self._info({name: 0.0 for name in reward_terms_names()},
                                              0.0, err, sigma, lipton)
        self._refusal = None
        return out

    # ------------------------------------------------------------------- step
    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._refusal is not None:
            raise ResetNeeded(self._refusal)
        # Cheap per-step checks: a numeric array (no strings, no bools) of the action size,
        # finite; the clip and the step are the batched core's (N = 1).
        if type(action) is np.ndarray:
            arr = action
        else:
            try:
                arr = np.asarray(action)
            except (TypeError, ValueError):  # a ragged sequence
                raise self._bad_action(action, "", None) from None
        if arr.dtype.kind not in "fiu" or arr.size != self._n_act:
            raise self._bad_action(action, "", arr.shape)
        if not np.isfinite(arr).all():
            raise self._bad_action(action, " (not finite)", None)
        a, clipped = clip_actions(arr.reshape(1, -1))
        self._actions.append(a[0])  # new, never modified: kept for the replay
        out = self.core.step(a, clipped)
        reason = out.reason[0]
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        err, sigma, lipton = self._values()
        terms = {k: float(v[0]) for k, v in out.terms.items()}
        reward = float(out.reward[0])
        self._terminated_reason = reason
        self._record(err, sigma, lipton)
        info = self._info(terms, float(clipped[0]), err, sigma, lipton)
        if terminated or truncated:
            how = f"terminated: {reason}" if terminated else "truncated"
            self._refusal = (f"step() called after the episode ended ({how} at "
                             f"t={float(self.core.readout.time[0]):.1f} s); call reset()")
        return self._observation(), reward, terminated, truncated, info

    def _values(self) -> tuple[float, float, float]:
        """The readout's true error, 1-sigma and Lipton reference (floats)."""
        r = self.core.readout
        return float(r.error[0]), float(r.sigma[0]), float(r.lipton[0])

    def _bad_action(self, action: Any, why: str, shape: tuple[int, ...] | None) -> ConfigError:
        n = self._n_act
        meaning = ("bank, load, speed" if self.options.action.mode == "autopilot"
                   else "aileron, elevator, rudder, throttle")
        got = f"; got shape {shape}" if shape is not None and shape != (n,) else ""
        return ConfigError(f"action={_short(action)} is invalid{why}; allowed: a finite float "
                           f"array of shape ({n},) in [-1, 1] ({meaning}; out-of-range values "
                           f"are clipped){got}")

    # ------------------------------------------------------------ observation
    def _observation(self) -> NDArray[np.float32]:
        return self.core.observation()[0]

    def _info(self, terms: dict[str, float], action_clipped: float, err: float | None = None,
              sigma: float | None = None, lipton: float | None = None) -> dict[str, Any]:
        v = self.core.info_values(slice(0, 1))
        info: dict[str, Any] = {
            "misalignment": float(v["misalignment"][0]) if err is None else err,
            "misalignment_axes": v["misalignment_axes"][0].copy(),  # a new float64 array
            "misalignment_sigma": float(v["misalignment_sigma"][0]) if sigma is None else sigma,
            "misalignment_covariance": v["misalignment_covariance"][0].copy(),
            **{k: float(v[k][0]) for k in _FRAME_FLOAT_KEYS},
            **{k: float(v[k][0]) for k in V1_FLOAT_KEYS + BOUND_KEYS if k in v},
            "lipton_reference": float(v["lipton_reference"][0]) if lipton is None else lipton,
            "total_misalignment": float(v["total_misalignment"][0]),
            "reward_terms": {k: float(t) for k, t in terms.items()},
            "time": float(v["time"][0]),
            "action_clipped": action_clipped,
        }
        if self._terminated_reason is not None:
            info["termination_reason"] = self._terminated_reason
        return info

    # ------------------------------------------------------------- rendering
    def _record(self, err: float | None = None, sigma: float | None = None,
                lipton: float | None = None) -> None:
        """One agent step into :attr:`telemetry` (the readout's values: those of the last
        good step when the flight failed in this one)."""
        r = self.core.readout
        self.telemetry.record(self.run, err, sigma, lipton, truth=r.end_truth(0),
                              time=float(r.time[0]), frames=self._frames())

    def _frames(self) -> dict[str, Any]:
        """The readout's frame values for the telemetry (slot 0 of the info values)."""
        return {k: v[0] for k, v in self.core.info_values(slice(0, 1)).items()}

    @property
    def _history(self) -> dict[str, list[float]]:
        """What :meth:`render` draws: :meth:`Telemetry.render_history` (bank in degrees)."""
        return self.telemetry.render_history()

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            return None
        from alignenv.envs.render import render_frame

        return render_frame(self._history)

    # -------------------------------------------------------- copy / pickle
    def __getstate__(self) -> dict[str, Any]:
        ac = self.run.flight.aircraft
        mark = self._episode["log_mark"] if self._episode else len(ac.reset_log)
        return {"kwargs": self._kwargs, "reset_log": list(ac.reset_log[:mark]),
                "episode": self._episode, "actions": [a.copy() for a in self._actions]}

    def __setstate__(self, state: dict[str, Any]) -> None:
        kwargs = dict(state["kwargs"])
        self.__init__(**kwargs)  # type: ignore[misc]
        self.run.flight.aircraft.replay_resets(state["reset_log"])
        ep = state["episode"]
        if ep is None:
            return
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = ep["rng_state"]
        self._np_random = rng
        self._episode = dict(ep)
        self._actions = []
        self._reset_episode(self._check_options(ep["options"]))
        for a in state["actions"]:
            self.step(a)

    def close(self) -> None:
        self._renderer = None


def reward_terms_names() -> tuple[str, ...]:
    return ("alignment", "load_factor", "altitude", "airspeed", "effort", "termination")
