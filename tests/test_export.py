"""Flight export (docs/export.md): the TacView ACMI track read back by a parser written from
the format's public description (tests/acmi_parser.py), the .npz round trip with the
documented keys and shapes, recording that leaves the episode bit-identical, and
``alignenv fly``'s output checks and one-line errors."""

from __future__ import annotations

import argparse
import datetime as dt
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import alignenv  # noqa: F401 - registers the env ids
from acmi_parser import AcmiFormatError, parse_acmi
from alignenv.baselines import SCRIPTED, make_baseline
from alignenv.cli import main
from alignenv.evaluation import export as ex
from alignenv.evaluation.episodes import run_episode
from alignenv.outputs import OutputPathError

ENV_ID = "alignenv/TransferAlign-v0"
DURATION = 4.0
SEED = 7

#: Every key of the .npz as docs/export.md lists it: name -> shape with K IMU intervals,
#: N truth rows, M agent steps + 1, B batches (None: a scalar).
NPZ_KEYS = {
    **{f"{u}_{k}": ("K", 3) for u in ("master", "slave")
       for k in ("dtheta", "dv", "dtheta_true", "dv_true")},
    "master_t": ("K",), "slave_t": ("K",),
    "truth_t": ("N",), "truth_lat": ("N",), "truth_lon": ("N",), "truth_alt": ("N",),
    "truth_euler": ("N", 3), "truth_C_nb": ("N", 3, 3), "truth_v_ned": ("N", 3),
    "truth_omega_ib_b": ("N", 3), "truth_f_b": ("N", 3), "truth_airspeed": ("N",),
    "truth_alpha": ("N",), "truth_beta": ("N",),
    "C_ms_true": (3, 3), "C_ms_nominal": (3, 3), "misalignment_true": (3,),
    "lever_arm_m": (3,), "C_ms_est_final": (3, 3),
    "flexure_t": ("B",), "flexure_angle": ("B", 3),
    "estimate_t": ("M",), "misalignment_error": ("M",), "sigma": ("M",),
    "lipton_reference": ("M",),
    "meta_json": (), "imu_rate_hz": (), "sim_rate_hz": (), "seed": (),
}


@pytest.fixture(scope="module")
def episode():
    env = gym.make(ENV_ID, duration=DURATION)
    policy = make_baseline("s_turn", env=env)
    plain = run_episode(env, policy, SEED)
    recorded = run_episode(env, policy, SEED, record=True)
    assert env.unwrapped.run.recorder is None  # detached after the episode
    again = run_episode(env, policy, SEED)
    env.close()
    return plain, recorded, again


def test_recording_is_off_by_default_and_changes_nothing(episode) -> None:
    plain, recorded, again = episode
    assert plain.recording is None and again.recording is None
    assert recorded.recording is not None
    assert recorded.to_dict() == plain.to_dict() == again.to_dict()
    assert recorded.series == plain.series


