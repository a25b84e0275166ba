"""The env's contract with a user who gets things wrong (issue 19, items 3 and 4).

Every refused input raises ``ConfigError`` (a ``ValueError``) with one line naming the field
and listing what is allowed; ``step`` is refused after the episode ended and after a failed
reset; clipped actions are reported in ``info["action_clipped"]``; seeded episodes are the
same numbers as before these checks existed.
"""

from __future__ import annotations

import inspect
import math
import pickle
import warnings
from dataclasses import fields

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401  (registers the ids)
from alignenv.envs import ActionConfig, RewardConfig, TransferAlignEnv
from alignenv.envs.transfer_align import RESET_OPTIONS, ResetNeeded
from alignenv.errors import ConfigError
from alignenv.sensors.presets import PRESETS

ID = "alignenv/TransferAlign-v0"
KWARGS = [n for n in inspect.signature(TransferAlignEnv.__init__).parameters
          if n not in ("self", "unknown")]


def _error(fn, *args, **kwargs) -> str:
    """The one-line message of the ConfigError that ``fn(*args, **kwargs)`` raises."""
    with pytest.raises(ConfigError) as info:
        fn(*args, **kwargs)
    assert isinstance(info.value, ValueError)
    msg = str(info.value)
    assert "\n" not in msg and "is invalid" in msg and "allowed: " in msg, msg
    return msg


@pytest.fixture(scope="module")
def env():
    return gym.make(ID, duration=1.0).unwrapped


# ------------------------------------------------------------------ keyword arguments
def test_unknown_kwarg_names_it_suggests_the_close_one_and_lists_all():
    msg = _error(gym.make, ID, durration=20)
    assert msg.startswith("durration=20 is invalid")
    assert "did you mean 'duration'?" in msg
    listed = msg.split("allowed: ", 1)[1].split(", ")
    assert listed == KWARGS


@pytest.mark.parametrize(("kwarg", "cls", "key"), [
    ("reward", RewardConfig, "foo"), ("action", ActionConfig, "max_bnk")])
def test_unknown_key_of_a_dict_kwarg_names_it_and_lists_the_fields(kwarg, cls, key):
    msg = _error(gym.make, ID, **{kwarg: {key: 1}})
    assert msg.startswith(f"{kwarg}.{key}=1 is invalid")
    assert msg.split("allowed: ", 1)[1].split(", ") == [f.name for f in fields(cls)]
    if key == "max_bnk":
        assert "did you mean 'max_bank'?" in msg


def test_dict_kwarg_of_the_wrong_type_lists_the_fields():
    msg = _error(gym.make, ID, reward=[1])
    assert msg.startswith("reward=[1] is invalid")
    assert all(f.name in msg for f in fields(RewardConfig))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"duration": "60"}, "duration='60' is invalid; allowed: a number in (0, 3600] s"),
    ({"duration": True}, "duration=True is invalid; allowed: a number in (0, 3600] s"),
    ({"duration": float("nan")}, "duration=nan is invalid; allowed: a number in (0, 3600] s"),
    ({"duration": float("inf")}, "duration=inf is invalid; allowed: a number in (0, 3600] s"),
    ({"max_altitude_deviation": float("inf")}, "max_altitude_deviation=inf is invalid"),
    ({"agent_rate_hz": "5"}, "agent_rate_hz='5' is invalid"),
    ({"altitude": "5000"}, "altitude='5000' is invalid; allowed: None"),
    ({"latitude": None}, "latitude=None is invalid"),
    ({"misalignment_sigma": "0.01"}, "misalignment_sigma='0.01' is invalid"),
    ({"heading": 90.0}, "heading=90.0 is invalid; allowed: a number in [-2*pi, 2*pi] rad"),
    ({"include_estimate": 1}, "include_estimate=1 is invalid; allowed: True or False"),
    ({"lever_arm": ("1", "2", "3")}, "lever_arm=('1', '2', '3') is invalid"),
    ({"reward": {"sigma_ref": "1e-4"}}, "reward.sigma_ref='1e-4' is invalid; allowed: a number"),
    ({"reward": {"effort_weight": float("nan")}}, "reward.effort_weight=nan is invalid"),
    ({"action": {"max_bank": False}}, "action.max_bank=False is invalid"),
])
def test_wrong_types_and_non_finite_numbers_are_refused_not_coerced(kwargs, message):
    assert _error(gym.make, ID, **kwargs).startswith(message)


