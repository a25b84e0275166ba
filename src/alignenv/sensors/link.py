"""The master's data link: what the master INS sends the slave, at what rate, how late.

In ``TransferAlign-v0`` the filter reads the master's raw IMU increments at every IMU
sample, perfectly synchronised with the slave's.  An operational transfer alignment reads
the master's *navigation solution* (NED velocity, attitude, position, and the body rate
and specific force that aircraft buses carry beside them) over an aircraft data bus at
tens of Hz, a few milliseconds late, with a time tag of finite accuracy (issue 16).  This
module models that path; what the slave does with the messages is the filter's
business.

The model, per slot (episode):

* **Send times.** The link has its own clock, anchored at the slot's first sample ``t0``:
  message k is sent at ``s_k = t0 + k / rate_hz`` (payload ``"navigation"``).  The link
  rate need not divide the IMU rate (50 Hz against 120 Hz does not): the master's
  solution at ``s_k`` is then *interpolated* between the two simulation samples around it
  -- linearly for velocity, position, body rate and specific force, by
  :func:`~alignenv.nav.rotations.slerp_dcm_batch` (constant body rate) for the attitude --
  with an error of at most ``|x''| dt^2 / 8`` (dt the sample interval).  When it divides,
  every send time is a sample and the values are the samples, exactly.
* **Increments** (payload ``"increments"``, v0's "ideal link"): message k carries the sum
  of the ``m = imu_rate_hz / rate_hz`` IMU increments ending at sample ``k m + m - 1``
  and is sent at that sample's time; ``m`` must be an integer.  The :meth:`LinkConfig.ideal`
  preset (m = 1, no latency, no jitter) hands every increment through unchanged.
* **Latency.** One transport latency L per episode, drawn uniformly from
  ``latency_range_s``: message k arrives at ``r_k = s_k + L``, so its value is the
  master's solution at ``r_k - L``.  A message that has not arrived by the end of a
  :meth:`LinkBatch.send` call stays in flight and arrives in a later call.
* **Time tag** (``LinkConfig.time_tag``).  ``"send"``: the receiver's time tag of
  message k is ``s_k + e_k``, the master's validity time as the slave sees it.
  ``"receive"``: the slave stamps each message at its arrival, ``s_k + L + e_k``, and the
  latency L is unknown to it (the filter has to estimate it).  In both, white
  ``e_k ~ N(0, time_tag_jitter_s^2)``.  The true send time is returned beside it (the
  truth).

Randomness, per slot: the Generator passed to the slot's reset gives, in this order, the
latency (one ``uniform``) and the seed of the slot's jitter stream (one ``integers``);
each message draws one standard normal from that stream, in send order.  So a slot's
messages depend on its seed only, and on how the samples are split into calls not at all.
:class:`LinkBatch` holds N slots; :class:`Link` is its N = 1 case.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignenv.batching import SingleView
from alignenv.errors import ConfigError, require
from alignenv.nav.rotations import slerp_dcm_batch

from .imu import slot_indices

Array = NDArray[np.float64]

__all__ = ["FIELDS", "PAYLOADS", "TIME_TAGS", "Link", "LinkBatch", "LinkConfig", "LinkMessages",
           "Messages"]

#: What the master sends: its navigation solution, or v0's raw IMU increments.
PAYLOADS = ("navigation", "increments")
#: The arrays of each payload and the shape of one sample of each.  "navigation":
#: ``velocity`` NED [m/s], ``attitude`` C_nm (master body to NED), ``position`` (any
#: 3-vector: geodetic lat, lon [rad], alt [m] or NED [m], interpolated linearly), ``rate``
#: the master's body rate omega_ib in master axes [rad/s] and ``specific_force`` its
#: specific force in master axes [m/s^2] (an IRS's body rates and accelerations on the
#: bus; both interpolated linearly); "increments": ``dtheta`` [rad] and ``dv`` [m/s] in
#: master axes.
FIELDS: dict[str, dict[str, tuple[int, ...]]] = {
    "navigation": {"velocity": (3,), "attitude": (3, 3), "position": (3,), "rate": (3,),
                   "specific_force": (3,)},
    "increments": {"dtheta": (3,), "dv": (3,)},
}
#: How the slave time-tags a message: the master's send time or its own arrival time.
TIME_TAGS = ("send", "receive")
#: Rates and sample indices closer than this (in samples) to an integer are that integer.
_SNAP = 1e-9
#: Largest latency and time-tag jitter accepted [s].
_MAX_LATENCY_S = 1.0
_MAX_JITTER_S = 0.1


@dataclass(frozen=True)
class LinkConfig:
    """The master-to-slave data link (SI).

    Attributes
    ----------
    payload: ``"navigation"`` (velocity, attitude, position, body rate, specific force) or
        ``"increments"`` (v0's raw IMU increments).
    rate_hz: message rate [Hz] (default 50); ``None`` = one message per IMU sample.  At
        most the IMU rate; for ``"increments"`` a divisor of it; for ``"navigation"`` any
        rate (off the sample grid the solution is interpolated, see the module docstring).
    latency_range_s: ``(low, high)`` of the uniform per-episode transport latency [s]
        (default 3 to 20 ms); ``low == high`` fixes it.
    time_tag_jitter_s: 1-sigma of the white time-tag error of each message [s]
        (default 0.1 ms).
    time_tag: ``"send"`` (default; tag = send time + jitter, the behaviour before v1) or
        ``"receive"`` (tag = arrival time + jitter: the slave stamps the arrival and does not
        know the latency; :meth:`v1`).
    """

    payload: str = "navigation"
    rate_hz: float | None = 50.0
    latency_range_s: tuple[float, float] = (0.003, 0.020)
    time_tag_jitter_s: float = 1e-4
    time_tag: str = "send"

    def __post_init__(self) -> None:
        require(self.payload in PAYLOADS, "payload", self.payload, " | ".join(PAYLOADS))
        r = self.rate_hz
        require(r is None or (isinstance(r, (int, float)) and not isinstance(r, bool)
                              and math.isfinite(r) and r > 0.0),
                "rate_hz", r, "None (every IMU sample) or finite > 0 [Hz]")
        lat = self.latency_range_s
        ok = (isinstance(lat, (tuple, list)) and len(lat) == 2
              and all(isinstance(v, (int, float)) and math.isfinite(v) for v in lat)
              and 0.0 <= lat[0] <= lat[1] <= _MAX_LATENCY_S)
        require(ok, "latency_range_s", lat, f"(low, high) with 0 <= low <= high <= "
                f"{_MAX_LATENCY_S} [s]")
        object.__setattr__(self, "latency_range_s", (float(lat[0]), float(lat[1])))
        j = self.time_tag_jitter_s
        require(isinstance(j, (int, float)) and math.isfinite(j) and 0.0 <= j <= _MAX_JITTER_S,
                "time_tag_jitter_s", j, f"[0, {_MAX_JITTER_S}] [s]")
        require(self.time_tag in TIME_TAGS, "time_tag", self.time_tag, " | ".join(TIME_TAGS))

    @classmethod
    def ideal(cls) -> LinkConfig:
        """v0's path: the raw increments of every IMU sample, no latency, no jitter."""
        return cls(payload="increments", rate_hz=None, latency_range_s=(0.0, 0.0),
                   time_tag_jitter_s=0.0)

    @classmethod
    def v1(cls) -> LinkConfig:
        """``TransferAlign-v1``'s link (issue 16): the navigation solution at 50 Hz, a
        latency of 3 to 20 ms per episode, tagged at arrival (the latency unknown to the
        slave) with 0.1 ms jitter."""
        return cls(payload="navigation", rate_hz=50.0, latency_range_s=(0.003, 0.020),
                   time_tag_jitter_s=1e-4, time_tag="receive")


@dataclass(frozen=True)
class Messages:
    """The messages of one slot that arrived in one call, in send order (M of them).

    Attributes
    ----------
    receive_time: (M,) arrival times ``s + L`` [s].
    time_tag: (M,) the receiver's time tags, ``s + e`` (``time_tag="send"``) or
        ``s + L + e`` (``"receive"``) [s].
    send_time: (M,) the true send times ``s`` [s] (truth: the values are the master's
        solution at these times).
    values: the payload's arrays (:data:`FIELDS`), each (M, ...).
    """

    receive_time: Array
    time_tag: Array
    send_time: Array
    values: dict[str, Array]

    def __len__(self) -> int:
        return int(self.receive_time.shape[0])

    def __getitem__(self, name: str) -> Array:
        return self.values[name]


@dataclass(frozen=True)
class LinkMessages:
    """The messages of N slots that arrived in one :meth:`LinkBatch.send` call, padded.

    Slot i's messages are columns ``0 .. count[i] - 1`` in send order; the rest of the
    M = ``max(count)`` columns are padding (NaN).

    Attributes
    ----------
    count: (N,) number of messages per slot.
    receive_time, time_tag, send_time: (N, M) [s] (see :class:`Messages`).
    values: the payload's arrays, each (N, M, ...).
    """

    count: NDArray[np.intp]
    receive_time: Array
    time_tag: Array
    send_time: Array
    values: dict[str, Array]

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(N, M): True where a column holds a message of its slot."""
        return np.arange(self.receive_time.shape[1]) < self.count[:, None]

    def __getitem__(self, name: str) -> Array:
        return self.values[name]

    def slot(self, i: int) -> Messages:
        """Slot *i*'s messages, unpadded."""
        c = int(self.count[i])
        return Messages(self.receive_time[i, :c], self.time_tag[i, :c], self.send_time[i, :c],
                        {k: v[i, :c] for k, v in self.values.items()})


def _gather(a: Array, idx: NDArray[np.intp]) -> Array:
    """``a[i, idx[i, m], ...]``: columns *idx* (N, M) of *a* (N, K, ...) -> (N, M, ...)."""
    return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)


