"""The v1 path of AlignmentBatch (issue 16): what goes from the truth through the master
INS and the link into the navigation filter, checked with a recording stand-in for
:class:`~alignenv.estimation.nav_filter.NavFilterBatch` (the plumbing, not the filter).

The stand-in keeps the fixed API (spec "C"): ``NavFilterBatch(config, C_ms_nominal, n,
lever_arm_m)``, ``reset(slots, C_nm0, v_m0, lat, lon, h)``, ``step(t, dth_s, dv_s,
messages)``, ``attitude``, ``frame_attitude``, ``error_covariance``, ``latency``,
``failed``, ``gyro_frame_*``, ``state``.  Its INS attitude is the last message's attitude
times the nominal mounting, so the errors have a closed form.
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass, replace

import numpy as np
import pytest

from alignenv.nav.rotations import dcm_from_rotvec_batch, rotvec_from_dcm_batch
from alignenv.scenario import ScenarioConfig
from alignenv.scenario.batch import LINK_STREAM, AlignmentBatch, _streams, lipton_beta_ms
from alignenv.sensors import FlexureConfig, LinkConfig, VibrationConfig
from alignenv.sim.autopilot import CommandBatch


@dataclass(frozen=True)
class StubNavFilterConfig:
    states: tuple[str, ...] = ("attitude", "velocity", "mounting", "latency")
    imu_rate_hz: float = 120.0

    @classmethod
    def v1(cls) -> StubNavFilterConfig:
        return cls()


class StubNavFilterBatch:
    log: list = []

    def __init__(self, config, C_ms_nominal, n, lever_arm_m):
        self.config, self.C_ms = config, np.asarray(C_ms_nominal)
        self.n, self.lever_arm = n, np.asarray(lever_arm_m)
        self.attitude = np.tile(np.eye(3), (n, 1, 1))
        self.velocity = np.zeros((n, 3))
        self.failed: list = [None] * n
        self.latency = np.full(n, 0.01)
        self.gyro_frame_estimate = np.zeros((n, 3))
        self.gyro_frame_covariance = np.zeros((n, 3, 3))
        self.calls: list = []

    def reset(self, slots, C_nm0, v_m0, lat, lon, h):
        slots = np.asarray(slots)
        self.calls.append(("reset", slots.copy(), np.array(C_nm0), np.array(v_m0),
                           np.array(lat), np.array(lon), np.array(h)))
        self.attitude[slots] = np.asarray(C_nm0) @ self.C_ms
        self.velocity[slots] = v_m0
        for i in slots.tolist():
            self.failed[i] = None

    def step(self, t, dth_s, dv_s, messages):
        self.calls.append(("step", np.array(t), np.array(dth_s), np.array(dv_s), messages))
        for i in range(self.n):
            c = int(messages.count[i])
            if c:
                self.attitude[i] = messages["attitude"][i, c - 1] @ self.C_ms
        return []

    def frame_attitude(self, frame):
        return self.attitude.copy()

    def error_covariance(self, frame):
        return np.tile(np.eye(3) * 1e-6, (self.n, 1, 1))

    def state(self, block):
        return np.zeros((self.n, 3))


class StubNavFilter:
    _BATCH = StubNavFilterBatch

    @classmethod
    def of_batch(cls, batch):
        view = cls()
        view.batch = batch
        return view


@pytest.fixture
def stub(monkeypatch):
    """The stand-in installed as alignenv.estimation.nav_filter."""
    mod = types.ModuleType("alignenv.estimation.nav_filter")
    mod.NavFilterConfig = StubNavFilterConfig
    mod.NavFilterBatch = StubNavFilterBatch
    mod.NavFilter = StubNavFilter
    monkeypatch.setitem(sys.modules, "alignenv.estimation.nav_filter", mod)
    return mod


def v1_config(**kw) -> ScenarioConfig:
    link = kw.pop("link", LinkConfig.v1())
    return ScenarioConfig(link=link, nav_filter=StubNavFilterConfig(),
                          flexure=FlexureConfig.flexible(),
                          vibration=VibrationConfig.fighter_pylon(), **kw)


def fly(batch, seeds, steps=2, intervals=8):
    batch.reset(list(range(batch.n)), [np.random.default_rng(s) for s in seeds],
                [None] * batch.n, [None] * batch.n)
    cmd = CommandBatch(bank=np.full(batch.n, 0.3), load_factor_offset=np.zeros(batch.n),
                       airspeed_offset=np.zeros(batch.n))
    for _ in range(steps):
        batch.advance(cmd, intervals)
    return batch


# ---------------------------------------------------------------------- config
def test_the_default_is_the_v0_path():
    cfg = ScenarioConfig()
    assert cfg.link == LinkConfig.ideal() and cfg.nav_filter is None and not cfg.is_v1


def test_a_navigation_link_needs_a_nav_filter(stub):
    with pytest.raises(ValueError, match="nav_filter"):
        ScenarioConfig(link=LinkConfig())


def test_an_increments_link_refuses_a_nav_filter_and_latency(stub):
    with pytest.raises(ValueError, match="nav_filter"):
        ScenarioConfig(nav_filter=StubNavFilterConfig())
    with pytest.raises(ValueError, match="link"):
        ScenarioConfig(link=LinkConfig(payload="increments", rate_hz=None,
                                       latency_range_s=(0.01, 0.01), time_tag_jitter_s=0.0))
    with pytest.raises(ValueError, match="link.rate_hz"):
        ScenarioConfig(link=LinkConfig(payload="increments", rate_hz=60.0,
                                       latency_range_s=(0.0, 0.0), time_tag_jitter_s=0.0))


def test_nav_filter_rate_must_be_the_imu_rate(stub):
    with pytest.raises(ValueError, match="nav_filter.imu_rate_hz"):
        ScenarioConfig(link=LinkConfig(), nav_filter=StubNavFilterConfig(imu_rate_hz=100.0))


def test_v0_streams_are_the_first_six_of_v1():
    a = _streams(np.random.default_rng(3))
    b = _streams(np.random.default_rng(3), 7)
    assert len(b) == 7 and LINK_STREAM == 6
    for x, y in zip(a, b[:6], strict=True):
        assert x.bit_generator.state == y.bit_generator.state


# ---------------------------------------------------------------------- wiring
def test_reset_starts_the_slave_ins_from_the_master(stub):
    b = AlignmentBatch(v1_config(), 2)
    b.reset([0, 1], [np.random.default_rng(1), np.random.default_rng(2)], [None] * 2,
            [None] * 2)
    kind, slots, C_nm0, v_m0, lat, lon, h = b.nav.calls[-1]
    assert kind == "reset" and slots.tolist() == [0, 1]
    tb = b.truth
    psi = b.master.psi_m
    np.testing.assert_array_equal(psi, b.master.attitude_error_n)  # psi_m(0) = psi_m0
    np.testing.assert_array_equal(b.master.dv_m, b.master.velocity_error_0)
    assert b.master.error_time.tolist() == [0.0, 0.0]
    np.testing.assert_allclose(C_nm0, dcm_from_rotvec_batch(-psi) @ tb.C_nb[:, 0], atol=1e-15)
    assert v_m0.shape == (2, 3) and lat.shape == lon.shape == h.shape == (2,)
    np.testing.assert_allclose(h, tb.alt[:, 0], atol=5.0)  # the master's position error
    assert b.link is not None and np.all((b.latency >= 0.003) & (b.latency <= 0.02))
    assert b.full_rows and b.time.tolist() == [0.0, 0.0]


def test_step_feeds_sample_times_slave_increments_and_messages(stub):
    b = fly(AlignmentBatch(v1_config(), 2), [1, 2], steps=3)
    steps = [c for c in b.nav.calls if c[0] == "step"]
    assert len(steps) == 3
    k = 8 * b.substeps // b.imu_sub  # IMU samples per call
    for j, (_, t, dth, dv, _msg) in enumerate(steps):
        assert t.shape == (2, k) and dth.shape == dv.shape == (2, k, 3)
        np.testing.assert_allclose(t[0], (j * k + np.arange(k) + 1) / 120.0, atol=1e-12)
        assert np.all(np.isfinite(dth)) and np.all(np.isfinite(dv))
    # 50 Hz messages, each arriving one latency after it was sent, time-tagged
    msgs = [c[4].slot(0) for c in steps]
    send = np.concatenate([m.send_time for m in msgs])
    np.testing.assert_allclose(np.diff(send), 0.02, atol=1e-9)
    recv = np.concatenate([m.receive_time for m in msgs])
    np.testing.assert_allclose(recv - send, b.latency[0], atol=1e-12)
    assert recv[-1] <= b.time[0] + 1e-9
    att = np.concatenate([m["attitude"] for m in msgs])
    assert att.shape[1:] == (3, 3)
    np.testing.assert_allclose(att @ np.swapaxes(att, 1, 2), np.tile(np.eye(3), (len(att), 1, 1)),
                               atol=1e-9)


def test_errors_are_the_slave_ins_errors_in_slave_axes(stub):
    b = fly(AlignmentBatch(v1_config(), 2), [4, 5])
    C_true = b.C_nm_true_now @ b.C_ms_true_now
    C_hat = b.nav.attitude
    e = rotvec_from_dcm_batch(np.swapaxes(C_hat, 1, 2) @ C_true)
    np.testing.assert_allclose(b.error_axes("case"), e, atol=1e-15)
    np.testing.assert_allclose(b.error("case"), np.linalg.norm(e, axis=1), atol=1e-12)
    # the stand-in's INS is the master's (latent) message times the nominal mounting: its
    # error is about the drawn misalignment (1 deg per axis), plus flexure and the master's
    assert np.all(b.error("case") > 1e-3) and np.all(b.error("case") < 0.1)
    np.testing.assert_allclose(b.total_misalignment, b.error("case"))
    np.testing.assert_allclose(b.sigma, np.sqrt(3e-6))
    assert b.sigma_axes.shape == (2, 3) and b.covariance("instrument").shape == (2, 3, 3)
    assert np.all(np.isfinite(b.error("instrument")))
    np.testing.assert_allclose(b.latency_estimate, 0.01)
    assert b.failed == [None, None]
    assert b.misalignment_estimate.shape == (2, 3)


class _Recorder:
    """What the batch's recorder hook is handed per call (the export's recorder records
    the same)."""

    def __init__(self):
        self.master: list = []
        self.truth: list = []

    def start(self):
        self.master, self.truth = [], []

    def add(self, tb, master, slave):
        self.truth.append(tb)
        self.master.append(tuple(np.array(a) for a in master))


def _fly_recorded(cfg, seeds, steps=3, record=True):
    """Fly *seeds* with a recorder on every slot (or none); returns the batch, the
    recorders and the first truth rows."""
    b = AlignmentBatch(cfg, len(seeds))
    recs = [_Recorder() for _ in seeds]
    if record:
        b.recorders = list(recs)
    b.reset(list(range(b.n)), [np.random.default_rng(s) for s in seeds], [None] * b.n,
            [None] * b.n)
    first = b.truth
    cmd = CommandBatch(bank=np.full(b.n, 0.5), load_factor_offset=np.zeros(b.n),
                       airspeed_offset=np.zeros(b.n))
    for _ in range(steps):
        b.advance(cmd, 8)
    return b, recs, first


def test_the_master_errors_are_integrated_along_the_truth(stub):
    """The master's errors: its error model reset from the slot's master stream at the
    first row's attitude and specific force, propagated at every IMU sample time along
    the truth's C_nm and f_n = C_nm f_b (what the scenario must feed it)."""
    from alignenv.sensors import MasterInsBatch

    cfg = v1_config()
    seeds = [4, 5]
    b, recs, first = _fly_recorded(cfg, seeds)
    ref = MasterInsBatch(cfg.master, 2)
    C0, f0 = first.C_nb[:, 0], np.einsum("nij,nj->ni", first.C_nb[:, 0], first.f_b[:, 0])
    ref.reset([0, 1], [_streams(np.random.default_rng(s), 7)[2] for s in seeds], C0, f0)
    clock = 0.0
    for q in range(len(recs[0].truth)):
        C = np.stack([r.truth[q].C_nb for r in recs])
        f = np.einsum("nkij,nkj->nki", C, np.stack([r.truth[q].f_b for r in recs]))
        k = C.shape[1]
        t = clock + np.tile(np.arange(1, k + 1) / 120.0, (2, 1))
        ref.propagate(t, C, f)
        clock += k / 120.0
    np.testing.assert_array_equal(b.master.psi_m, ref.psi_m)
    np.testing.assert_array_equal(b.master.dv_m, ref.dv_m)
    np.testing.assert_allclose(b.master.error_time, b.time, atol=1e-9)
    # in a 0.5 rad bank the heading error moves the velocity error off the level-flight
    # closed form's (f_0 = -g, psi_m0 fixed): the horizontal specific force acts on it
    assert np.all(np.abs(b.master.dv_m - b.master.velocity_error_0).max(axis=1) > 0)