def test_acmi_parses_and_matches_the_truth(episode, tmp_path: Path) -> None:
    _, res, _ = episode
    rate = 10.0
    paths = ex.export_episode(res, tmp_path / "ep", npz=False, rate_hz=rate, pilot="s_turn")
    assert set(paths) == {"acmi"} and paths["acmi"] == tmp_path / "ep.acmi"
    acmi = parse_acmi(paths["acmi"].read_text(encoding="utf-8"))
    assert acmi.file_version == "2.1"
    assert acmi.reference_time == dt.datetime(2000, 1, 1, 12, tzinfo=dt.timezone.utc)
    times = [t for t, _ in acmi.frames]
    assert len(times) == int(DURATION * rate) + 1  # every 0.1 s, both ends included
    assert times[0] == 0.0 and times[-1] == pytest.approx(DURATION, abs=1e-4)
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    obj = int(ex.OBJECT_ID, 16)
    assert acmi.objects[obj]["Type"] == "Air+FixedWing"
    assert acmi.objects[obj]["Name"] == "F-16C" and acmi.objects[obj]["Pilot"] == "s_turn"
    tb = res.recording.truth()
    stride = int(round(120.0 / rate))
    track = acmi.track(obj)
    assert len(track) == len(times)
    # Half a unit of the last printed digit (plus the float round-off of the offsets).
    tol_deg = 0.5 * 10.0 ** -ex.LONLAT_DECIMALS + 1e-9
    tol_alt = 0.5 * 10.0 ** -ex.ALT_DECIMALS + 1e-9
    tol_ang = 0.5 * 10.0 ** -ex.ANGLE_DECIMALS + 1e-9
    for j, (t, T) in enumerate(track):
        i = j * stride
        assert t == pytest.approx(tb.t[i] - tb.t[0], abs=5e-5)
        assert abs(T["lon"] - math.degrees(tb.lon[i])) <= tol_deg
        assert abs(T["lat"] - math.degrees(tb.lat[i])) <= tol_deg
        assert abs(T["alt"] - tb.alt[i]) <= tol_alt
        assert abs(T["roll"] - math.degrees(tb.euler[i, 0])) <= tol_ang
        assert abs(T["pitch"] - math.degrees(tb.euler[i, 1])) <= tol_ang
        dyaw = (T["yaw"] - math.degrees(tb.euler[i, 2]) + 180.0) % 360.0 - 180.0
        assert abs(dyaw) <= tol_ang and 0.0 <= T["yaw"] < 360.0
    # The custom properties: the episode's misalignment, 1-sigma and reference [mrad] at
    # every agent step (5 Hz: every other 10 Hz frame), equal to print precision.
    tol_mrad = 0.5 * 10.0 ** -ex.MRAD_DECIMALS + 1e-12
    set_at = [(t, f[obj]) for t, f in acmi.frames if "Misalignment_mrad" in f[obj]]
    assert len(set_at) == len(res.series["t"])
    for (t, props), ts, mis, sig, lip in zip(set_at, res.series["t"], res.series["misalignment"],
                                             res.series["sigma"], res.series["lipton"],
                                             strict=True):
        assert t == pytest.approx(ts, abs=1e-6)
        assert abs(float(props["Misalignment_mrad"]) - mis * 1e3) <= tol_mrad
        assert abs(float(props["Sigma_mrad"]) - sig * 1e3) <= tol_mrad
        assert abs(float(props["Lipton_mrad"]) - lip * 1e3) <= tol_mrad
    assert float(acmi.objects[obj]["Misalignment_mrad"]) == pytest.approx(
        res.final_misalignment * 1e3, abs=tol_mrad)


def test_npz_round_trips_with_the_documented_keys(episode, tmp_path: Path) -> None:
    _, res, _ = episode
    path = ex.export_episode(res, tmp_path / "ep", acmi=False)["npz"]
    assert path == tmp_path / "ep.npz"
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    assert set(data) == set(NPZ_KEYS)
    rec = res.recording
    n = int(DURATION * 120) + 1
    sizes = {"N": n, "K": n - 1, "M": int(DURATION * 5) + 1, "B": int(DURATION * 5)}
    for k, shape in NPZ_KEYS.items():
        assert data[k].shape == tuple(sizes.get(s, s) for s in shape), k
        assert data[k].dtype.kind in "fiU", k
    meta = __import__("json").loads(str(data["meta_json"]))
    assert meta["format"] == ex.NPZ_FORMAT and meta["version"] == ex.NPZ_VERSION
    assert meta["seed"] == SEED == int(data["seed"]) and meta["env_id"] == ENV_ID
    assert meta["imu_rate_hz"] == float(data["imu_rate_hz"]) == 120.0
    assert meta["env_kwargs"]["duration"] == DURATION and meta["aircraft"] == "f16"
    # Increments end at the truth rows (one IMU interval per simulation step here), and the
    # master's error-free increments are the truth rate over each step (JSBSim's rectangular
    # attitude step: the rate at its start): the arrays belong together.
    np.testing.assert_array_equal(data["master_t"], data["truth_t"][1:])
    np.testing.assert_array_equal(data["slave_t"], data["master_t"])
    np.testing.assert_allclose(data["master_dtheta_true"],
                               data["truth_omega_ib_b"][:-1] / 120.0, rtol=0, atol=1e-15)
    # Measured = error-free + small sensor errors (tactical slave, navigation master).
    assert 0 < np.abs(data["slave_dtheta"] - data["slave_dtheta_true"]).max() < 1e-4
    assert 0 < np.abs(data["master_dtheta"] - data["master_dtheta_true"]).max() < 1e-5
    # Mounting truth: C_ms_true = C_ms_nominal exp([mu x]), what the episode measured.
    from alignenv.nav.rotations import dcm_from_rotvec, whole_angle

    np.testing.assert_allclose(data["C_ms_true"],
                               data["C_ms_nominal"] @ dcm_from_rotvec(data["misalignment_true"]),
                               atol=1e-15)
    assert whole_angle(data["C_ms_est_final"].T @ data["C_ms_true"]) == pytest.approx(
        res.final_misalignment, rel=1e-9)
    np.testing.assert_array_equal(data["misalignment_error"], res.series["misalignment"])
    np.testing.assert_array_equal(data["truth_lat"], rec.truth().lat)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", data["truth_C_nb"], [[1, 0, 0]])[:, 2],
                               -np.sin(data["truth_euler"][:, 1]), atol=1e-15)


