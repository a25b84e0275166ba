"""LinkBatch / Link: the master's data path (issue 16, Deliver 1).

A slot's messages depend on its seed only (N = 1, 3, shuffled slots; resets of other slots);
the ideal preset is v0's path; a navigation message carries the master's body rate and
specific force beside its velocity, attitude and position; a known latency delays the
master's solution by exactly that latency; messages come at the configured rate; the
time-tag jitter has the configured sigma; how the samples are split into calls does not
matter; bad configurations raise one-line errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignenv.errors import ConfigError
from alignenv.nav.rotations import dcm_from_rotvec_batch, rotvec_from_dcm_batch
from alignenv.sensors import Link, LinkBatch, LinkConfig, LinkMessages, Messages
from alignenv.sensors.link import FIELDS

IMU_HZ = 120.0
DT = 1.0 / IMU_HZ
#: call lengths: the env's 24-sample step, single samples, a long one, odd ones
SPLITS = (24, 1, 1, 7, 60, 24, 3, 13, 24)
#: the reference signals: ramp + sine (velocity, position) and a sine roll (attitude)
OMEGA, AMP = 2.0 * math.pi * 0.5, 0.35  # a 20 deg, 0.5 Hz wing rock


def _signal(t: np.ndarray) -> dict[str, np.ndarray]:
    """Master solution at times *t* (...): velocity/position ramps and sines, a roll sine,
    its roll rate and a specific force of the rock (a ramp and a sine)."""
    v = np.stack([200.0 + 0.5 * t, 3.0 * np.sin(OMEGA * t), -1.0 + 0.1 * t], axis=-1)
    p = np.stack([0.7 + 1e-5 * t, -1.2 + 2e-5 * t, 3000.0 + 5.0 * np.sin(OMEGA * t)], axis=-1)
    roll = AMP * np.sin(OMEGA * t)
    C = dcm_from_rotvec_batch(np.stack([roll, 0.0 * t, 0.0 * t], axis=-1))
    w = np.stack([AMP * OMEGA * np.cos(OMEGA * t), 0.01 + 0.0 * t, 0.002 * t], axis=-1)
    f = np.stack([0.3 + 0.05 * t, 2.0 * np.sin(OMEGA * t), -9.8 + 0.0 * t], axis=-1)
    return {"velocity": v, "attitude": C, "position": p, "rate": w, "specific_force": f}


def _nav_stream(n: int, k_total: int, t0: np.ndarray) -> dict[str, np.ndarray]:
    t = t0[:, None] + np.arange(k_total) * DT
    return _signal(t)


def _increments(n: int, k_total: int, seed: int = 5) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"dtheta": rng.standard_normal((n, k_total, 3)) * 1e-3,
            "dv": rng.standard_normal((n, k_total, 3)) * 0.1}


def _run(batch: LinkBatch, t0: np.ndarray, data: dict[str, np.ndarray],
         splits: tuple[int, ...]) -> list[Messages]:
    """Feed *data* (N, K_total, ...) in calls of *splits* lengths; every slot's messages,
    concatenated over the calls."""
    out: list[list[Messages]] = [[] for _ in range(batch.n)]
    start = 0
    for k in splits:
        msgs = batch.send(t0 + start * DT, **{name: a[:, start:start + k]
                                              for name, a in data.items()})
        assert isinstance(msgs, LinkMessages)
        for i in range(batch.n):
            out[i].append(msgs.slot(i))
        start += k
    return [_concat(m) for m in out]


def _concat(ms: list[Messages]) -> Messages:
    return Messages(np.concatenate([m.receive_time for m in ms]),
                    np.concatenate([m.time_tag for m in ms]),
                    np.concatenate([m.send_time for m in ms]),
                    {k: np.concatenate([m.values[k] for m in ms]) for k in ms[0].values})


def _same(a: Messages, b: Messages, rtol: float = 0.0, atol: float = 0.0) -> None:
    assert len(a) == len(b)
    for x, y in ((a.receive_time, b.receive_time), (a.time_tag, b.time_tag),
                 (a.send_time, b.send_time), *((a[k], b[k]) for k in a.values)):
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol)


# --------------------------------------------------------------- batching
@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("payload", ["navigation", "increments"])
def test_slot_equals_the_single_link_of_its_seed(n: int, payload: str) -> None:
    cfg = LinkConfig(payload=payload, rate_hz=50.0 if payload == "navigation" else 40.0)
    seeds = np.random.default_rng(n).permutation(np.arange(20, 20 + n))  # shuffled slots
    t0 = np.linspace(0.0, 3.0, n)  # each slot on its own clock
    k_total = sum(SPLITS)
    data = (_nav_stream(n, k_total, t0) if payload == "navigation"
            else _increments(n, k_total))
    batch = LinkBatch(cfg, n, IMU_HZ)
    batch.reset(range(n), [np.random.default_rng(int(s)) for s in seeds])
    got = _run(batch, t0, data, SPLITS)
    for i, s in enumerate(seeds):
        link = Link(cfg, np.random.default_rng(int(s)), IMU_HZ)
        assert link.latency == batch.latency[i]
        single = []
        start = 0
        for k in SPLITS:
            single.append(link.send(float(t0[i]) + start * DT,
                                    **{name: a[i, start:start + k] for name, a in data.items()}))
            start += k
        _same(got[i], _concat(single), rtol=1e-13, atol=1e-15)
        assert len(got[i]) > 0


def test_resetting_one_slot_leaves_the_others_alone() -> None:
    cfg = LinkConfig(time_tag_jitter_s=1e-3)
    n, k_total = 3, sum(SPLITS)
    t0 = np.zeros(n)
    data = _nav_stream(n, k_total, t0)
    a, b = LinkBatch(cfg, n, IMU_HZ), LinkBatch(cfg, n, IMU_HZ)
    for x in (a, b):
        x.reset([2, 0, 1], [np.random.default_rng(s) for s in (1, 2, 3)])
    half = 40
    for x in (a, b):
        x.send(t0, **{k: v[:, :half] for k, v in data.items()})
    b.reset([1], [np.random.default_rng(99)])  # a new episode in slot 1 only
    t1 = t0 + half * DT
    ma = a.send(t1, **{k: v[:, half:] for k, v in data.items()})
    mb = b.send(np.array([t1[0], 0.0, t1[2]]),  # slot 1's clock restarts
                **{k: v[:, half:] for k, v in data.items()})
    for i in (0, 2):
        _same(ma.slot(i), mb.slot(i))
    fresh = Link(cfg, np.random.default_rng(99), IMU_HZ)
    _same(mb.slot(1), fresh.send(0.0, **{k: v[1, half:] for k, v in data.items()}))


def test_navigation_fields() -> None:
    """A navigation message carries the master's velocity, attitude, position, body rate
    and specific force (master axes); an increments message its increments."""
    assert FIELDS["navigation"] == {"velocity": (3,), "attitude": (3, 3), "position": (3,),
                                    "rate": (3,), "specific_force": (3,)}
    assert FIELDS["increments"] == {"dtheta": (3,), "dv": (3,)}
    batch = LinkBatch(LinkConfig(rate_hz=None, latency_range_s=(0.0, 0.0),
                                 time_tag_jitter_s=0.0), 2, IMU_HZ)
    batch.reset([0, 1], [np.random.default_rng(s) for s in (1, 2)])
    data = _nav_stream(2, 24, np.zeros(2))
    msgs = batch.send(np.zeros(2), **data)  # on the grid: the samples, exactly
    for name in ("rate", "specific_force"):
        assert msgs[name].shape == (2, 24, 3)
        assert np.array_equal(msgs[name], data[name])


# ------------------------------------------------------------ ideal preset
def test_ideal_preset_passes_every_increment_through_unchanged() -> None:
    n, k_total = 3, sum(SPLITS)
    data = _increments(n, k_total)
    batch = LinkBatch(LinkConfig.ideal(), n, IMU_HZ)
    batch.reset(range(n), [np.random.default_rng(s) for s in range(n)])
    assert np.all(batch.latency == 0.0)
    start = 0
    for k in SPLITS:
        msgs = batch.send(np.full(n, start * DT), **{name: a[:, start:start + k]
                                                     for name, a in data.items()})
        assert np.all(msgs.count == k) and np.all(batch.in_flight == 0)
        for name, a in data.items():  # bit for bit, at every sample, in this call
            assert np.array_equal(msgs[name], a[:, start:start + k])
        want_t = np.broadcast_to(start * DT + np.arange(k) * DT, (n, k))
        np.testing.assert_allclose(msgs.send_time, want_t, rtol=0, atol=1e-12)
        assert np.array_equal(msgs.receive_time, msgs.send_time)
        assert np.array_equal(msgs.time_tag, msgs.send_time)
        start += k


def test_increments_at_a_lower_rate_are_the_sums_of_whole_intervals() -> None:
    m = 3
    cfg = LinkConfig(payload="increments", rate_hz=IMU_HZ / m, latency_range_s=(0.0, 0.0))
    data = _increments(1, sum(SPLITS))
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(0)])
    got = _run(batch, np.zeros(1), data, SPLITS)[0]
    whole = (sum(SPLITS) // m) * m
    for name, a in data.items():
        want = a[0, :whole].reshape(-1, m, 3).sum(axis=1)
        np.testing.assert_allclose(got[name], want, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(got.send_time, (np.arange(len(got)) * m + m - 1) * DT, atol=1e-12)


# ---------------------------------------------------------------- latency
@pytest.mark.parametrize("latency", [0.0, 0.005, 0.0125, 0.020, 0.1])
def test_a_known_latency_delays_the_solution_by_exactly_that(latency: float) -> None:
    cfg = LinkConfig(latency_range_s=(latency, latency), time_tag_jitter_s=0.0)
    t0 = np.array([0.3])
    k_total = sum(SPLITS)
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(0)])
    assert batch.latency[0] == latency
    got = _run(batch, t0, _nav_stream(1, k_total, t0), SPLITS)[0]
    t_last = t0[0] + (k_total - 1) * DT
    # every message sent by t_last - L has arrived, none later; each at s + L
    assert np.all(got.receive_time <= t_last + 1e-12)
    n_sent = math.floor((t_last - t0[0]) * 50.0 + 1e-9) + 1
    assert len(got) + batch.in_flight[0] == n_sent
    assert len(got) == math.floor((t_last - latency - t0[0]) * 50.0 + 1e-9) + 1
    np.testing.assert_allclose(got.receive_time - got.send_time, latency, atol=1e-12)
    want = _signal(got.receive_time - latency)
    # linear interpolation error <= |x''| dt^2 / 8 (ramps: exact; sines: A omega^2 dt^2 / 8)
    tol_v = 3.0 * OMEGA**2 * DT**2 / 8 + 1e-9
    tol_p = 5.0 * OMEGA**2 * DT**2 / 8 + 1e-9
    np.testing.assert_allclose(got["velocity"], want["velocity"], rtol=0, atol=tol_v)
    np.testing.assert_allclose(got["position"], want["position"], rtol=0, atol=tol_p)
    # the body rate and specific force: linear, like the velocity
    tol_w = AMP * OMEGA**3 * DT**2 / 8 + 1e-9
    tol_f = 2.0 * OMEGA**2 * DT**2 / 8 + 1e-9
    np.testing.assert_allclose(got["rate"], want["rate"], rtol=0, atol=tol_w)
    np.testing.assert_allclose(got["specific_force"], want["specific_force"], rtol=0,
                               atol=tol_f)
    # slerp about a fixed axis interpolates the angle linearly: same bound on the roll
    err = rotvec_from_dcm_batch(np.swapaxes(want["attitude"], -1, -2) @ got["attitude"])
    assert np.abs(err).max() <= AMP * OMEGA**2 * DT**2 / 8 + 1e-12
    # and the error is of that order, not zero: the solution really is interpolated
    assert np.abs(got["velocity"][:, 1] - want["velocity"][:, 1]).max() > 1e-7


def test_latency_is_drawn_uniformly_from_its_range() -> None:
    lo, hi = 0.003, 0.020
    batch = LinkBatch(LinkConfig(latency_range_s=(lo, hi)), 400, IMU_HZ)
    batch.reset(range(400), [np.random.default_rng(s) for s in range(400)])
    L = batch.latency
    assert np.all((L >= lo) & (L <= hi))
    # mean of U(lo, hi) within 4 standard errors
    se = (hi - lo) / math.sqrt(12.0 * L.size)
    assert abs(L.mean() - 0.5 * (lo + hi)) < 4.0 * se


# ------------------------------------------------------------------- rate
@pytest.mark.parametrize("rate", [50.0, 60.0, 10.0, 120.0, 37.0])
def test_messages_arrive_at_the_configured_rate(rate: float) -> None:
    cfg = LinkConfig(rate_hz=rate, time_tag_jitter_s=0.0)
    t0 = np.array([1.0])
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(3)])
    got = _run(batch, t0, _nav_stream(1, sum(SPLITS), t0), SPLITS)[0]
    np.testing.assert_allclose(np.diff(got.receive_time), 1.0 / rate, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.send_time, t0[0] + np.arange(len(got)) / rate, atol=1e-12)


# ----------------------------------------------------------------- jitter
def test_time_tag_jitter_has_the_configured_sigma() -> None:
    sigma = 2e-3
    cfg = LinkConfig(time_tag_jitter_s=sigma)
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(11)])
    k_total = 12000  # 100 s: ~5000 messages
    t0 = np.zeros(1)
    got = _run(batch, t0, _nav_stream(1, k_total, t0), (k_total,))[0]
    e = got.time_tag - got.send_time
    n = e.size
    assert n > 4900
    # sample std: relative standard error 1 / sqrt(2 (n - 1)); mean: sigma / sqrt(n)
    assert abs(e.std(ddof=1) / sigma - 1.0) < 4.0 / math.sqrt(2.0 * (n - 1))
    assert abs(e.mean()) < 4.0 * sigma / math.sqrt(n)
    # the receive time carries no jitter
    np.testing.assert_allclose(np.diff(got.receive_time), 1.0 / 50.0, atol=1e-12)


# --------------------------------------------------------------- time tag
def test_default_time_tag_is_the_send_time_and_ideal_keeps_it() -> None:
    assert LinkConfig().time_tag == "send" and LinkConfig.ideal().time_tag == "send"


@pytest.mark.parametrize("payload", ["navigation", "increments"])
def test_receive_tags_are_the_send_tags_shifted_by_the_latency(payload: str) -> None:
    """Same seed, same messages: ``tag_receive = tag_send + L`` (the same jitter draws),
    so ``tag - receive_time`` is the jitter alone; without jitter tag == arrival."""
    n, k_total = 2, sum(SPLITS)
    t0 = np.array([0.0, 0.3])
    data = _nav_stream(n, k_total, t0) if payload == "navigation" else _increments(n, k_total)
    rate = 50.0 if payload == "navigation" else 30.0
    runs = {}
    for tag, jitter in (("send", 1e-3), ("receive", 1e-3), ("receive", 0.0)):
        cfg = LinkConfig(payload=payload, rate_hz=rate, latency_range_s=(0.003, 0.020),
                         time_tag_jitter_s=jitter, time_tag=tag)
        batch = LinkBatch(cfg, n, IMU_HZ)
        batch.reset([0, 1], [np.random.default_rng(s) for s in (21, 22)])
        runs[tag, jitter] = (_run(batch, t0, data, SPLITS), batch.latency.copy())
    (send, lat), (recv, lat_r), (exact, _) = (runs["send", 1e-3], runs["receive", 1e-3],
                                             runs["receive", 0.0])
    np.testing.assert_array_equal(lat, lat_r)
    for i in range(n):
        assert len(send[i]) > 30
        np.testing.assert_array_equal(recv[i].send_time, send[i].send_time)
        np.testing.assert_array_equal(recv[i].receive_time, send[i].receive_time)
        for k in send[i].values:
            np.testing.assert_array_equal(recv[i][k], send[i][k])
        np.testing.assert_allclose(recv[i].time_tag, send[i].time_tag + lat[i], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(recv[i].time_tag - recv[i].receive_time,
                                   send[i].time_tag - send[i].send_time, rtol=0, atol=1e-12)
        np.testing.assert_allclose(exact[i].time_tag, exact[i].receive_time, rtol=0,
                                   atol=1e-12)


def test_v1_preset() -> None:
    cfg = LinkConfig.v1()
    assert (cfg.payload, cfg.rate_hz, cfg.latency_range_s, cfg.time_tag,
            cfg.time_tag_jitter_s) == ("navigation", 50.0, (0.003, 0.020), "receive", 1e-4)
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(4)])
    t0 = np.zeros(1)
    got = _run(batch, t0, _nav_stream(1, 240, t0), (240,))[0]  # 2 s: ~100 messages
    e = got.time_tag - got.receive_time
    assert len(got) >= 99 and np.abs(e).max() < 6e-4  # only the 0.1 ms jitter
    assert np.all(got.time_tag - got.send_time > 0.003 - 6e-4)


# ------------------------------------------------------------------ calls
@pytest.mark.parametrize("payload", ["navigation", "increments"])
def test_splitting_the_input_into_calls_gives_the_same_messages(payload: str) -> None:
    cfg = LinkConfig(payload=payload, rate_hz=50.0 if payload == "navigation" else 30.0,
                     latency_range_s=(0.015, 0.040), time_tag_jitter_s=1e-3)
    n, k_total = 2, sum(SPLITS)
    t0 = np.array([0.0, 0.25])
    data = _nav_stream(n, k_total, t0) if payload == "navigation" else _increments(n, k_total)
    runs = []
    for splits in (SPLITS, (k_total,), tuple([1] * k_total), (0, 50, 0, k_total - 50)):
        batch = LinkBatch(cfg, n, IMU_HZ)
        batch.reset([0, 1], [np.random.default_rng(s) for s in (7, 8)])
        runs.append((_run(batch, t0, data, splits), batch.in_flight))
    for msgs, in_flight in runs[1:]:
        assert np.array_equal(in_flight, runs[0][1])
        for i in range(n):
            _same(msgs[i], runs[0][0][i])


def test_messages_in_flight_carry_over_between_calls() -> None:
    cfg = LinkConfig(latency_range_s=(0.05, 0.05), time_tag_jitter_s=0.0)  # 2.5 messages
    batch = LinkBatch(cfg, 1, IMU_HZ)
    batch.reset([0], [np.random.default_rng(0)])
    t0 = np.zeros(1)
    data = _nav_stream(1, 24, t0)
    first = batch.send(t0, **data)
    # the last sample is at 23/120 = 0.1917 s: sent at 0.16 and 0.18 s, still in flight
    assert batch.in_flight[0] == 2 and first.count[0] == 8
    later = batch.send(t0 + 24 * DT, **_nav_stream(1, 24, t0 + 24 * DT))
    assert later.slot(0).send_time[:2] == pytest.approx([0.16, 0.18], abs=1e-12)
    assert later.slot(0).receive_time[:2] == pytest.approx([0.21, 0.23], abs=1e-12)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_a_non_finite_sample_stays_in_its_slot() -> None:
    cfg = LinkConfig()
    n, k_total = 2, 48
    t0 = np.zeros(n)
    data = _nav_stream(n, k_total, t0)
    bad = {k: v.copy() for k, v in data.items()}
    bad["velocity"][0, 10] = np.nan
    bad["attitude"][0, 20] = np.inf
    runs = []
    for d in (data, bad):
        batch = LinkBatch(cfg, n, IMU_HZ)
        batch.reset([0, 1], [np.random.default_rng(s) for s in (1, 2)])
        runs.append(_run(batch, t0, d, (24, 24)))
    _same(runs[0][1], runs[1][1])
    assert np.isnan(runs[1][0]["velocity"]).any()


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("kwargs, field", [
    ({"payload": "raw"}, "payload"),
    ({"rate_hz": 0.0}, "rate_hz"),
    ({"rate_hz": float("nan")}, "rate_hz"),
    ({"latency_range_s": (0.02, 0.01)}, "latency_range_s"),
    ({"latency_range_s": (-0.001, 0.01)}, "latency_range_s"),
    ({"latency_range_s": (0.01,)}, "latency_range_s"),
    ({"latency_range_s": (0.0, 2.0)}, "latency_range_s"),
    ({"time_tag_jitter_s": -1e-3}, "time_tag_jitter_s"),
    ({"time_tag": "arrival"}, "time_tag"),
    ({"time_tag": None}, "time_tag"),
])
def test_bad_configs_raise_one_line_errors(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as info:
        LinkConfig(**kwargs)
    msg = str(info.value)
    assert msg.startswith(f"{field}=") and "allowed:" in msg and "\n" not in msg


def test_bad_link_batches_and_inputs_raise_one_line_errors() -> None:
    cases = [
        (lambda: LinkBatch(LinkConfig(rate_hz=200.0), 1, IMU_HZ), "rate_hz="),
        (lambda: LinkBatch(LinkConfig(payload="increments", rate_hz=50.0), 1, IMU_HZ),
         "rate_hz="),
        (lambda: LinkBatch(LinkConfig(), 0, IMU_HZ), "n="),
        (lambda: LinkBatch(LinkConfig(), 1, -1.0), "imu_rate_hz="),
        (lambda: Link(LinkConfig(), None), "rng="),  # type: ignore[arg-type]
    ]
    link = LinkBatch(LinkConfig(), 2, IMU_HZ)
    data = _nav_stream(2, 5, np.zeros(2))
    cases += [
        (lambda: link.send(np.zeros(2), **data), "slots="),  # not reset
    ]
    for make, prefix in cases:
        with pytest.raises(ConfigError) as info:
            make()
        assert str(info.value).startswith(prefix) and "\n" not in str(info.value)
    link.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    bad = [
        (lambda: link.send(np.zeros(2), velocity=data["velocity"]), "arrays="),
        (lambda: link.send(np.zeros(2), **{k: v for k, v in data.items() if k != "rate"}),
         "arrays="),
        (lambda: link.send(np.zeros(2), **{**data, "rate": data["rate"][..., :2]}),
         "rate.shape="),
        (lambda: link.send(np.zeros(2), **{**data, "attitude": data["attitude"][:, :3]}),
         "attitude.shape="),
    ]
    for make, prefix in bad:
        with pytest.raises(ConfigError) as info:
            make()
        assert str(info.value).startswith(prefix) and "\n" not in str(info.value)
    link.send(np.zeros(2), **data)
    with pytest.raises(ConfigError, match=r"^t\[0\]="):  # a gap in slot 0's samples
        link.send(np.array([1.0, 5 * DT]), **data)