class LinkBatch:
    """The master-to-slave links of N slots: ``LinkBatch(config, n, imu_rate_hz)``, then
    :meth:`reset` the slots and feed the master's samples to :meth:`send`.

    Parameters
    ----------
    config: the link (:class:`LinkConfig`; None = the defaults).
    n: number of slots.
    imu_rate_hz: the rate of the samples handed to :meth:`send` (the master's IMU and
        navigation rate) [Hz].

    Attributes
    ----------
    latency: (N,) the episode's transport latency L [s].
    in_flight: (N,) messages sent but not yet arrived.
    samples_per_message: IMU samples per message (``imu_rate_hz / rate_hz``; not an
        integer when the link is off the sample grid).
    fields: the payload's array names and sample shapes (:data:`FIELDS`).
    """

    def __init__(self, config: LinkConfig | None, n: int, imu_rate_hz: float = 120.0) -> None:
        self.config = c = LinkConfig() if config is None else config
        require(isinstance(c, LinkConfig), "config", c, "a LinkConfig")
        require(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1,
                "n", n, "an int >= 1")
        require(isinstance(imu_rate_hz, (int, float)) and math.isfinite(imu_rate_hz)
                and imu_rate_hz > 0.0, "imu_rate_hz", imu_rate_hz, "finite > 0 [Hz]")
        self.n = int(n)
        self.imu_rate_hz = float(imu_rate_hz)
        self.dt = 1.0 / self.imu_rate_hz
        rate = self.imu_rate_hz if c.rate_hz is None else float(c.rate_hz)
        require(rate <= self.imu_rate_hz * (1.0 + _SNAP), "rate_hz", c.rate_hz,
                f"at most imu_rate_hz = {self.imu_rate_hz} Hz")
        ratio = self.imu_rate_hz / rate
        if abs(ratio - round(ratio)) < _SNAP:
            ratio = float(round(ratio))
        if c.payload == "increments":
            require(ratio.is_integer(), "rate_hz", c.rate_hz,
                    f"a divisor of imu_rate_hz = {self.imu_rate_hz} Hz for payload "
                    "'increments' (a message sums whole IMU increments)")
        self.rate_hz = rate
        self.samples_per_message = ratio
        self.fields = FIELDS[c.payload]
        # Message k is sent at the (fractional) sample index u_k = k ratio + offset of the
        # slot's samples: an increments message at the last sample it sums.
        self._offset = ratio - 1.0 if c.payload == "increments" else 0.0
        # samples kept from the previous call: the one before an interpolated send time, or
        # the m - 1 increments a message may still need
        self._h = max(1, int(ratio) - 1) if c.payload == "increments" else 1

        self.latency = np.zeros(self.n)
        self._n_samples = np.zeros(self.n, dtype=np.intp)  # samples received since reset
        self._k_next = np.zeros(self.n, dtype=np.intp)  # index of the next message to send
        self._t0 = np.full(self.n, np.nan)  # time of the slot's first sample
        self._hist = {k: np.zeros((self.n, self._h) + s) for k, s in self.fields.items()}
        # in flight: send index u, time tag and values, padded (N, P), count per slot
        self._p_u = np.zeros((self.n, 0))
        self._p_tag = np.zeros((self.n, 0))
        self._p_vals = {k: np.zeros((self.n, 0) + s) for k, s in self.fields.items()}
        self._p_count = np.zeros(self.n, dtype=np.intp)
        self._jitter_rngs: list[np.random.Generator | None] = [None] * self.n
        self._ready = np.zeros(self.n, dtype=bool)

    @property
    def in_flight(self) -> NDArray[np.intp]:
        return self._p_count.copy()

    # ------------------------------------------------------------------ reset
    def reset(self, slots: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """New episodes in *slots*: each slot's latency and jitter stream from its Generator
        in *rngs* only; messages in flight are dropped, the slot's clock restarts at the
        time of the next sample it is sent.  The other slots keep their state."""
        idx = slot_indices(slots, self.n)
        rngs = list(rngs)
        require(len(rngs) == idx.size, "rngs", f"{len(rngs)} Generators",
                f"one per slot ({idx.size})")
        lo, hi = self.config.latency_range_s
        for i, rng in zip(idx, rngs, strict=True):
            require(isinstance(rng, np.random.Generator), "rng", rng,
                    "a numpy.random.Generator")
            self.latency[i] = rng.uniform(lo, hi)
            self._jitter_rngs[i] = np.random.Generator(np.random.PCG64(rng.integers(0, 2**63)))
        self._n_samples[idx] = 0
        self._k_next[idx] = 0
        self._t0[idx] = np.nan
        self._p_count[idx] = 0
        self._ready[idx] = True

    # ------------------------------------------------------------------- send
    def send(self, t: Array, **arrays: Array) -> LinkMessages:
        """Feed the master's next K samples of every slot; return the messages that have
        arrived by the last of them.

        Parameters
        ----------
        t: (N,) time of each slot's first sample in this call [s] (the samples are
            ``1 / imu_rate_hz`` apart).  The first call after a slot's reset sets its clock;
            later calls must continue it (the samples are a contiguous stream).
        arrays: the payload's arrays (:data:`FIELDS`, by name), each (N, K, ...): the
            master's solution at the sample times (``"navigation"``) or its increments
            over the intervals ending there (``"increments"``).

        Messages sent in this call or before that arrive after the last sample
        (``s + L > t_last``) stay in flight for the next call.
        """
        if not self._ready.all():
            require(False, "slots", list(np.flatnonzero(~self._ready)), "reset before send")
        x, k = self._check(t, arrays)
        n_before = self._n_samples.copy()
        fresh = n_before == 0
        self._t0[fresh] = np.asarray(t, dtype=float).reshape(self.n)[fresh]
        last = n_before + k - 1  # sample index of each slot's last sample in this call

        # the messages whose send time falls on or before the last sample
        k_last = np.floor((last - self._offset) / self.samples_per_message + _SNAP).astype(
            np.intp)
        count = np.maximum(k_last - self._k_next + 1, 0) if k else np.zeros(self.n, np.intp)
        m_new = int(count.max())
        col = np.arange(m_new)
        valid = col < count[:, None]
        u = np.asarray((self._k_next[:, None] + col) * self.samples_per_message + self._offset,
                       dtype=np.float64)
        u = np.where(np.abs(u - np.rint(u)) < _SNAP, np.rint(u), u)  # (N, M) send index
        xs = {name: np.concatenate([self._hist[name], a], axis=1) for name, a in x.items()}
        vals = self._values(xs, u, valid, n_before)
        tag = self._t0[:, None] + u * self.dt + self._jitter(count, m_new)
        if self.config.time_tag == "receive":  # stamped at arrival: s + L + e
            tag = tag + self.latency[:, None]
        self._k_next += count
        self._n_samples += k
        self._hist = {name: a[:, -self._h:].copy() for name, a in xs.items()}  # for the next call

        # in flight + new, compacted to the front in send order; arrived = a prefix
        # (one latency per slot), which leaves
        total = self._p_count + count
        ok = np.concatenate([np.arange(self._p_u.shape[1]) < self._p_count[:, None], valid], 1)
        order = np.argsort(~ok, axis=1, kind="stable")
        u_all = np.take_along_axis(np.concatenate([self._p_u, u], 1), order, 1)
        tag_all = np.take_along_axis(np.concatenate([self._p_tag, tag], 1), order, 1)
        v_all = {name: _gather(np.concatenate([self._p_vals[name], v], 1), order)
                 for name, v in vals.items()}
        arrival = u_all + (self.latency * self.imu_rate_hz)[:, None]  # in sample indices
        n_arrived = ((arrival <= last[:, None] + _SNAP)
                     & (np.arange(u_all.shape[1]) < total[:, None])).sum(axis=1)
        out = self._take(u_all, tag_all, v_all, np.zeros(self.n, np.intp), n_arrived)
        rest = self._take(u_all, tag_all, v_all, n_arrived, total - n_arrived)
        self._p_u, self._p_tag, self._p_vals, self._p_count = rest
        u_out, tag_out, v_out, c_out = out
        send_time = self._t0[:, None] + u_out * self.dt
        return LinkMessages(count=c_out, receive_time=send_time + self.latency[:, None],
                            time_tag=tag_out, send_time=send_time, values=v_out)

    def _check(self, t: Array, arrays: dict[str, Array]) -> tuple[dict[str, Array], int]:
        """The payload's arrays, checked, and K; *t* checked against each slot's clock."""
        require(set(arrays) == set(self.fields), "arrays", sorted(arrays),
                f"exactly {sorted(self.fields)} for payload {self.config.payload!r}")
        x = {name: np.asarray(arrays[name], dtype=float) for name in self.fields}
        k = next(iter(x.values())).shape[1] if next(iter(x.values())).ndim >= 2 else -1
        for name, shape in self.fields.items():
            require(x[name].shape == (self.n, k) + shape, f"{name}.shape", x[name].shape,
                    f"({self.n}, K) + {shape} with one K for every array")
        t = np.asarray(t, dtype=float)
        require(t.shape in ((self.n,), ()) and bool(np.all(np.isfinite(t))), "t", t,
                f"({self.n},) finite times of each slot's first sample [s]")
        t = t.reshape(-1) * np.ones(self.n)
        going = self._n_samples > 0
        expected = self._t0 + self._n_samples * self.dt
        off = going & (np.abs(t - expected) > 1e-3 * self.dt)
        if off.any():
            i = int(np.flatnonzero(off)[0])
            require(False, f"t[{i}]", float(t[i]), f"the time of slot {i}'s next sample, "
                    f"{float(expected[i])!r} s (contiguous samples)")
        return x, k

    def _values(self, xs: dict[str, Array], u: Array, valid: NDArray[np.bool_],
                n_before: NDArray[np.intp]) -> dict[str, Array]:
        """The payload's values (N, M, ...) at the send indices *u* (N, M) from the kept
        history followed by this call's samples, *xs* (N, h + K, ...) (padding columns read
        a valid sample)."""
        h = self._h
        width = next(iter(xs.values())).shape[1]
        j = np.floor(u).astype(np.intp)
        local = np.where(valid, j - (n_before[:, None] - h), width - 1)  # index into xs
        if self.config.payload == "increments":
            # the sum of the m increments ending at sample u (u is on the grid)
            m = int(self.samples_per_message)
            window = np.clip(local[..., None] - np.arange(m)[::-1], 0, width - 1)
            n_, mm = local.shape
            return {name: _gather(a, window.reshape(n_, mm * m)).reshape(
                (n_, mm, m) + a.shape[2:]).sum(axis=2) for name, a in xs.items()}
        w = np.where(valid, u - j, 0.0)
        nxt = np.minimum(local + 1, width - 1)
        out = {}
        for name, a in xs.items():
            a0, a1 = _gather(a, local), _gather(a, nxt)
            if name == "attitude":  # slerp at constant body rate; exact at w = 0
                out[name] = np.where((w > 0.0)[..., None, None],
                                     slerp_dcm_batch(a0, a1, w), a0)
            else:  # linear; exact at w = 0
                out[name] = a0 + w.reshape(w.shape + (1,) * (a.ndim - 2)) * (a1 - a0)
        return out

    def _jitter(self, count: NDArray[np.intp], m: int) -> Array:
        """Time-tag errors (N, M): ``count[i]`` draws from slot i's stream, zero padding."""
        e = np.zeros((self.n, m))
        sigma = self.config.time_tag_jitter_s
        if sigma > 0.0:
            for i in np.flatnonzero(count):
                e[i, :count[i]] = sigma * self._jitter_rngs[i].standard_normal(  # type: ignore[union-attr]
                    int(count[i]))
        return e

    def _take(self, u: Array, tag: Array, vals: dict[str, Array], start: NDArray[np.intp],
              count: NDArray[np.intp]) -> tuple[Array, Array, dict[str, Array],
                                                 NDArray[np.intp]]:
        """Columns ``start[i] .. start[i] + count[i] - 1`` of each slot, moved to the front
        and padded with NaN to ``max(count)`` columns."""
        m = int(count.max()) if count.size else 0
        col = np.arange(m)
        keep = col < count[:, None]
        idx = np.minimum(start[:, None] + col, max(u.shape[1] - 1, 0))

        def pick(a: Array) -> Array:
            b = _gather(a, idx) if a.shape[1] else np.zeros((self.n, m) + a.shape[2:])
            return np.where(keep.reshape(keep.shape + (1,) * (a.ndim - 2)), b, np.nan)

        return pick(u), pick(tag), {k: pick(v) for k, v in vals.items()}, count.astype(np.intp)


class Link(SingleView):
    """The master-to-slave link of one episode: ``Link(config, rng, imu_rate_hz)``;
    :meth:`reset` redraws.  The N = 1 case of :class:`LinkBatch`.

    Attributes
    ----------
    latency: the episode's transport latency [s].
    in_flight: messages sent but not yet arrived.
    batch: the :class:`LinkBatch` of one slot that holds the state.
    """

    _BATCH = LinkBatch

    def __init__(self, config: LinkConfig | None, rng: np.random.Generator,
                 imu_rate_hz: float = 120.0) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} is invalid; allowed: a numpy.random.Generator")
        self._attach(LinkBatch(config, 1, imu_rate_hz))
        self.reset(rng)

    def _attach(self, batch: LinkBatch) -> None:
        self.batch = batch
        self.config = batch.config

    def reset(self, rng: np.random.Generator) -> None:
        """A new episode: latency and jitter stream from *rng*, nothing in flight."""
        self.batch.reset([0], [rng])

    @property
    def latency(self) -> float:
        return float(self.batch.latency[0])

    @property
    def in_flight(self) -> int:
        return int(self.batch.in_flight[0])

    def send(self, t: float, **arrays: Array) -> Messages:
        """Feed the master's next K samples (each array (K, ...)), the first at time *t*;
        return the messages that have arrived by the last (:meth:`LinkBatch.send`)."""
        batch = self.batch.send(np.array([t], dtype=float),
                                **{k: np.asarray(v, dtype=float)[None] for k, v in arrays.items()})
        return batch.slot(0)