def test_messages_carry_the_master_body_motion_and_a_recorder_changes_nothing(stub):
    """On the sample grid (one message per IMU sample, no latency) a message's rate and
    specific force are the master's measured increments (the recorded ones) extrapolated
    to the sample time, 1.5 x_j - 0.5 x_{j-1}, near the truth; with or without a
    recorder the messages are the same (one code path)."""
    link = LinkConfig(rate_hz=None, latency_range_s=(0.0, 0.0), time_tag_jitter_s=0.0)
    cfg = v1_config(link=link)
    b, recs, _ = _fly_recorded(cfg, [6, 7])
    nb, _, _ = _fly_recorded(cfg, [6, 7], record=False)
    steps = [c for c in b.nav.calls if c[0] == "step"]
    n_steps = [c for c in nb.nav.calls if c[0] == "step"]
    for c, d in zip(steps, n_steps, strict=True):
        for name in ("velocity", "attitude", "rate", "specific_force"):
            np.testing.assert_array_equal(c[4][name], d[4][name])
    dt = 1.0 / 120.0
    for i, rec in enumerate(recs):
        for name, col in (("rate", 0), ("specific_force", 1)):
            x = np.concatenate([m[col] for m in rec.master]) / dt  # the interval means
            want = 1.5 * x - 0.5 * np.concatenate([x[:1], x[:-1]])
            got = np.concatenate([c[4][name][i, :c[4].count[i]] for c in steps])
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        truth_w = np.concatenate([tb.omega_ib_b for tb in rec.truth])
        truth_f = np.concatenate([tb.f_b for tb in rec.truth])
        got_w = np.concatenate([c[4]["rate"][i, :c[4].count[i]] for c in steps])
        got_f = np.concatenate([c[4]["specific_force"][i, :c[4].count[i]] for c in steps])
        # JSBSim's discrete flight: the body turns at the rate of the step's start row
        # over each step, so the gyro sees row j-1's rate over interval j and the
        # extrapolation is near the mean of rows j-1 and j (half a step behind row j:
        # 0.02 rad/s at this roll entry's 5 rad/s^2); the specific force is AB2's
        # (1.5 f_{j-1} - 0.5 f_{j-2} over interval j), extrapolated to row j to first
        # order, with the rows' sample-to-sample roughness (~1 m/s^2 steps in this entry)
        mid = 0.5 * (truth_w[1:] + truth_w[:-1])
        assert np.median(np.abs(got_w[1:] - mid)) < 1e-3
        assert np.abs(got_w[1:] - mid).max() < 0.05
        assert np.median(np.abs(got_f[2:] - truth_f[2:])) < 0.5