def test_parser_reads_the_public_example_and_refuses_a_bad_header() -> None:
    text = ("FileType=text/acmi/tacview\nFileVersion=2.2\n// a comment\n"
            "0,ReferenceTime=2011-06-02T05:00:00Z\n0,ReferenceLongitude=41\n"
            "0,ReferenceLatitude=41\n#47.13\n"
            "3000102,T=0.6251307|0.5910417|2000.14,Name=C172,Pilot=A\\, B\n"
            "#47.5\n3000102,T=|0.6|2001|||,Comments=two\\\nlines\n#48\n-3000102\n")
    a = parse_acmi(text)
    assert a.reference_time.hour == 5 and [t for t, _ in a.frames] == [47.13, 47.5, 48.0]
    oid = 0x3000102
    assert a.objects[oid]["Name"] == "C172" and a.objects[oid]["Pilot"] == "A, B"
    assert a.objects[oid]["Comments"] == "two\nlines"
    (_, t1), (_, t2) = a.track(oid)
    assert t1 == pytest.approx({"lon": 41.6251307, "lat": 41.5910417, "alt": 2000.14})
    assert t2["lon"] == pytest.approx(41.6251307) and t2["lat"] == pytest.approx(41.6)
    assert a.removed == [(48.0, oid)]
    with pytest.raises(AcmiFormatError, match="FileType"):
        parse_acmi("FileVersion=2.1\nFileType=text/acmi/tacview\n")


def test_evaluate_export_plan_and_results(episode, tmp_path: Path, capsys) -> None:
    _, res, _ = episode
    out = tmp_path / "exp"
    ns = argparse.Namespace(export=str(out), export_episodes=3, episodes=2, seed=SEED,
                            policies=["baseline:s_turn", "baseline:s_turn"], overwrite=False)
    assert ex.export_plan(argparse.Namespace(export=None)) == 0
    assert ex.export_plan(ns) == 2  # at most --episodes
    written = ex.export_results(ns, {"s_turn": ([res], {}), "s_turn#2": ([res], {})})
    assert sorted(p.name for p in written) == [
        "baseline_s_turn-2_seed7.acmi", "baseline_s_turn-2_seed7.npz",
        "baseline_s_turn_seed7.acmi", "baseline_s_turn_seed7.npz"]
    assert "export: " in capsys.readouterr().out
    with pytest.raises(OutputPathError, match="--export=.*file exists; pass --overwrite"):
        ex.export_plan(ns)
    ns.overwrite = True
    assert ex.export_plan(ns) == 2
    with pytest.raises(ValueError, match="--export-episodes=0 is invalid"):
        ex.export_plan(argparse.Namespace(**{**vars(ns), "export_episodes": 0}))
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputPathError, match="--export="):
        ex.export_plan(argparse.Namespace(**{**vars(ns), "export": str(tmp_path / "file")}))
    with pytest.raises(ValueError, match="record=True"):
        ex.export_episode(run_episode.__doc__, tmp_path / "nothing")


