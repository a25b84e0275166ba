"""``alignenv theory``: Tables 2-2/2-3, technique error budgets and the thesis' figures.

Sensor parameters are given in the units engineers quote (mrad, g, ppm,
deg/h, m/s, arcsec); everything is converted to SI at this boundary.  Each
budget line shows the published value ("thesis") and the cone-model value
("cones", see docs/errata.md) where they differ.

Examples::

    alignenv theory                                # Lipton's catalogue accelerometer
    alignenv theory --alpha-sa 0.05 --bias-ug 25 --scale-ppm 100 --out figs/
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from alignenv.errors import ConfigError, require

from .composite import composite_misalignment_ms, total_error_ms
from .constants import ARCMIN, ARCSEC, DEG, EARTH_RATE, G0, HOUR, MRAD
from .matching import optical_whole_angle_ms, quality_factor, vector_match_ms
from .multi_system import multi_system_posterior_var
from .tables import direction_error_ms, measurement_table
from .techniques import (
    coriolis_deflection_per_speed,
    fma_bias_floor,
    fma_residual,
    gyrocompass_alpha_ms,
    gyrocompass_alpha_ms_enu,
    gyrocompass_beta,
    gyrocompass_beta_ms,
    one_gyro_alpha_t_ms,
    one_gyro_azimuth_ms,
    star_tracking_gamma_ms,
    vertical_alpha_ms,
)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``theory`` sub-command to an argparse *subparsers* object and set ``func``."""
    p = subparsers.add_parser(
        "theory",
        help="Lipton's Tables 2-2/2-3, error budgets and figures",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    s = p.add_argument_group("instruments (each of equal quality)")
    s.add_argument("--alpha-sa", type=float, default=0.1, help="rms sensitive-axis uncertainty "
                   "alpha_sa of one instrument [mrad]")
    s.add_argument("--bias-ug", type=float, default=50.0, help="accelerometer bias sigma [micro-g]")
    s.add_argument("--scale-ppm", type=float, default=100.0,
                   help="scale-factor sigma of accelerometers and gyros [ppm]")
    s.add_argument("--magnitude-g", type=float, default=1.0,
                   help="magnitude of the measured specific force [g]")
    s.add_argument("--alpha-t", type=float, default=0.05,
                   help="rms transducer uncertainty of one angle-sensitive instrument [mrad]")
    s.add_argument("--psi2", type=float, default=45.0,
                   help="in-plane angle psi of the vector for two magnitude sensors [deg]")
    s.add_argument("--triad", default="center",
                   help="vector direction in the triad: 'center', 'axis' or 'x,y,z'")
    s.add_argument("--gyro-bias", type=float, default=0.01, help="gyro drift sigma [deg/h]")
    t = p.add_argument_group("techniques")
    t.add_argument("--latitude", type=float, default=45.0, help="latitude [deg]")
    t.add_argument("--speed", type=float, default=100.0, help="ground speed [m/s]")
    t.add_argument("--heading", type=float, default=0.0, help="true heading [deg]")
    t.add_argument("--v-bias", type=float, default=0.1, help="velocity-reference bias sigma [m/s]")
    t.add_argument("--v-scale", type=float, default=1e-3,
                   help="velocity-reference scale-factor sigma (Doppler ~ 1e-3)")
    t.add_argument("--theta-vn", type=float, default=0.1,
                   help="rms vertical error about north for the one-gyro compass [mrad]")
    t.add_argument("--tracker", type=float, default=5.0, help="star tracker accuracy [arcsec]")
    t.add_argument("--tracker-transfer", type=float, default=30.0,
                   help="tracker-to-platform transfer error beta [arcsec]")
    t.add_argument("--fma-initial", type=float, default=10.0, help="initial azimuth error [deg]")
    t.add_argument("--fma-scale", type=float, default=0.1,
                   help="proportional lateral-measurement error")
    t.add_argument("--fma-bias", type=float, default=45.7, help="lateral-measurement bias [m]")
    t.add_argument("--fma-leg", type=float, default=160.9, help="last leg range [km]")
    t.add_argument("--checkpoints", type=int, default=3, help="number of FMA checkpoints")
    t.add_argument("--match-g", type=float, default=0.5,
                   help="horizontal acceleration of the vector-match maneuver [g]")
    t.add_argument("--master-factor", type=float, default=0.1,
                   help="master instrument errors relative to the slave's")
    t.add_argument("--theta", type=float, default=90.0,
                   help="angle between the two measured vectors [deg]")
    t.add_argument("--optical", type=float, default=10.0, help="optical link per-axis [arcsec]")
    t.add_argument("--var-v", type=float, default=1.0,
                   help="angle-measurement noise variance / system variance (Appendix D)")
    p.add_argument("--out", default=None, help="directory for the figures (PNG); none if unset")
    p.add_argument("--no-tables", action="store_true", help="skip Tables 2-2/2-3")
    p.add_argument("--no-budgets", action="store_true", help="skip the technique budgets")
    p.set_defaults(func=run)
    return p


#: Allowed range of every numeric flag: dest -> (low, high, low open, high open, unit).
#: Standard deviations and rms values are >= 0 (the budgets square them, so a negative
#: value would silently count as its absolute value).
RANGES: dict[str, tuple[float | None, float | None, bool, bool, str]] = {
    "alpha_sa": (0, None, False, False, "mrad"),
    "bias_ug": (0, None, False, False, "micro-g"),
    "scale_ppm": (0, None, False, False, "ppm"),
    "magnitude_g": (0, None, True, False, "g"),
    "alpha_t": (0, None, False, False, "mrad"),
    "psi2": (0, 90, False, False, "deg"),
    "gyro_bias": (0, None, False, False, "deg/h"),
    "latitude": (-90, 90, True, True, "deg"),
    "speed": (0, None, False, False, "m/s"),
    "heading": (None, None, False, False, "deg"),
    "v_bias": (0, None, False, False, "m/s"),
    "v_scale": (0, None, False, False, ""),
    "theta_vn": (0, None, False, False, "mrad"),
    "tracker": (0, None, False, False, "arcsec"),
    "tracker_transfer": (0, None, False, False, "arcsec"),
    "fma_initial": (None, None, False, False, "deg"),
    "fma_scale": (0, None, False, False, ""),
    "fma_bias": (0, None, False, False, "m"),
    "fma_leg": (0, None, True, False, "km"),
    "checkpoints": (1, None, False, False, "(an integer)"),
    "match_g": (0, None, True, False, "g"),
    "master_factor": (0, None, True, False, ""),
    "theta": (0, 180, True, True, "deg"),
    "optical": (0, None, False, False, "arcsec"),
    "var_v": (0, None, False, False, ""),
}


def _allowed(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool,
             unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is None:
        return f"a finite number{u}"
    if hi is None:
        return f"a finite number {'>' if lo_open else '>='} {lo:g}{u}"
    return (f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}"
            f"{')' if hi_open else ']'}{u}")


def check_args(a: argparse.Namespace) -> None:
    """Refuse any numeric flag outside :data:`RANGES` and a malformed ``--triad``
    (:class:`~alignenv.errors.ConfigError` naming the flag and the allowed range)."""
    for dest, (lo, hi, lo_open, hi_open, unit) in RANGES.items():
        v = getattr(a, dest)
        ok = math.isfinite(v)
        if ok and lo is not None:
            ok = v > lo if lo_open else v >= lo
        if ok and hi is not None:
            ok = v < hi if hi_open else v <= hi
        require(bool(ok), "--" + dest.replace("_", "-"), v,
                _allowed(lo, hi, lo_open, hi_open, unit))
    _triad_psi(a.triad)


def _triad_psi(spec: str) -> np.ndarray:
    allowed = "'center', 'axis' or three numbers 'x,y,z', not all zero"
    if spec == "center":
        u = np.full(3, 1 / math.sqrt(3))
    elif spec == "axis":
        u = np.array([0.0, 0.0, 1.0])
    else:
        try:
            u = np.array([float(x) for x in spec.split(",")])
        except ValueError as exc:
            raise ConfigError(f"--triad={spec!r} is invalid; allowed: {allowed}") from exc
        require(u.shape == (3,) and bool(np.all(np.isfinite(u)))
                and bool(np.linalg.norm(u) > 0), "--triad", spec, allowed)
        u = u / np.linalg.norm(u)
    return np.arccos(np.clip(u, -1, 1))


def _mr(ms: float | None) -> str:
    return "   --   " if ms is None else f"{math.sqrt(ms) / MRAD:8.4f}"


def _print_tables(a: argparse.Namespace) -> None:
    V = a.magnitude_g * G0
    rows = measurement_table(sigma_bias=a.bias_ug * 1e-6 * G0, sigma_scale=a.scale_ppm * 1e-6,
                             magnitude=V, alpha_sa_ms=(a.alpha_sa * MRAD) ** 2,
                             alpha_t_ms=(a.alpha_t * MRAD) ** 2, psi2=a.psi2 * DEG,
                             psi3=_triad_psi(a.triad))
    print("Tables 2-2 and 2-3 (rms, mrad): sensitive axis (thesis | cones), transducer, "
          "total (thesis | cones)")
    print(f"  alpha_sa = {a.alpha_sa} mrad, sigma_a0 = {a.bias_ug} micro-g, "
          f"sigma_da1 = {a.scale_ppm} ppm, V = {a.magnitude_g} g, alpha_t = {a.alpha_t} mrad, "
          f"psi(2) = {a.psi2} deg, triad = {a.triad}")
    print(f"  {'method':<10}{'n':>2}  {'SA thesis':>9} {'SA cones':>9} {'T':>9}  "
          f"{'total th.':>9} {'total co.':>9}")
    for r in rows:
        print(f"  {r['method']:<10}{r['n']:>2}  {_mr(r['sa_thesis']):>9} {_mr(r['sa_cones']):>9} "
              f"{_mr(r['t']) if r['t'] is not None else 'indeterm.':>9}  "
              f"{_mr(r['total_thesis']):>9} {_mr(r['total_cones']):>9}")
    print()


def _line(name: str, thesis: float, cones: float | None = None, unit: str = "arcsec") -> None:
    f = {"arcsec": ARCSEC, "mrad": MRAD, "arcmin": ARCMIN}[unit]
    s = f"  {name:<52} {math.sqrt(thesis) / f:10.3f}"
    if cones is not None and not math.isclose(cones, thesis, rel_tol=1e-9):
        s += f"   (cones {math.sqrt(cones) / f:.3f})"
    print(s + f" {unit} rms")


def _print_budgets(a: argparse.Namespace) -> None:
    sa = (a.alpha_sa * MRAD) ** 2
    b = a.bias_ug * 1e-6 * G0
    s = a.scale_ppm * 1e-6
    lat = a.latitude * DEG
    psi3 = _triad_psi(a.triad)
    gb = a.gyro_bias * DEG / HOUR
    vn = a.speed * math.cos(a.heading * DEG)
    print(f"Technique error budgets (latitude {a.latitude} deg, speed {a.speed} m/s, "
          f"heading {a.heading} deg)")
    print(" Vertical indication (Sec. 3.2)")
    v2 = [vertical_alpha_ms(2, alpha_sa_ms=sa, sigma_bias=b, sensitive_axis_model=m)
          for m in ("thesis", "cones")]
    v3 = [vertical_alpha_ms(3, alpha_sa_ms=sa, sigma_bias=b, sigma_scale=s, psi=psi3,
                            sensitive_axis_model=m) for m in ("thesis", "cones")]
    _line("alpha, 2 nulling accelerometers (3.2-5)", v2[0], v2[1])
    _line("alpha, 3 accelerometers (3.2-6)", v3[0], v3[1])
    cor = coriolis_deflection_per_speed(lat) * a.speed
    _line("beta, uncompensated Coriolis at this speed (3.2-4)", cor ** 2, unit="arcmin")
    print(" Gyrocompassing (Sec. 3.3)")
    g2 = [gyrocompass_alpha_ms(2, alpha_sa_ms=sa, sigma_bias=gb, sensitive_axis_model=m)
          for m in ("thesis", "cones")]
    g3 = [gyrocompass_alpha_ms_enu(lat, alpha_sa_ms=sa, sigma_bias=gb, sigma_scale=s,
                                   sensitive_axis_model=m) for m in ("thesis", "cones")]
    beta0 = gyrocompass_beta(vn, a.speed) ** 2
    beta = gyrocompass_beta_ms(a.v_bias, a.v_scale, vn)
    _line("alpha, 2 nulling gyros (3.3-6)", g2[0], g2[1], unit="mrad")
    _line("alpha, gyros east/north/vertical (3.3-8)", g3[0], g3[1], unit="mrad")
    _line("beta, uncompensated northerly speed (3.3-3)", beta0, unit="mrad")
    _line("beta, velocity-compensated (3.3-5)", beta, unit="mrad")
    _line("gamma, 2 gyros, compensated (2.4-99)", total_error_ms(g2[0], beta),
          total_error_ms(g2[1], beta), unit="mrad")
    at = one_gyro_alpha_t_ms(gb, lat, (a.theta_vn * MRAD) ** 2)
    _line("one-gyro azimuth (3.3-10, 3.3-11)", one_gyro_azimuth_ms(sa, at, beta),
          one_gyro_azimuth_ms(sa, at, beta, latitude=lat, sensitive_axis_model="cones"),
          unit="mrad")
    print(" Star tracking (Sec. 3.4)")
    _line("gamma = tracker alpha with transfer beta (2.4-99)",
          star_tracking_gamma_ms((a.tracker * ARCSEC) ** 2, (a.tracker_transfer * ARCSEC) ** 2))
    print(" Fix-monitored azimuth (Sec. 3.5)")
    res = abs(fma_residual(a.fma_initial * DEG, a.fma_scale, a.checkpoints))
    floor = fma_bias_floor(a.fma_bias, a.fma_leg * 1e3)
    _line(f"residual after {a.checkpoints} checkpoints (3.5-6)", res ** 2, unit="arcmin")
    _line("bias floor on the last leg (3.5-7)", floor ** 2, unit="arcmin")
    print(" Vector matching (Sec. 3.6), triad master and slave, match vector "
          f"{a.match_g} g")
    Vm = a.match_g * G0
    kw = dict(magnitude=Vm, psi=psi3)
    sl = [direction_error_ms("magnitude", 3, sigma_bias=b, sigma_scale=s, alpha_sa_ms=sa,
                             sensitive_axis_model=m, **kw) for m in ("thesis", "cones")]
    f = a.master_factor
    ma = [direction_error_ms("magnitude", 3, sigma_bias=f * b, sigma_scale=f * s,
                             alpha_sa_ms=f * f * sa, sensitive_axis_model=m, **kw)
          for m in ("thesis", "cones")]
    vm = [vector_match_ms(ma[i], sl[i]) for i in (0, 1)]
    _line("Phi of one match (3.6-7)", vm[0], vm[1], unit="mrad")
    print(f"  {'quality factor q (3.6-9)':<52} {quality_factor(ma[0], sl[0]):10.3f}")
    th = a.theta * DEG
    print(f" Composite of two such measurements at theta = {a.theta} deg (Sec. 2.4.3)")
    for model in ("thesis", "cones", "triad", "optimal"):
        _line(f"Phi, model {model!r} (2.4-95)",
              composite_misalignment_ms(vm[0 if model == "thesis" else 1],
                                        vm[0 if model == "thesis" else 1], th, model=model),
              unit="mrad")
    print(" Optical comparison (Sec. 3.8) and multiple systems (Sec. 4.2)")
    _line("whole angle of the optical link (2.4-26)", optical_whole_angle_ms((a.optical * ARCSEC)
                                                                             ** 2))
    p1, _ = multi_system_posterior_var(1.0, 1.0, a.var_v)
    print(f"  {'variance ratio after one pair measurement (D-9)':<52} {p1:10.3f}")
    print(f"  (Earth rate {EARTH_RATE:.6e} rad/s; g = {G0} m/s^2)")
    print()


def run(args: argparse.Namespace) -> int:
    """Entry point of ``alignenv theory``.

    Every flag is checked (:func:`check_args`) and ``--out`` too before anything is
    printed; a refusal is one line ``alignenv theory: error: ...`` on stderr, status 2.
    """
    try:
        check_args(args)
        if args.out:
            from alignenv.outputs import check_output_dir

            check_output_dir(args.out, "--out")
        if not args.no_tables:
            _print_tables(args)
        if not args.no_budgets:
            _print_budgets(args)
    except ValueError as exc:  # ConfigError from check_args or the theory functions
        print(f"alignenv theory: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if args.out:
        from .figures import save_all

        for p in save_all(args.out):
            print(f"wrote {p}")
    return 0
