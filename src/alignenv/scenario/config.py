"""What defines the world of one alignment: the truth side of a scenario (no gymnasium).

:class:`ScenarioConfig` gathers the configurations of the simulation, the sensors and
the filter; :class:`~alignenv.scenario.run.AlignmentRun` builds them into one run.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from alignenv.errors import require
from alignenv.estimation.filter import FilterConfig
from alignenv.sensors import (
    FlexureConfig,
    ImuErrorModel,
    MasterInsConfig,
    MountingConfig,
    VibrationConfig,
    tactical,
)
from alignenv.sensors.link import LinkConfig
from alignenv.sim.aircraft import AircraftConfig
from alignenv.sim.autopilot import AutopilotConfig

if TYPE_CHECKING:
    from alignenv.estimation.nav_filter import NavFilterConfig


#: The smallest message noise of the information bound's R [m/s, rad]: the truth's
#: attitude messages carry no white noise, and R must stay positive.
BOUND_NOISE_FLOOR = 1e-6


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything that defines the world of an alignment (truth side).

    Attributes
    ----------
    aircraft, autopilot:
        Flight simulation (``autopilot=None``: the aircraft's defaults).
    imu_rate_hz:
        Both IMUs' rate [Hz]; must divide the simulation rate.
    slave:
        True error model of the slave IMU (default tactical grade).
    master:
        Master INS (memory error, navigation-grade IMU by default).
    mounting:
        Nominal mounting, misalignment distribution and lever arm.
    flexure:
        Wing flexure truth (default: quasi-static droop of ~1 mrad/g about roll).
    vibration:
        Structural vibration modes at the slave station (default off:
        :meth:`~alignenv.sensors.VibrationConfig.off`; docs/sensors.md).
    filter:
        What the v0 estimator assumes (its own models; mismatch is a configuration); used
        when the link carries the master's raw increments.
    link:
        What the master sends the slave (:class:`~alignenv.sensors.link.LinkConfig`).
        Default :meth:`LinkConfig.ideal` (v0's path: the master's raw IMU increments of
        every sample, no latency, no jitter; the estimator is :attr:`filter`, the v0
        vector-matching filter).  Payload ``"navigation"`` (``LinkConfig.v1()``: the
        master INS's indicated velocity, attitude and position at 50 Hz, a few to 20 ms
        late): the v1 path, master INS -> link -> the slave's strapdown navigation
        aligned by :attr:`nav_filter` (docs/envs.md, ``TransferAlign-v1``).
    nav_filter:
        The v1 estimator (:class:`~alignenv.estimation.nav_model.NavFilterConfig`):
        required with a ``"navigation"`` link, refused with an ``"increments"`` one.
    information_bound:
        v1 only: also run the *information bound* beside the estimator, a second filter
        in covariance-only mode (:meth:`bound_filter`) along the true flight
        (:class:`~alignenv.scenario.batch.AlignmentBatch`; docs/estimation.md, "The
        information bound").  It never touches the estimator.
    """

    aircraft: AircraftConfig = field(default_factory=AircraftConfig)
    autopilot: AutopilotConfig | None = None
    imu_rate_hz: float = 120.0
    slave: ImuErrorModel = field(default_factory=tactical)
    master: MasterInsConfig = field(default_factory=MasterInsConfig)
    mounting: MountingConfig = field(default_factory=MountingConfig)
    flexure: FlexureConfig = field(
        default_factory=lambda: FlexureConfig(droop_per_g=(-1e-3, 0.0, 0.0)))
    vibration: VibrationConfig = field(default_factory=VibrationConfig.off)
    filter: FilterConfig = field(default_factory=FilterConfig)
    link: LinkConfig = field(default_factory=LinkConfig.ideal)
    nav_filter: NavFilterConfig | None = None
    information_bound: bool = False

    def __post_init__(self) -> None:
        sim = self.aircraft.sim_rate_hz
        ratio = sim / self.imu_rate_hz
        require(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, "imu_rate_hz",
                self.imu_rate_hz, f"a divisor of the simulation rate {sim} Hz")
        require(abs(self.filter.imu_rate_hz - self.imu_rate_hz) < 1e-9, "filter.imu_rate_hz",
                self.filter.imu_rate_hz, f"equal to imu_rate_hz={self.imu_rate_hz} Hz")
        require(abs(self.master.imu_rate_hz - self.imu_rate_hz) < 1e-9, "master.imu_rate_hz",
                self.master.imu_rate_hz, f"equal to imu_rate_hz={self.imu_rate_hz} Hz")
        link = self.link
        require(isinstance(link, LinkConfig), "link", link, "a LinkConfig")
        if link.payload == "increments":
            # the v0 filter reads every IMU sample's increments, on time
            require(link.rate_hz is None or abs(link.rate_hz - self.imu_rate_hz) < 1e-9,
                    "link.rate_hz", link.rate_hz,
                    f"None or imu_rate_hz={self.imu_rate_hz} Hz for payload 'increments' "
                    "(the v0 filter reads every sample; LinkConfig.ideal())")
            require(link.latency_range_s == (0.0, 0.0) and link.time_tag_jitter_s == 0.0,
                    "link", link, "no latency and no jitter for payload 'increments' "
                    "(LinkConfig.ideal()), or payload 'navigation'")
            require(self.nav_filter is None, "nav_filter", self.nav_filter,
                    "None with payload 'increments' (the v0 filter is `filter`)")
            require(self.information_bound is False, "information_bound",
                    self.information_bound, "False with payload 'increments' (the bound "
                    "is the v1 filter's; link 'navigation')")
        else:
            from alignenv.estimation.nav_filter import NavFilterConfig

            nf = self.nav_filter
            require(isinstance(nf, NavFilterConfig), "nav_filter", nf,
                    "a NavFilterConfig (e.g. NavFilterConfig.v1()) with payload 'navigation'")
            rate = getattr(nf, "imu_rate_hz", self.imu_rate_hz)
            require(abs(rate - self.imu_rate_hz) < 1e-9, "nav_filter.imu_rate_hz", rate,
                    f"equal to imu_rate_hz={self.imu_rate_hz} Hz")
            require(isinstance(self.information_bound, bool), "information_bound",
                    self.information_bound, "True or False")

    def bound_filter(self) -> NavFilterConfig:
        """The filter of the information bound: :attr:`nav_filter`'s states, consider
        blocks, priors and process models with the truth's message noise as R: the
        master's ``velocity_noise_sigma`` (floored at :data:`BOUND_NOISE_FLOOR`) and, the
        truth's attitude messages having no white noise, the floor for the attitude.  The
        station's vibration stays in R as in the filter (white, its variance)."""
        nf = self.nav_filter
        require(nf is not None, "nav_filter", None, "a NavFilterConfig (the v1 path)")
        assert nf is not None
        return replace(nf, velocity_noise=max(self.master.velocity_noise_sigma,
                                              BOUND_NOISE_FLOOR),
                       attitude_noise=BOUND_NOISE_FLOOR)

    @property
    def is_v1(self) -> bool:
        """True when the master sends its navigation solution (the v1 path)."""
        return self.link.payload == "navigation"

    def with_filter(self, **changes: Any) -> ScenarioConfig:
        return replace(self, filter=replace(self.filter, **changes))

    def with_nav_filter(self, **changes: Any) -> ScenarioConfig:
        nf = self.nav_filter
        require(nf is not None, "nav_filter", None,
                "a NavFilterConfig to change (the scenario has none)")
        assert nf is not None
        return replace(self, nav_filter=replace(nf, **changes))