# ------------------------------------------------------------------ alignenv fly
def _fly(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["fly", *argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_fly_maneuvers_are_the_scripted_baselines() -> None:
    from alignenv.evaluation import fly as fly_cli

    assert fly_cli.MANEUVERS == SCRIPTED


@pytest.mark.parametrize("argv, field", [
    (["--duration", "-1"], "--duration=-1.0"),
    (["--duration", "2.1"], "--duration=2.1"),
    (["--duration", "3600.2"], "--duration=3600.2"),
    (["--seed", "-1"], "--seed=-1"),
    (["--aircraft", "nope"], "--aircraft='nope'"),
])
def test_fly_bad_inputs_are_one_line_errors(capsys, argv, field) -> None:
    rc, out, err = _fly(capsys, *argv)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"alignenv fly: error: {field} is invalid")
    if "--aircraft" in argv:
        assert "f16" in err and "c172p" in err  # lists the installed aircraft


def test_fly_checks_every_output_before_flying(capsys, tmp_path: Path, monkeypatch) -> None:
    from alignenv.evaluation import fly as fly_cli

    def no_flight(args):  # pragma: no cover - must not be reached
        raise AssertionError("flew before the output check")

    monkeypatch.setattr(fly_cli, "_fly", no_flight)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "old.acmi").write_text("keep")
    for flag, path, why in [("--plot", tmp_path / "afile" / "f.png", "is not a directory"),
                            ("--acmi", tmp_path / "old.acmi", "pass --overwrite"),
                            ("--npz", tmp_path, "is a directory")]:
        rc, out, err = _fly(capsys, "--duration", "2", flag, str(path))
        assert rc == 2 and out == "" and err.count("\n") == 1, err
        assert err.startswith(f"alignenv fly: error: {flag}=") and why in err
    assert (tmp_path / "old.acmi").read_text() == "keep"


def test_fly_writes_plot_acmi_and_npz_creating_parents(capsys, tmp_path: Path) -> None:
    acmi, npz, png = tmp_path / "a" / "f.acmi", tmp_path / "b" / "f.npz", tmp_path / "c" / "f.png"
    rc, out, err = _fly(capsys, "--duration", "1", "--maneuver", "s_turn", "--seed", "3",
                        "--acmi", str(acmi), "--npz", str(npz), "--plot", str(png))
    assert rc == 0, err
    assert "misalignment" in out and "filter 1-sigma" in out
    assert png.stat().st_size > 0
    a = parse_acmi(acmi.read_text(encoding="utf-8"))
    assert len(a.frames) == 11 and "Sigma_mrad" in a.objects[1]
    with np.load(npz, allow_pickle=False) as z:
        assert z["master_dtheta"].shape == (120, 3) and int(z["seed"]) == 3
    rc, _, err = _fly(capsys, "--duration", "1", "--acmi", str(acmi))
    assert rc == 2 and "--overwrite" in err
    rc, _, err = _fly(capsys, "--duration", "1", "--acmi", str(acmi), "--overwrite")
    assert rc == 0, err


def test_fly_help_and_no_run_command(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["fly", "-h"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text and ":mod:" not in text and "--acmi" in text and "--npz" in text
    with pytest.raises(SystemExit) as e:
        main(["run"])
    assert e.value.code == 2


def test_evaluate_export_cli(capsys, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "exp"
    rc = main(["evaluate", "--policy", "baseline:s_turn", "--episodes", "2", "--env-kwargs",
               '{"duration": 1}', "--export", str(out), "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert sorted(p.name for p in out.iterdir()) == ["baseline_s_turn_seed100000.acmi",
                                                     "baseline_s_turn_seed100000.npz"]
    assert len(parse_acmi((out / "baseline_s_turn_seed100000.acmi").read_text()).frames) == 11
    # Checked before anything flies: an existing export, or a file as the directory.
    from alignenv.evaluation import runner

    def no_run(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("flew before the --export check")

    monkeypatch.setattr(runner, "run_policies", no_run)
    (tmp_path / "afile").write_text("x")
    for target, why in [(out, "pass --overwrite"), (tmp_path / "afile", "not a directory")]:
        rc = main(["evaluate", "--policy", "baseline:s_turn", "--episodes", "1",
                   "--export", str(target)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and "--export=" in err and why in err, err