@pytest.mark.parametrize(("kwargs", "listed"), [
    ({"slave": "tact"}, sorted(PRESETS)),
    ({"master": 3}, sorted(PRESETS)),
    ({"flexure": "wobbly"}, ["rigid", "quasi_static", "flexible"]),
    ({"aircraft": "f-16"}, ["f16", "c172p", "737"]),
    ({"action_mode": "joystick"}, ["autopilot", "stick"]),
    ({"reward_mode": "fun"}, ["sigma", "error", "log_sigma", "log_error", "final_error"]),
    ({"measurements": "specific_force"}, ["specific_force", "angular_rate"]),
    ({"filter_states": ("bias",)}, ["accel_bias", "gyro_bias", "droop", "flexure"]),
])
def test_unknown_names_list_the_allowed_ones(kwargs, listed):
    (field, value), = kwargs.items()
    msg = _error(gym.make, ID, **kwargs)
    assert msg.startswith(f"{field}={value!r} is invalid")
    for name in listed:
        assert repr(name) in msg or name in msg.split("allowed: ", 1)[1], (name, msg)


# ------------------------------------------------------------------ reset options
def test_options_of_the_wrong_type_name_options_and_list_the_keys(env):
    msg = _error(env.reset, options=[1, 2])
    assert msg.startswith("options=[1, 2] is invalid")
    assert all(k in msg for k in RESET_OPTIONS)


def test_unknown_option_is_refused_with_the_keys(env):
    msg = _error(env.reset, seed=0, options={"headng_deg": 90})
    assert msg.startswith("options.headng_deg=90 is invalid")
    assert "did you mean 'heading_deg'?" in msg
    assert msg.endswith("allowed: heading_deg, heading_rad, misalignment")


@pytest.mark.parametrize(("options", "start"), [
    ({"heading": 90}, "options.heading=90 is invalid"),
    ({"heading_rad": 90}, "options.heading_rad=90 is invalid"),
    ({"heading_deg": 400}, "options.heading_deg=400 is invalid"),
    ({"heading_deg": "90"}, "options.heading_deg='90' is invalid"),
    ({"heading_deg": 90, "heading_rad": 1.0}, "options={"),
    ({"misalignment": "abc"}, "options.misalignment='abc' is invalid"),
    ({"misalignment": [0.1, 0.2]}, "options.misalignment=[0.1, 0.2] is invalid"),
    ({"misalignment": [0.4, 0.4, 0.0]}, "options.misalignment=[0.4, 0.4, 0.0] is invalid"),
])
def test_bad_option_values_are_refused(env, options, start):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        msg = _error(env.reset, seed=0, options=options)
    assert msg.startswith(start), msg


def test_degrees_in_the_radian_heading_point_to_heading_deg(env):
    msg = _error(env.reset, seed=0, options={"heading": 90})
    assert "radians" in msg and "heading_deg=90" in msg


