"""The alignment error in two frames (issue 15): the env's ``error_frame`` and ``estimator``
keyword arguments, the new info keys, and the truth side (:class:`AlignmentBatch`).

Frames: ``"case"`` -- the slave's case, its mounting ``C_ms`` (what v0 reports); and
``"instrument"`` -- the slave's accelerometer triad's axes, ``C_mi = C_ms exp([phi(E_a)
x])`` with ``phi`` = :func:`alignenv.nav.rotations.instrument_rotation` of the truth's
accelerometer error matrix.  The filter's instrument-frame estimate is ``C_ms_est
exp([phi(E_a_est) x])``, so the instrument error is, to first order,

    e_instrument = e_case + phi(E_a) - phi(E_a_est)

-- without cross-coupling states (``estimator="v0"``) ``phi(E_a_est) = 0``: the filter's
instrument-frame estimate, covariance, 1-sigma and the observation's sigmas equal the
case frame's, and the true instrument error is the case error plus the truth's
``phi(E_a)``.

Episodes are short (2 s, 10 agent steps) and seeded; tolerances are stated per test.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import alignenv  # noqa: F401  (registers the ids)
from alignenv.envs import ENV_IDS, TransferAlignEnv
from alignenv.envs.config import ERROR_FRAMES, REWARD_MODES
from alignenv.envs.vector import _INFO_KEYS, TransferAlignVectorEnv
from alignenv.errors import ConfigError
from alignenv.estimation.filter import FRAMES, HONEST_CONSIDER, HONEST_STATES, FilterConfig
from alignenv.estimation.kalman import symmetrize
from alignenv.nav.rotations import instrument_rotation, rotvec_from_dcm
from alignenv.observation import decode

IDS = sorted(ENV_IDS)
SHORT = {"duration": 2.0}
ESTIMATORS = ["v0", "honest"]
NEW_KEYS = ("misalignment_covariance", "misalignment_case", "misalignment_instrument",
            "misalignment_sigma_case", "misalignment_sigma_instrument", "gyro_frame_error",
            "gyro_frame_sigma")
#: The v0 info keys (their values must not change with the defaults).
OLD_KEYS = ("misalignment", "misalignment_axes", "misalignment_sigma", "lipton_reference",
            "total_misalignment", "time", "action_clipped")


def _actions(seed: int, n_act: int, steps: int = 10) -> np.ndarray:
    return np.random.default_rng(100 + seed).uniform(-1.1, 1.1, (steps, n_act))


def _episode(env_id: str = "alignenv/TransferAlign-v0", seed: int = 3, **kw):
    """(env, [(obs, reward, info), ...]) of a seeded 2 s episode with seeded actions."""
    env = gym.make(env_id, disable_env_checker=True, **{**SHORT, **kw}).unwrapped
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for a in _actions(seed, env.action_space.shape[0]):
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            break
    return env, out


# ----------------------------------------------------------- v0 unchanged
# The recorded pre-issue-15 episodes: tests/envs/test_v0_reference.py.


@pytest.mark.parametrize("env_id", IDS)
def test_case_keys_are_the_old_keys_bitwise(env_id):
    env, out = _episode(env_id, seed=7)
    run = env.run
    for _, _, info in out:
        assert set(NEW_KEYS) <= set(info)
        assert info["misalignment_case"] == info["misalignment"]
        assert info["misalignment_sigma_case"] == info["misalignment_sigma"]
    # The last step against the pipeline's values directly.
    obs, _, info = out[-1]
    assert info["misalignment"] == run.misalignment_error == run.error("case")
    np.testing.assert_array_equal(info["misalignment_axes"], run.misalignment_error_axes)
    assert info["misalignment_sigma"] == run.filter.sigma
    np.testing.assert_array_equal(info["misalignment_covariance"], symmetrize(run.filter.P_mu))
    np.testing.assert_allclose(decode(obs).sigma_ratio * env.core.prior, run.filter.sigma_axes,
                               rtol=1e-4)


# ------------------------------------------------------- the truth side
def test_alignment_run_views_and_truth_frames():
    env, _ = _episode(seed=4)
    run, b = env.run, env.run.batch
    E = b.slave_imu.error_matrix  # (2, 1, 3, 3): gyro, accel
    phi_a = instrument_rotation(E[1])[0]
    C_true = b.mounting.C_ms_true[0]
    np.testing.assert_array_equal(b.true_frame("case")[0], C_true)
    # exp([phi x]) of the truth, to first order I + [phi x] (|phi| ~ 1e-3: 1e-6 second order)
    dC = C_true.T @ b.true_frame("instrument")[0] - np.eye(3)
    skew = np.array([[0, -phi_a[2], phi_a[1]], [phi_a[2], 0, -phi_a[0]],
                     [-phi_a[1], phi_a[0], 0]])
    np.testing.assert_allclose(dC, skew, atol=1e-6)
    np.testing.assert_allclose(run.true_gyro_frame, instrument_rotation(E[0])[0] - phi_a,
                               rtol=0, atol=0)
    for f in FRAMES:
        np.testing.assert_array_equal(run.error_dcm(f), b.error_dcm(f)[0])
        np.testing.assert_array_equal(run.error_axes(f), b.error_axes(f)[0])
        assert run.error(f) == b.error(f)[0]
        assert abs(run.error(f) - np.linalg.norm(run.error_axes(f))) < 1e-12
        np.testing.assert_array_equal(run.covariance(f), b.covariance(f)[0])
        assert run.sigma_of(f) == b.sigma_of(f)[0]
    assert run.gyro_frame_error == pytest.approx(
        np.linalg.norm(run.true_gyro_frame - run.filter.gyro_frame_estimate), abs=1e-15)
    with pytest.raises(ConfigError, match=r"^frame='body' is invalid; allowed: one of "
                                          r"'case', 'instrument'$"):
        b.error("body")


# ------------------------------------------------ instrument with v0 = case
def test_instrument_frame_with_v0_estimator():
    """No cross states: the filter side (sigma, covariance, observation, sigma-based
    rewards) of error_frame="instrument" is the case frame's bit for bit, and the true
    instrument error is the case error plus the truth's phi(E_a) to first order
    (tolerance 2 |phi| (|e| + |phi|), the second-order terms; |phi| ~ 1 mrad)."""
    for mode in ("sigma", "log_sigma"):
        env_c, case = _episode(seed=9, reward_mode=mode)
        env_i, inst = _episode(seed=9, reward_mode=mode, error_frame="instrument")
        for (oc, rc, ic), (oi, ri, ii) in zip(case, inst, strict=True):
            np.testing.assert_array_equal(oc, oi)
            assert rc == ri
            assert ii["misalignment_sigma"] == ic["misalignment_sigma"]
            assert ii["misalignment_sigma_instrument"] == ic["misalignment_sigma_case"]
            np.testing.assert_array_equal(ii["misalignment_covariance"],
                                          ic["misalignment_covariance"])
            assert ii["gyro_frame_sigma"] == 0.0
            assert ii["misalignment"] == ii["misalignment_instrument"]
            assert ii["misalignment_case"] == ic["misalignment"]
    run = env_i.run
    phi = instrument_rotation(run.batch.slave_imu.error_matrix[1])[0]
    d = run.error_axes("instrument") - run.error_axes("case")
    tol = 2 * np.linalg.norm(phi) * (run.error("case") + np.linalg.norm(phi))
    assert np.linalg.norm(d - phi) < tol
    assert np.linalg.norm(phi) > 10 * tol  # the check is not vacuous
    np.testing.assert_array_equal(run.filter.gyro_frame_estimate, np.zeros(3))
    assert run.gyro_frame_error == pytest.approx(np.linalg.norm(run.true_gyro_frame), rel=1e-15)


def test_honest_instrument_error_differs_by_phi():
    """With cross states the instrument error is e_case + phi(E_a) - phi(E_a_est) to
    first order; the frames' errors then differ by the truth's phi(E_a) less the
    filter's estimate of it (tolerance: the second-order terms, 2 |phi| (|e| + |phi|))."""
    env, _ = _episode(seed=9, estimator="honest", error_frame="instrument")
    run = env.run
    phi = instrument_rotation(run.batch.slave_imu.error_matrix[1])[0]
    phi_est = rotvec_from_dcm(run.filter.C_ms_est.T @ run.filter.frame_estimate("instrument"))
    assert np.linalg.norm(phi_est) > 0  # the filter has estimated cross-coupling
    d = run.error_axes("instrument") - run.error_axes("case")
    tol = 2 * (np.linalg.norm(phi) + np.linalg.norm(phi_est)) * (
        run.error("case") + np.linalg.norm(phi) + np.linalg.norm(phi_est))
    assert np.linalg.norm(d - (phi - phi_est)) < tol
    assert np.linalg.norm(phi) > 10 * tol


