"""IMU error-model presets, each with its source.

Numbers marked *anchor* come from ``reference/anchors.md`` (which cites the
original source); numbers marked *assumed* are engineering choices for a
sensor of that class where the anchors give no value -- they are stated here
and in ``docs/sensors.md`` so a study can replace them.
"""

from __future__ import annotations

from alignenv.errors import require
from alignenv.units import (
    DEG,
    G0,
    deg_per_h,
    deg_per_sqrt_h,
    fps_per_sqrt_h,
    micro_g,
    micro_g_per_sqrt_hz,
    milli_g,
    ppm,
)

from .model import ImuErrorModel, TriadErrors

__all__ = [
    "PRESETS",
    "consumer",
    "lipton1967",
    "navigation",
    "perfect",
    "preset",
    "psins_tactical",
    "tactical",
]


def navigation() -> ImuErrorModel:
    """Navigation grade, HG9900-class ring-laser-gyro IMU.

    Source (anchor): NavToolkit ``ImuModel.hpp`` datasheet-derived preset via
    anchors.md -- gyro bias 0.0035 deg/h, ARW 0.002 deg/sqrt(h), gyro scale
    factor 5 ppm, accel bias 25 micro-g, accel scale factor 100 ppm.
    Assumed: VRW 10 micro-g/sqrt(Hz); bias instability 0.002 deg/h and
    10 micro-g (Gauss-Markov, 300 s); sensitive-axis uncertainty 20 micro-rad
    rms (residual after calibration); range +-720 deg/s, +-30 g.
    """
    return ImuErrorModel(
        gyro=TriadErrors(
            "gyro", bias_sigma=deg_per_h(0.0035), scale_factor_sigma=ppm(5.0),
            axis_rms=20e-6, noise_density=deg_per_sqrt_h(0.002),
            bias_instability_sigma=deg_per_h(0.002), bias_correlation_time=300.0,
            saturation=720.0 * DEG,
        ),
        accel=TriadErrors(
            "accel", bias_sigma=micro_g(25.0), scale_factor_sigma=ppm(100.0),
            axis_rms=20e-6, noise_density=micro_g_per_sqrt_hz(10.0),
            bias_instability_sigma=micro_g(10.0), bias_correlation_time=300.0,
            saturation=30.0 * G0,
        ),
        name="navigation",
        source="HG9900-class; NavToolkit ImuModel.hpp via anchors.md (VRW, instability, "
        "axis, range assumed)",
    )


def tactical() -> ImuErrorModel:
    """Tactical grade, HG1700-class IMU.

    Source (anchor): NavToolkit ``ImuModel.hpp`` via anchors.md -- gyro bias
    1 deg/h, ARW 0.125 deg/sqrt(h), accel bias 1 mg, VRW 0.065 ft/s/sqrt(h).
    Assumed: scale factor 150 ppm (gyro) / 300 ppm (accel); bias instability
    0.35 deg/h and 50 micro-g (Gauss-Markov, 100 s); sensitive-axis
    uncertainty 0.5 mrad rms; range +-1000 deg/s, +-50 g.
    """
    return ImuErrorModel(
        gyro=TriadErrors(
            "gyro", bias_sigma=deg_per_h(1.0), scale_factor_sigma=ppm(150.0),
            axis_rms=0.5e-3, noise_density=deg_per_sqrt_h(0.125),
            bias_instability_sigma=deg_per_h(0.35), bias_correlation_time=100.0,
            saturation=1000.0 * DEG,
        ),
        accel=TriadErrors(
            "accel", bias_sigma=milli_g(1.0), scale_factor_sigma=ppm(300.0),
            axis_rms=0.5e-3, noise_density=fps_per_sqrt_h(0.065),
            bias_instability_sigma=micro_g(50.0), bias_correlation_time=100.0,
            saturation=50.0 * G0,
        ),
        name="tactical",
        source="HG1700-class; NavToolkit ImuModel.hpp via anchors.md (scale factor, "
        "instability, axis, range assumed)",
    )