def test_heading_deg_and_heading_rad_set_the_initial_heading(env):
    for options, heading in [({"heading_deg": 90}, math.pi / 2), ({"heading_deg": -45.0},
                             -math.pi / 4), ({"heading_rad": -1.0}, -1.0)]:
        env.reset(seed=0, options=options)
        psi = float(env.run.truth.euler[0, 2])  # in [0, 2 pi)
        assert math.remainder(psi - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


def test_deprecated_heading_warns_and_flies_as_heading_rad():
    a = gym.make(ID, duration=1.0).unwrapped
    b = gym.make(ID, duration=1.0).unwrapped
    with pytest.warns(DeprecationWarning, match="heading_rad"):
        oa, _ = a.reset(seed=4, options={"heading": 1.0})
    ob, _ = b.reset(seed=4, options={"heading_rad": 1.0})
    assert np.array_equal(oa, ob)
    assert np.array_equal(a.step(np.zeros(3))[0], b.step(np.zeros(3))[0])


# ------------------------------------------------------------------ step after the end
def test_step_before_reset_raises():
    e = TransferAlignEnv(duration=1.0)
    with pytest.raises(ResetNeeded, match=r"before reset\(\)"):
        e.step(np.zeros(3))


def test_step_after_truncation_raises_until_reset():
    env = gym.make(ID, duration=1.0)
    env.reset(seed=0)
    flags = [env.step(np.zeros(3, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True)
    with pytest.raises(ResetNeeded) as info:
        env.step(np.zeros(3, dtype=np.float32))
    assert isinstance(info.value, RuntimeError) and isinstance(info.value, gym.error.ResetNeeded)
    assert str(info.value) == ("step() called after the episode ended (truncated at t=1.0 s); "
                               "call reset()")
    env.reset(seed=1)
    assert env.step(np.zeros(3, dtype=np.float32))[2:4] == (False, False)


def test_step_after_termination_raises():
    env = gym.make(ID, max_altitude_deviation=30.0, duration=20.0).unwrapped
    env.reset(seed=0)
    for _ in range(100):
        *_, term, trunc, info = env.step(np.array([0.0, -1.0, 1.0]))
        if term:
            break
    assert term and not trunc
    with pytest.raises(ResetNeeded, match=rf"terminated: {info['termination_reason']} at t="):
        env.step(np.zeros(3))


def test_failed_reset_leaves_no_steppable_episode():
    env = gym.make(ID, duration=1.0)
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))  # a running episode ...
    with pytest.raises(ConfigError):
        env.reset(seed=1, options={"bogus": 1})
    with pytest.raises(ResetNeeded, match=r"after a failed reset\(\)"):  # ... is gone
        env.step(np.zeros(3, dtype=np.float32))
    obs, info = env.reset(seed=1)
    assert np.isfinite(obs).all() and info["action_clipped"] == 0.0
    env.step(np.zeros(3, dtype=np.float32))


def test_a_copy_of_an_ended_episode_is_not_steppable_either(env):
    env.reset(seed=0)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(np.zeros(3))
        done = term or trunc
    twin = pickle.loads(pickle.dumps(env))
    with pytest.raises(ResetNeeded):
        twin.step(np.zeros(3))


def test_vector_envs_autoreset_never_step_an_ended_episode():
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make(ID, duration=1.0)])
    venv.seed(0)
    venv.reset()
    dones = [venv.step(np.zeros((1, 3), dtype=np.float32))[2][0] for _ in range(11)]
    assert dones == [False] * 4 + [True] + [False] * 4 + [True, False]
    venv.close()
    gvec = gym.make_vec(ID, num_envs=2, vectorization_mode="sync", duration=1.0)
    gvec.reset(seed=0)
    for _ in range(12):
        gvec.step(np.zeros((2, 3), dtype=np.float32))
    gvec.close()


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("action", [
    "left", [0.1, 0.2], np.zeros(4), np.zeros((2, 3)), [[0.1], [0.2, 0.3]],
    np.array([True, False, True]), ["0.1", "0.2", "0.3"], None, {"bank": 1.0},
    np.array([np.nan, 0.0, 0.0]), [0.0, float("inf"), 0.0],
])
def test_bad_actions_name_action_and_the_expected_shape_and_bounds(env, action):
    env.reset(seed=0)
    msg = _error(env.step, action)
    assert msg.startswith("action=")
    assert "allowed: a finite float array of shape (3,) in [-1, 1]" in msg
    if isinstance(action, np.ndarray) and action.dtype.kind == "f" and action.shape == (3,):
        assert "(not finite)" in msg
    env.step(np.zeros(3))  # the episode goes on after a refused action


def test_stick_env_expects_four_actions():
    e = gym.make("alignenv/TransferAlignStick-v0", duration=1.0).unwrapped
    e.reset(seed=0)
    msg = _error(e.step, np.zeros(3))
    assert "shape (4,)" in msg and "got shape (3,)" in msg and "throttle" in msg