# ------------------------------------------------------------ covariance
@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("frame", ERROR_FRAMES)
def test_covariance_is_symmetric_psd_with_trace_sigma_squared(frame, estimator):
    _, out = _episode(seed=13, error_frame=frame, estimator=estimator)
    for _, _, info in out:
        P = info["misalignment_covariance"]
        assert P.shape == (3, 3) and P.dtype == np.float64
        np.testing.assert_array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() >= -1e-15 * np.trace(P)
        np.testing.assert_allclose(np.trace(P), info["misalignment_sigma"] ** 2, rtol=1e-12)
        s = info[f"misalignment_sigma_{frame}"]
        assert s == info["misalignment_sigma"]
        assert info[f"misalignment_{frame}"] == info["misalignment"]
        assert info["gyro_frame_error"] >= 0 and info["gyro_frame_sigma"] >= 0


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_observation_sigmas_follow_the_frame(estimator):
    env, out = _episode(seed=21, error_frame="instrument", estimator=estimator)
    obs, _, info = out[-1]
    P = env.run.covariance("instrument")
    np.testing.assert_array_equal(P, info["misalignment_covariance"])
    np.testing.assert_allclose(decode(obs).sigma_ratio * env.core.prior, np.sqrt(np.diag(P)),
                               rtol=1e-4)


