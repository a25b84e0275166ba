"""Export a flown episode: a TacView ACMI 2.1 track and a plain ``.npz`` of the IMU data.

Formats, keys, units and frames are documented in ``docs/export.md``.

* :class:`IncrementRecorder` (formerly ``EpisodeRecorder``, still an alias) -- the
  optional recorder the alignment pipeline calls when one is attached
  (``AlignmentRun.recorder``; off by default, so episodes stay as fast and
  bit-identical): it keeps the truth batches (every simulation row) and both IMUs'
  increments (every IMU interval) that the pipeline computes anyway.
  :func:`alignenv.evaluation.episodes.run_episode` attaches one with ``record=True`` and
  returns it as ``EpisodeResult.recording``.  The per-agent-step values (misalignment,
  1-sigma, Lipton reference, ...) are not recorded here: they are the env's telemetry
  (:class:`alignenv.telemetry.Telemetry`, always on, also the render history and the
  evaluation's series), which reaches the files as ``EpisodeResult.series``.  Two
  recorders because they differ in rate and cost: the telemetry is a few floats per
  agent step, this one whole arrays per simulation batch, only when exporting.
* :func:`acmi_text` / :func:`npz_arrays` -- the two files' content;
  :func:`export_episode` writes both through :func:`alignenv.outputs.write_or_fallback`.
* :func:`add_export_arguments`, :func:`export_plan`, :func:`export_results` -- the
  ``--export DIR`` / ``--export-episodes N`` options of ``alignenv evaluate/compare``.

No gymnasium here, and nothing heavy at import time (numpy is imported by the functions
that need it), so the CLI can import this module while it builds its parser.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from alignenv.errors import require
from alignenv.outputs import check_output_dir, check_output_file, write_or_fallback

#: Format tag and version of the ``.npz`` (``meta_json["format"]``, ``["version"]``).
NPZ_FORMAT = "alignenv-episode"
NPZ_VERSION = 1
#: ``0,ReferenceTime`` of every ACMI file: the flight's t = 0 (the simulation has no date).
REFERENCE_TIME = "2000-01-01T12:00:00Z"
#: Decimals written in the ACMI ``T=`` field: longitude/latitude offsets [deg] (1e-7 deg
#: is about 1 cm), altitude [m], roll/pitch/yaw [deg]; and of the custom properties.
LONLAT_DECIMALS = 7
ALT_DECIMALS = 2
ANGLE_DECIMALS = 3
MRAD_DECIMALS = 4
#: Default frame rate of the ACMI track [Hz] (TacView interpolates between frames).
DEFAULT_ACMI_RATE_HZ = 10.0
#: The aircraft's ACMI object id (hexadecimal) and the names TacView knows the models by.
OBJECT_ID = "1"
ACMI_NAMES = {"f16": "F-16C", "c172p": "C172", "f15": "F-15C", "f22": "F-22A"}


# ------------------------------------------------------------------ recording
class IncrementRecorder:
    """What one episode of :class:`~alignenv.scenario.run.AlignmentRun` computed.

    Attach it with ``run.recorder = IncrementRecorder()`` before ``reset``; the run calls
    :meth:`start` at every reset (which clears it) and :meth:`add` for every batch of
    simulation rows, with the truth batch and the master's and slave's increments
    ``(dtheta, dv, dtheta_true, dv_true)`` (measured, then error-free), each (K, 3) in
    the unit's own axes.  Only references and copies of those arrays are kept; nothing
    is recomputed.  :meth:`finish` stores the filter's final mounting estimate.
    """

    def __init__(self) -> None:
        self.meta: dict[str, Any] = {}
        self._clear()

    def _clear(self) -> None:
        self.batches: list[Any] = []
        self.master: list[tuple[Any, ...]] = []
        self.slave: list[tuple[Any, ...]] = []
        self.flexure: list[tuple[float, Any]] = []
        self.C_ms_est_final: Any = None
        self._run: Any = None

    # The hooks the pipeline calls -------------------------------------------
    def start(self, run: Any) -> None:
        import numpy as np

        self._clear()
        self._run = run
        cfg = run.config
        self.sim_rate_hz = float(cfg.aircraft.sim_rate_hz)
        self.imu_rate_hz = float(cfg.imu_rate_hz)
        self.filter_rate_hz = float(cfg.filter.rate_hz)
        self.imu_sub = int(run.imu_sub)
        self.aircraft = str(cfg.aircraft.name)
        m = run.mounting
        self.C_ms_true = np.array(m.C_ms_true)
        self.C_ms_nominal = np.array(m.C_ms_nominal)
        self.misalignment_true = np.array(m.misalignment)
        self.lever_arm_m = np.array(m.lever_arm_m)
        self.batches.append(run.truth)

    def add(self, tb: Any, master: Sequence[Any], slave: Sequence[Any]) -> None:
        import numpy as np

        self.batches.append(tb)
        self.master.append(tuple(np.array(a) for a in master))
        self.slave.append(tuple(np.array(a) for a in slave))
        self.flexure.append((float(tb.t[-1]), np.array(self._run.flex_angle)))

    def finish(self, run: Any) -> None:
        import numpy as np

        self.C_ms_est_final = np.array(run.filter.C_ms_est)
        self._run = None

    # Views of what was recorded ---------------------------------------------
    @property
    def started(self) -> bool:
        return bool(self.batches)

    def truth(self) -> Any:
        """All truth rows of the episode (reset row first) as one
        :class:`~alignenv.sim.truth.TruthBatch` (the batches' own converted arrays)."""
        import numpy as np

        from alignenv.sim.truth import TruthBatch

        require(self.started, "recording", "empty", "a recorder that saw a reset")
        b = self.batches

        def cat(name: str) -> Any:
            return np.concatenate([getattr(x, name) for x in b], axis=0)

        return TruthBatch(cat("t"), cat("omega_ib_b"), cat("omegadot_ib_b"), cat("f_b"),
                          cat("euler"), cat("C_nb"), cat("v_n"), cat("lat"), cat("lon"),
                          cat("alt"), cat("airspeed"), cat("alpha"), cat("beta"))

    def increments(self, unit: str) -> dict[str, Any]:
        """``dtheta``, ``dv``, ``dtheta_true``, ``dv_true`` (K, 3) and ``t`` (K,) of *unit*
        (``"master"`` or ``"slave"``); ``t`` is the end of each IMU interval [s] from
        the episode start."""
        import numpy as np

        require(unit in ("master", "slave"), "unit", unit, "'master' or 'slave'")
        parts = self.master if unit == "master" else self.slave
        t0 = float(self.batches[0].t[0])
        m = self.imu_sub
        t = [np.asarray(tb.t)[m - 1::m] - t0 for tb in self.batches[1:]]
        out = {k: (np.concatenate([p[i] for p in parts], axis=0) if parts
                   else np.zeros((0, 3)))
               for i, k in enumerate(("dtheta", "dv", "dtheta_true", "dv_true"))}
        out["t"] = np.concatenate(t) if t else np.zeros(0)
        return out


#: The former name of :class:`IncrementRecorder`.
EpisodeRecorder = IncrementRecorder


# ------------------------------------------------------------------------ npz
def npz_arrays(rec: IncrementRecorder, series: Mapping[str, Sequence[float]] | None = None,
               meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The arrays of the ``.npz`` (keys, units and frames in ``docs/export.md``)."""
    import numpy as np

    from alignenv import __version__

    tb = rec.truth()
    t0 = float(tb.t[0])
    out: dict[str, Any] = {}
    for unit in ("master", "slave"):
        for k, v in rec.increments(unit).items():
            out[f"{unit}_{k}"] = v
    out.update({
        "truth_t": tb.t - t0, "truth_lat": tb.lat, "truth_lon": tb.lon, "truth_alt": tb.alt,
        "truth_euler": tb.euler, "truth_C_nb": tb.C_nb, "truth_v_ned": tb.v_n,
        "truth_omega_ib_b": tb.omega_ib_b, "truth_f_b": tb.f_b,
        "truth_airspeed": tb.airspeed, "truth_alpha": tb.alpha, "truth_beta": tb.beta,
        "C_ms_true": rec.C_ms_true, "C_ms_nominal": rec.C_ms_nominal,
        "misalignment_true": rec.misalignment_true, "lever_arm_m": rec.lever_arm_m,
        "flexure_t": np.array([t for t, _ in rec.flexure]) - t0,
        "flexure_angle": (np.array([a for _, a in rec.flexure]) if rec.flexure
                          else np.zeros((0, 3))),
    })
    if rec.C_ms_est_final is not None:
        out["C_ms_est_final"] = rec.C_ms_est_final
    s = series or {}
    for key, name in (("t", "estimate_t"), ("misalignment", "misalignment_error"),
                      ("sigma", "sigma"), ("lipton", "lipton_reference")):
        if key in s:
            out[name] = np.asarray(s[key], dtype=float)
    info = {"format": NPZ_FORMAT, "version": NPZ_VERSION, "alignenv_version": __version__,
            "aircraft": rec.aircraft, "sim_rate_hz": rec.sim_rate_hz,
            "imu_rate_hz": rec.imu_rate_hz, "filter_rate_hz": rec.filter_rate_hz,
            "t0_sim": t0, **rec.meta, **(meta or {})}
    out["meta_json"] = np.array(json.dumps(info, default=str, sort_keys=True))
    out["imu_rate_hz"] = np.array(rec.imu_rate_hz)
    out["sim_rate_hz"] = np.array(rec.sim_rate_hz)
    if info.get("seed") is not None:
        out["seed"] = np.array(int(info["seed"]))
    return out


def write_npz(path: str | Path, arrays: Mapping[str, Any]) -> None:
    """``numpy.savez_compressed`` to exactly *path* (no ``.npz`` appended)."""
    import numpy as np

    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


# ----------------------------------------------------------------------- ACMI
def _escape(value: str) -> str:
    """ACMI text values: commas escaped, no line breaks."""
    return str(value).replace("\\", "/").replace(",", "\\,").replace("\n", " ")


def acmi_text(rec: IncrementRecorder, series: Mapping[str, Sequence[float]] | None = None,
              rate_hz: float = DEFAULT_ACMI_RATE_HZ, title: str | None = None,
              pilot: str | None = None) -> str:
    """The episode as TacView ACMI 2.1 text (see ``docs/export.md``).

    One aircraft object (id :data:`OBJECT_ID`); a frame ``#t`` every ``1/rate_hz`` s of
    truth (and the last row), ``t`` from the episode start.  The custom properties
    ``Misalignment_mrad``, ``Sigma_mrad`` and ``Lipton_mrad`` come from *series* (the
    env's per-agent-step telemetry, ``EpisodeResult.series``) and are written at the
    first frame at or after each of its times.
    """
    import numpy as np

    require(math.isfinite(rate_hz) and rate_hz > 0, "rate_hz", rate_hz, "> 0 Hz")
    tb = rec.truth()
    t = tb.t - tb.t[0]
    n = t.shape[0]
    stride = max(1, int(round(rec.sim_rate_hz / rate_hz)))
    idx = list(range(0, n, stride))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    ld, ad, gd, md = LONLAT_DECIMALS, ALT_DECIMALS, ANGLE_DECIMALS, MRAD_DECIMALS
    lon_deg, lat_deg = np.degrees(tb.lon), np.degrees(tb.lat)
    ref_lon, ref_lat = int(round(float(lon_deg[0]))), int(round(float(lat_deg[0])))
    # Rounded to the printed decimals first (+ 0.0 turns -0.0 into 0.0: no "-0.000").
    dlon = np.round(lon_deg - ref_lon, ld) + 0.0
    dlat = np.round(lat_deg - ref_lat, ld) + 0.0
    eul = np.round(np.degrees(tb.euler), gd) + 0.0
    yaw = np.mod(eul[:, 2], 360.0)
    alpha, beta = np.degrees(tb.alpha), np.degrees(tb.beta)
    nz = tb.load_factor
    from alignenv import __version__

    name = ACMI_NAMES.get(rec.aircraft, rec.aircraft)
    lines = [
        "FileType=text/acmi/tacview",
        "FileVersion=2.1",
        f"0,ReferenceTime={REFERENCE_TIME}",
        f"0,ReferenceLongitude={ref_lon}",
        f"0,ReferenceLatitude={ref_lat}",
        f"0,DataSource={_escape(f'alignenv {__version__} (JSBSim {rec.aircraft})')}",
        "0,DataRecorder=alignenv",
        f"0,Title={_escape(title or f'{rec.aircraft} transfer alignment')}",
        "0,Comments=" + _escape(
            "Misalignment_mrad: whole angle of the filter's mounting error; Sigma_mrad: "
            "its 1-sigma; Lipton_mrad: Lipton's analytic reference (docs/export.md)"),
    ]
    st = np.asarray((series or {}).get("t", []), dtype=float)
    cols = {k: np.asarray((series or {}).get(s, []), dtype=float) * 1e3
            for k, s in (("Misalignment_mrad", "misalignment"), ("Sigma_mrad", "sigma"),
                         ("Lipton_mrad", "lipton"))}
    half = 0.5 / rec.sim_rate_hz
    last = -1
    for j, i in enumerate(idx):
        lines.append(f"#{t[i]:.4f}")
        parts = [OBJECT_ID,
                 f"T={dlon[i]:.{ld}f}|{dlat[i]:.{ld}f}|"
                 f"{tb.alt[i]:.{ad}f}|{eul[i, 0]:.{gd}f}|{eul[i, 1]:.{gd}f}|{yaw[i]:.{gd}f}"]
        if j == 0:
            parts += [f"Name={_escape(name)}", "Type=Air+FixedWing", "Color=Blue",
                      "Coalition=Allies", f"Pilot={_escape(pilot or 'alignenv')}"]
        parts += [f"TAS={tb.airspeed[i]:.2f}", f"AOA={alpha[i]:.2f}", f"AOS={beta[i]:.2f}",
                  f"LoadFactor_g={nz[i]:.3f}"]
        k = int(np.searchsorted(st, t[i] + half, side="right")) - 1 if st.size else -1
        if k >= 0 and k != last:
            last = k
            parts += [f"{p}={v[k]:.{md}f}" for p, v in cols.items() if v.size > k]
        lines.append(",".join(parts))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------- export
def _recording(result_or_recording: Any) -> tuple[IncrementRecorder, dict[str, Any], dict]:
    rec = getattr(result_or_recording, "recording", result_or_recording)
    if not isinstance(rec, IncrementRecorder) or not rec.started:
        raise ValueError("nothing to export: run the episode with run_episode(..., record=True)")
    series = dict(getattr(result_or_recording, "series", {}) or {})
    meta: dict[str, Any] = {}
    seed = getattr(result_or_recording, "seed", None)
    if seed is not None:
        meta["seed"] = int(seed)
    for k in ("final_misalignment", "final_sigma", "lipton_reference", "termination_reason"):
        if hasattr(result_or_recording, k):
            meta[k] = getattr(result_or_recording, k)
    return rec, series, meta


def export_episode(result_or_recording: Any, stem: str | Path, *, acmi: bool = True,
                   npz: bool = True, acmi_path: str | Path | None = None,
                   npz_path: str | Path | None = None, rate_hz: float = DEFAULT_ACMI_RATE_HZ,
                   title: str | None = None, pilot: str | None = None,
                   meta: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write ``<stem>.acmi`` and ``<stem>.npz`` (or *acmi_path*, *npz_path*) of a recorded
    episode: an :class:`~alignenv.evaluation.episodes.EpisodeResult` of
    ``run_episode(..., record=True)`` or an :class:`IncrementRecorder`.

    The caller checks the paths first (:func:`alignenv.outputs.check_output_file`); the
    writes go through :func:`~alignenv.outputs.write_or_fallback`.  Returns the paths
    written, keyed ``"acmi"`` and ``"npz"``.
    """
    rec, series, m = _recording(result_or_recording)
    m.update(meta or {})
    stem = Path(stem)
    out: dict[str, Path] = {}
    if acmi:
        text = acmi_text(rec, series, rate_hz=rate_hz, title=title, pilot=pilot)
        p = Path(acmi_path) if acmi_path is not None else stem.with_name(stem.name + ".acmi")
        out["acmi"] = write_or_fallback(p, lambda q: Path(q).write_text(text, encoding="utf-8"))
    if npz:
        arrays = npz_arrays(rec, series, m)
        p = Path(npz_path) if npz_path is not None else stem.with_name(stem.name + ".npz")
        out["npz"] = write_or_fallback(p, lambda q: write_npz(q, arrays))
    return out


# ------------------------------------------------------------ evaluate/compare
def add_export_arguments(parser: Any) -> None:
    """``--export DIR`` and ``--export-episodes N`` (of ``evaluate`` and ``compare``)."""
    parser.add_argument("--export", default=None, metavar="DIR",
                        help="write a TacView ACMI track and an .npz of the IMU increments "
                             "and truth (docs/export.md) of the first episode(s) of each "
                             "policy here")
    parser.add_argument("--export-episodes", type=int, default=1, metavar="N",
                        help="with --export: how many episodes of each policy (default 1)")


def _safe(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "policy"
    return s[:80]


def export_stems(policies: Sequence[str], seeds: Sequence[int], out: str | Path) -> list[
        list[Path]]:
    """``out / <policy>_seed<seed>`` per policy (in order) and exported seed; repeated
    policy names get ``-2``, ``-3``, ... as the runner numbers them."""
    names: list[str] = []
    for p in policies:
        n, k = _safe(p), 2
        while n in names:
            n, k = f"{_safe(p)}-{k}", k + 1
        names.append(n)
    return [[Path(out) / f"{n}_seed{int(s)}" for s in seeds] for n in names]


def _plan(args: Any) -> tuple[int, list[list[Path]]]:
    """Episodes per policy to export and their stems (no checks)."""
    export = getattr(args, "export", None)
    if export is None:
        return 0, []
    n = min(int(getattr(args, "export_episodes", 1)), int(getattr(args, "episodes", 1)))
    policies = getattr(args, "policies", None) or [args.policy]
    seeds = [int(args.seed) + i for i in range(max(n, 0))]
    return n, export_stems(list(policies), seeds, export)


def export_plan(args: Any) -> int:
    """Check ``--export``/``--export-episodes`` and every file they will write *before*
    the evaluation (``OutputPathError``/``ConfigError`` name the option); returns how
    many episodes of each policy to record (0 without ``--export``)."""
    if getattr(args, "export", None) is None:
        return 0
    n = getattr(args, "export_episodes", 1)
    episodes = getattr(args, "episodes", n)
    require(isinstance(n, int) and n >= 1, "--export-episodes", n,
            f"an integer in [1, --episodes={episodes}]")
    check_output_dir(args.export, "--export")
    n, stems = _plan(args)
    overwrite = bool(getattr(args, "overwrite", False))
    for row in stems:
        for st in row:
            for ext in (".acmi", ".npz"):
                check_output_file(st.with_name(st.name + ext), "--export", overwrite)
    return n


def export_results(args: Any, results: Mapping[str, tuple[Sequence[Any], Any]]) -> list[Path]:
    """Write the recorded episodes of ``run_policies`` results (name -> (episodes,
    summary), in policy order) to ``--export``; prints and returns the paths."""
    n, stems = _plan(args)
    written: list[Path] = []
    if not n:
        return written
    for (name, (eps, _)), row in zip(results.items(), stems, strict=False):
        for res, stem in zip(eps, row, strict=False):
            if getattr(res, "recording", None) is None:
                continue
            paths = export_episode(res, stem, title=f"{name}, seed {res.seed}", pilot=name,
                                   meta={"policy": name})
            written += list(paths.values())
    for p in written:
        print(f"export: {p}")
    return written


__all__ = ["ACMI_NAMES", "DEFAULT_ACMI_RATE_HZ", "EpisodeRecorder", "IncrementRecorder",
           "NPZ_FORMAT", "NPZ_VERSION", "REFERENCE_TIME", "acmi_text", "add_export_arguments",
           "export_episode", "export_plan", "export_results", "export_stems", "npz_arrays",
           "write_npz"]