def test_action_clipped_reports_the_largest_excess_and_the_clip_is_unchanged():
    a = gym.make(ID, duration=1.0).unwrapped
    b = gym.make(ID, duration=1.0).unwrapped
    _, info = a.reset(seed=2)
    b.reset(seed=2)
    assert info["action_clipped"] == 0.0
    for wild, tame, excess in [
        ([1.5, -3.0, 0.2], [1.0, -1.0, 0.2], 2.0),
        ([0.5, -0.5, 1.0], [0.5, -0.5, 1.0], 0.0),
        (np.array([0.3, 1.7, -0.1], dtype=np.float32), [0.3, 1.0, -0.1],
         float(np.float32(1.7)) - 1.0),
    ]:
        oa, ra, _, _, ia = a.step(wild)
        ob, rb, _, _, ib = b.step(np.asarray(tame, dtype=np.float32 if
                                             isinstance(wild, np.ndarray) else float))
        assert ia["action_clipped"] == excess and ib["action_clipped"] == 0.0
        assert np.array_equal(oa, ob) and ra == rb


# ------------------------------------------------------------------ same numbers as before
#: Recorded with the code before these checks (commit 5ebef56): default kwargs but a 1 s
#: episode, seed 0; after three steps of [0.3, -0.2, 1.7] (clipped); seed 1 with the
#: options {"heading": 1.0, "misalignment": [0.01, -0.02, 0.015]} and one zero step.
RESET_OBS = [7.017615028442675e-18, 1.0, 0.02218911424279213, 0.9997537732124329, 0.0, 1.0,
             5.2694482292281464e-05, 0.0, -5.04062045365572e-05, 0.0, 0.0,
             -0.000620649429038167, 0.0, 0.0, 0.0, 0.0]
STEP3_OBS = [0.2136470377445221, 0.9769109487533569, 0.010310765355825424, 0.9999468326568604,
             0.004276523366570473, 0.9999908804893494, 0.2221752256155014,
             -0.062424976378679276, 0.013005387037992477, 0.08850333094596863,
             -0.0012072935933247209, -0.06952674686908722, -0.5473009943962097,
             -0.6276136040687561, -0.6016167402267456, 0.6000000238418579]
STEP3_REWARD, STEP3_MISALIGNMENT = 0.00198591749072674, 0.0007251871123723247
OPTIONS_OBS = [-2.279344016642426e-06, 1.0, 0.022218890488147736, 0.9997531175613403,
               6.253310402826173e-06, 1.0, 1.0950732757919468e-05, 0.00014462498074863106,
               -4.1730709199327976e-05, -2.0848628992098384e-06, 1.151456672232598e-06,
               -0.000511209829710424, -0.3873128890991211, -0.3858075737953186,
               -9.034937647811603e-06, 0.20000000298023224]
OPTIONS_REWARD = 0.4503194390228494


def test_seeded_episode_is_the_same_numbers_as_before_the_checks():
    # The numbers recorded before the validation work (issue 19).  Since the batched pipeline
    # (issue 14) they agree to rounding, not bit for bit: the observation to float32
    # rounding (atol 1e-6 on values of order 1) and the floats to rel 1e-9 (measured: about
    # 3e-13; benchmarks/semantics_check.py --rtol reports the whole set).
    # A fresh env: earlier headings leave JSBSim round-off in a reused one (see the docstring).
    def close(a, b):
        return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0.0, atol=1e-6)

    def same(a, b):
        return a == pytest.approx(b, rel=1e-9, abs=1e-15)

    env = gym.make(ID, duration=1.0).unwrapped
    obs, info = env.reset(seed=0)
    assert close(obs, RESET_OBS) and same(info["misalignment"], 0.03306598047094448)
    for _ in range(3):
        obs, r, _, _, info = env.step(np.array([0.3, -0.2, 1.7], dtype=np.float32))
    assert close(obs, STEP3_OBS)
    assert same(r, STEP3_REWARD) and same(info["misalignment"], STEP3_MISALIGNMENT)
    env.reset(seed=1, options={"heading_rad": 1.0, "misalignment": [0.01, -0.02, 0.015]})
    obs, r, *_ = env.step(np.zeros(3))
    assert close(obs, OPTIONS_OBS) and same(r, OPTIONS_REWARD)