# ----------------------------------------------------------------- reward
# "final_bound" needs the v1 filter's information bound
# (tests/evaluation/test_information_bound.py)
@pytest.mark.parametrize("mode", [m for m in REWARD_MODES if m != "final_bound"])
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_every_reward_mode_uses_the_chosen_frame(mode, estimator):
    """Summed over the episode, the alignment term is the mode's telescoped reduction of
    the instrument frame's error or 1-sigma (rtol 1e-9: the sum's rounding)."""
    _, out = _episode(seed=17, error_frame="instrument", estimator=estimator, reward_mode=mode)
    e = np.array([i["misalignment_instrument"] for _, _, i in out])
    s = np.array([i["misalignment_sigma_instrument"] for _, _, i in out])
    total = sum(i["reward_terms"]["alignment"] for _, _, i in out[1:])
    ref = 1e-4
    expect = {"error": (e[0] - e[-1]) / e[0], "sigma": (s[0] - s[-1]) / s[0],
              "log_error": np.log(e[0] / e[-1]) / np.log(e[0] / ref),
              "log_sigma": np.log(s[0] / s[-1]) / np.log(s[0] / ref),
              "final_error": -(e[-1] / 3e-4) ** 2}[mode]
    assert total == pytest.approx(expect, rel=1e-9, abs=1e-15)


# ------------------------------------------------------- single == vector
@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("frame", ERROR_FRAMES)
def test_vector_slot_equals_single_env_for_the_new_keys(frame, estimator):
    """Slot i of the native vector env (N = 3) == the single env of its seed, every key
    (rtol 1e-12, atol 1e-14, the vector env tests' tolerance), through one autoreset."""
    seeds = [5, 0, 12]
    kw = {**SHORT, "error_frame": frame, "estimator": estimator}
    venv = gym.make_vec("alignenv/TransferAlign-v0", num_envs=3,
                        vectorization_mode="vector_entry_point", **kw)
    obs, vinfo = venv.reset(seed=seeds)
    steps = 12
    acts = np.stack([_actions(s, 3, steps) for s in seeds], axis=1)  # (steps, 3, 3)
    vout = [(obs, vinfo)]
    for a in acts:
        obs, _, _, _, vinfo = venv.step(a)
        vout.append((obs, vinfo))
    for i, s in enumerate(seeds):
        env = gym.make("alignenv/TransferAlign-v0", disable_env_checker=True, **kw).unwrapped
        obs, info = env.reset(seed=s)
        sout, done = [(obs, info)], False
        for a in acts[:, i]:
            if done:
                obs, info = env.reset()
                done = False
            else:
                obs, _, te, tr, info = env.step(a)
                done = te or tr
            sout.append((obs, info))
        for (vo, vi), (so, si) in zip(vout, sout, strict=True):
            np.testing.assert_allclose(vo[i], so, atol=1e-6)
            for key in NEW_KEYS + OLD_KEYS:
                assert vi[f"_{key}"][i]
                np.testing.assert_allclose(vi[key][i], si[key], rtol=1e-12, atol=1e-14,
                                           err_msg=key)
    assert set(NEW_KEYS) <= set(_INFO_KEYS)
    venv.close()