def test_a_slot_depends_on_its_seed_only(stub):
    a = fly(AlignmentBatch(v1_config(), 1), [7])
    b = fly(AlignmentBatch(v1_config(), 3), [9, 7, 8])
    np.testing.assert_array_equal(a.error("case")[0], b.error("case")[1])
    np.testing.assert_array_equal(a.latency[0], b.latency[1])
    sa = [c for c in a.nav.calls if c[0] == "step"][-1]
    sb = [c for c in b.nav.calls if c[0] == "step"][-1]
    np.testing.assert_array_equal(sa[2][0], sb[2][1])  # the slave's increments
    np.testing.assert_array_equal(sa[4]["attitude"][0, :sa[4].count[0]],
                                  sb[4]["attitude"][1, :sb[4].count[1]])


def test_v1_draws_leave_the_v0_sensors_unchanged(stub):
    """The slave IMU, mounting and flexure of a v1 slot are those of a v0 slot of the same
    seed (the link draws from its own, seventh stream)."""
    v0 = AlignmentBatch(replace(v1_config(), link=LinkConfig.ideal(), nav_filter=None), 1)
    v1 = AlignmentBatch(v1_config(), 1)
    for b in (v0, v1):
        b.reset([0], [np.random.default_rng(11)], [None], [None])
    np.testing.assert_array_equal(v0.mounting.C_ms_true, v1.mounting.C_ms_true)
    np.testing.assert_array_equal(v0.slave_imu.error_matrix, v1.slave_imu.error_matrix)
    np.testing.assert_array_equal(v0.master.attitude_error_n, v1.master.attitude_error_n)
    np.testing.assert_array_equal(v0.flexure.x, v1.flexure.x)