def psins_tactical() -> ImuErrorModel:
    """The slave IMU of the PSINS transfer-alignment demo.

    Source (anchor): PSINS ``demos/test_align_transfer.m`` via anchors.md --
    gyro bias 10 deg/h, ARW 0.1 deg/sqrt(h), accel bias 1000 micro-g, VRW
    100 micro-g/sqrt(Hz).  Nothing else (no scale factor, axis or
    instability terms), as in the demo.
    """
    return ImuErrorModel(
        gyro=TriadErrors("gyro", bias_sigma=deg_per_h(10.0), noise_density=deg_per_sqrt_h(0.1)),
        accel=TriadErrors("accel", bias_sigma=micro_g(1000.0),
                          noise_density=micro_g_per_sqrt_hz(100.0)),
        name="psins_tactical",
        source="PSINS demos/test_align_transfer.m via anchors.md",
    )


def consumer() -> ImuErrorModel:
    """Consumer / automotive MEMS IMU (calibrated at the factory, not in the field).

    No anchor exists for this class; all numbers are *assumed*, typical of
    current consumer MEMS datasheets (BMI088 / ICM-20948 class) and consistent
    with the grade classes of El-Sheimy & Youssef (2020) quoted in anchors.md:
    gyro bias 360 deg/h (0.1 deg/s), ARW 0.3 deg/sqrt(h), accel bias 10 mg,
    VRW 150 micro-g/sqrt(Hz), scale factor 3000 ppm, sensitive-axis
    uncertainty 10 mrad rms (about 1 % cross-axis sensitivity), bias
    instability 10 deg/h and 0.1 mg (Gauss-Markov, 100 s), range +-2000 deg/s,
    +-16 g.
    """
    return ImuErrorModel(
        gyro=TriadErrors(
            "gyro", bias_sigma=deg_per_h(360.0), scale_factor_sigma=ppm(3000.0),
            axis_rms=10e-3, noise_density=deg_per_sqrt_h(0.3),
            bias_instability_sigma=deg_per_h(10.0), bias_correlation_time=100.0,
            saturation=2000.0 * DEG,
        ),
        accel=TriadErrors(
            "accel", bias_sigma=milli_g(10.0), scale_factor_sigma=ppm(3000.0),
            axis_rms=10e-3, noise_density=micro_g_per_sqrt_hz(150.0),
            bias_instability_sigma=micro_g(100.0), bias_correlation_time=100.0,
            saturation=16.0 * G0,
        ),
        name="consumer",
        source="assumed: typical consumer MEMS datasheet values (no anchor)",
    )


def lipton1967() -> ImuErrorModel:
    """Lipton's worked example (thesis §2.4.2.5): the accelerometer "chosen at random".

    Source: thesis §2.4.2.5 -- alpha_sa = 0.1 mrad (used as an RMS value, the
    thesis works in mean squares), sigma_a0 = 5e-5 g, sigma_Delta_a1 = 1e-4;
    no noise.  The thesis gives accelerometer numbers only; following its
    equal-quality assumption (§2.4.2.4) the gyros get the same scale factor
    and sensitive-axis uncertainty and no bias (none is specified).
    """
    return ImuErrorModel(
        gyro=TriadErrors("gyro", scale_factor_sigma=1e-4, axis_rms=0.1e-3),
        accel=TriadErrors("accel", bias_sigma=5e-5 * G0, scale_factor_sigma=1e-4,
                          axis_rms=0.1e-3),
        name="lipton1967",
        source="Lipton 1967 thesis §2.4.2.5 worked example",
    )


def perfect() -> ImuErrorModel:
    """Every error term off: the IMU outputs the truth increments exactly."""
    return ImuErrorModel(name="perfect", source="no errors")


PRESETS = {
    "navigation": navigation,
    "tactical": tactical,
    "psins_tactical": psins_tactical,
    "consumer": consumer,
    "lipton1967": lipton1967,
    "perfect": perfect,
}


def preset(name: str) -> ImuErrorModel:
    """Preset by name (one of :data:`PRESETS`)."""
    require(name in PRESETS, "preset", name, f"one of {sorted(PRESETS)}")
    return PRESETS[name]()