# ---------------------------------------------------------------- checkers
@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_with_the_new_kwargs(env_id, estimator):
    env = gym.make(env_id, error_frame="instrument", estimator=estimator, **SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped)
    assert not [str(w.message) for w in caught], [str(w.message) for w in caught]


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_with_the_new_kwargs(env_id, estimator):
    """Every registered id's vector entry point takes the kwargs; spaces, masks, shapes."""
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                        error_frame="instrument", estimator=estimator, **SHORT)
    assert isinstance(venv.unwrapped, TransferAlignVectorEnv)
    assert venv.unwrapped.options.episode.error_frame == "instrument"
    obs, info = venv.reset(seed=1)
    assert venv.observation_space.contains(obs)
    for _ in range(3):
        obs, r, te, tr, info = venv.step(venv.action_space.sample())
        assert venv.observation_space.contains(obs)
    assert info["misalignment_covariance"].shape == (2, 3, 3)
    for key in NEW_KEYS:
        assert info[f"_{key}"].all() and np.isfinite(info[key]).all()
    np.testing.assert_array_equal(info["misalignment"], info["misalignment_instrument"])
    venv.close()


# -------------------------------------------------------------- bad values
@pytest.mark.parametrize("field,value,allowed", [
    ("error_frame", "Case", "one of 'case', 'instrument'"),
    ("error_frame", None, "one of 'case', 'instrument'"),
    ("error_frame", 1, "one of 'case', 'instrument'"),
    ("error_frame", ["case"], "one of 'case', 'instrument'"),
    ("estimator", "honestt", "one of 'v0', 'honest'"),
    ("estimator", True, "one of 'v0', 'honest'"),
    ("estimator", ("v0",), "one of 'v0', 'honest'"),
])
def test_bad_values_raise_one_line_errors(field, value, allowed):
    msg = f"{field}={value!r} is invalid; allowed: {allowed}"
    for make in (lambda: TransferAlignEnv(**{field: value}),
                 lambda: TransferAlignVectorEnv(num_envs=2, **{field: value}),
                 lambda: gym.make("alignenv/TransferAlignFlex-v0", **{field: value})):
        with pytest.raises(ConfigError) as exc:
            make()
        assert str(exc.value) == msg
        assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match="did you mean 'error_frame'"):
        TransferAlignEnv(error_fram="case")


def test_estimator_builds_the_filter_config():
    """"v0": v0's FilterConfig (no consider states); "honest": FilterConfig.honest() with
    the env's models (flexure states added with dynamic flexure, as v0 adds them); given
    filter_states are the states and the other honest blocks consider states."""
    v0 = TransferAlignEnv(**SHORT).scenario.filter
    assert v0.consider == () and v0.states == ("accel_bias", "gyro_bias", "droop")
    honest = TransferAlignEnv(estimator="honest", **SHORT).scenario.filter
    assert honest == FilterConfig.honest(**{f: getattr(v0, f) for f in (
        "rate_hz", "imu_rate_hz", "measurements", "prior_misalignment_sigma", "slave_model",
        "master_model", "lever_arm_m", "flexure")})
    assert honest.states == HONEST_STATES and honest.consider == HONEST_CONSIDER
    flex = TransferAlignEnv(estimator="honest", flexure="flexible", **SHORT).scenario.filter
    assert flex.states == HONEST_STATES + ("flexure",) and flex.consider == HONEST_CONSIDER
    given = TransferAlignEnv(estimator="honest", filter_states=("accel_bias", "accel_cross"),
                             **SHORT).scenario.filter
    assert given.states == ("accel_bias", "accel_cross")
    assert set(given.consider) == set(HONEST_STATES + HONEST_CONSIDER) - set(given.states)


def test_every_registered_id_accepts_the_kwargs():
    for env_id in IDS:
        env = gym.make(env_id, error_frame="instrument", estimator="v0", **SHORT).unwrapped
        assert env.options.episode.error_frame == "instrument"
        assert env.core.setup.estimator == "v0"