def test_a_partial_reset_restarts_only_its_slot(stub):
    b = fly(AlignmentBatch(v1_config(), 2), [1, 2])
    t1 = b.time[1]
    b.reset([0], [np.random.default_rng(3)], [None], [None])
    assert b.time[0] == 0.0 and b.time[1] == t1
    cmd = CommandBatch(bank=np.zeros(2), load_factor_offset=np.zeros(2),
                       airspeed_offset=np.zeros(2))
    b.advance(cmd, 8)
    t = [c for c in b.nav.calls if c[0] == "step"][-1][1]
    np.testing.assert_allclose(t[0, 0], 1 / 120.0)
    np.testing.assert_allclose(t[1, 0], t1 + 1 / 120.0)


def test_lipton_reference_is_fed_and_beta_reported(stub):
    cfg = v1_config()
    b = fly(AlignmentBatch(cfg, 1), [3])
    beta = lipton_beta_ms(cfg)
    flex = 2 / 3 * sum(s * s for s in cfg.flexure.sigma)
    assert beta > flex and b.reference.beta_ms == beta
    assert b.reference.n_updates[0] == 2 * 8  # one per autopilot interval
    assert np.isfinite(b.lipton[0]) and b.lipton[0] > 0
    assert lipton_beta_ms(ScenarioConfig()) == 0.0
    # without a latency state the latency adds E L^2 omega^2
    no_lat = replace(cfg, nav_filter=StubNavFilterConfig(states=("attitude", "velocity")))
    lo, hi = cfg.link.latency_range_s
    np.testing.assert_allclose(lipton_beta_ms(no_lat) - beta,
                               (lo * lo + lo * hi + hi * hi) / 3 * 0.25)


def test_alignment_run_is_the_one_slot_view_on_v1(stub):
    from alignenv.scenario import AlignmentRun
    from alignenv.sim.autopilot import Command

    run = AlignmentRun(v1_config())
    run.reset(np.random.default_rng(7))
    run.advance(Command(bank=0.3), 8)
    run.advance(Command(bank=0.3), 8)
    b = fly(AlignmentBatch(v1_config(), 1), [7])
    assert run.filter.batch is run.batch.nav and run.updates == []
    assert run.error("case") == b.error("case")[0]
    assert run.latency == b.latency[0] and run.latency_estimate == 0.01
    assert run.misalignment_error == run.error("case")
    np.testing.assert_array_equal(run.covariance("instrument"), b.covariance("instrument")[0])


def test_with_nav_filter(stub):
    cfg = v1_config().with_nav_filter(states=("attitude", "velocity"))
    assert cfg.nav_filter.states == ("attitude", "velocity")
    with pytest.raises(ValueError, match="nav_filter"):
        ScenarioConfig().with_nav_filter(states=())
