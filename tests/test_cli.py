"""The command line: `jaxad simulate SCENE.toml [--json] [--trajectory OUT.csv]`.

Runs are tiny (2 ms of simulated time) and share one static config, so the compiled chunk is
reused between tests; bad inputs are checked in-process through `jaxad.cli.main`'s return value,
plus a few real processes for the exit code.
"""

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxad
from jaxad import cli
from jaxad import progress as progress_module
from jaxad.analysis import FIRM_ADHESION_RATIO, NO_ADHESION_RATIO, STATES, classify
from jaxad.scene import (
    CALIBRATED_BOND_STIFFNESS_DYN_PER_CM,
    SPECIES_DEFAULTS,
    SceneError,
    example_scene_path,
    load_scene,
    shipped_scene_names,
)

DURATION_S = 0.002
BASE_SCENE = f"""
[scene]
duration_s = {DURATION_S}
dt_s = 2e-5
seed = 0

[species.selectin]
[species.integrin]
"""

JSON_KEYS = {
    "mean_velocity_um_per_s", "hydrodynamic_velocity_um_per_s", "velocity_ratio", "state",
    "paused_fraction", "mean_bonds", "overflow", "dt_s",
}


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenes") / "base.toml"
    path.write_text(BASE_SCENE, encoding="utf-8")
    return path


def run_main(capsys, *argv):
    """`jaxad.cli.main(argv)` in-process: (exit code, stdout, stderr)."""
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def run_json(capsys, *argv):
    code, out, err = run_main(capsys, *argv, "--json")
    assert code == 0, err
    assert out.count("\n") == 1 and out.endswith("\n"), "expected exactly one line of JSON"
    return json.loads(out), err


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], float)


# --- a run ------------------------------------------------------------------------------------


def test_json_report(capsys, scene_path, tmp_path):
    report, _ = run_json(capsys, "simulate", scene_path, "--trajectory", tmp_path / "x.csv",
                         "--quiet")
    assert JSON_KEYS <= set(report)
    mean, hydro = report["mean_velocity_um_per_s"], report["hydrodynamic_velocity_um_per_s"]
    assert math.isfinite(mean) and hydro > 0
    assert report["velocity_ratio"] == pytest.approx(mean / hydro, rel=1e-12)
    assert report["state"] in STATES
    assert report["state"] == classify(report["velocity_ratio"])
    assert 0.0 <= report["paused_fraction"] <= 1.0
    assert set(report["mean_bonds"]) == {"selectin", "integrin"}
    assert all(value >= 0 for value in report["mean_bonds"].values())
    assert report["overflow"] is False
    assert report["duration_s"] == DURATION_S and report["seed"] == 0
    # V_H is the scene's free-sphere velocity at the gravity-repulsion equilibrium
    expected = float(load_scene(scene_path).parameters().hydrodynamic_velocity_um_per_s())
    assert hydro == pytest.approx(expected, rel=1e-5)
    assert 0 < hydro < 100.0 * 5.0  # below G·a, the velocity of the fluid at the centre


def test_trajectory_csv(capsys, scene_path, tmp_path):
    out_csv = tmp_path / "trajectory.csv"
    report, _ = run_json(capsys, "simulate", scene_path, "--trajectory", out_csv, "--quiet")
    assert report["trajectory_csv"] == str(out_csv)
    header, data = read_csv(out_csv)
    assert header == ["time_s", "distance_um", "tip_gap_um", "bonds_selectin", "bonds_integrin"]
    assert data.shape == (round(DURATION_S / 1e-3), len(header))  # one sample per millisecond
    np.testing.assert_allclose(data[:, 0], [1e-3, 2e-3], rtol=1e-9)
    assert np.all(np.isfinite(data))
    assert np.all(np.diff(data[:, 1]) >= 0) and data[-1, 1] > 0
    for column, name in ((3, "selectin"), (4, "integrin")):
        bonds = data[:, column]
        assert np.all(bonds == np.round(bonds)) and np.all(bonds >= 0)
        assert np.all(bonds <= report["max_bonds"][name])
    last_distance = data[-1, 1]
    assert data[-1, 0] == pytest.approx(DURATION_S, rel=1e-9)
    assert last_distance / DURATION_S == pytest.approx(report["mean_velocity_um_per_s"],
                                                       rel=1e-6)


def test_text_report_matches_json(capsys, scene_path, tmp_path):
    out_csv = tmp_path / "t.csv"
    report, _ = run_json(capsys, "simulate", scene_path, "--trajectory", out_csv, "--quiet")
    code, out, err = run_main(capsys, "simulate", scene_path, "--trajectory", out_csv, "--quiet")
    assert code == 0, err
    lines = {line.split("  ")[0]: line for line in out.splitlines()}

    def number(label):
        match = re.search(r"\s(-?[0-9.]+(?:e[-+]?\d+)?)\b", lines[label][len(label):])
        assert match, lines[label]
        return match.group(1)

    assert number("time step") == f"{report['dt_s']:g}"
    assert "µm/s" in lines["mean velocity"]
    assert number("mean velocity") == f"{report['mean_velocity_um_per_s']:.4g}"
    assert "V_H" in lines["hydrodynamic velocity"]
    assert number("hydrodynamic velocity") == f"{report['hydrodynamic_velocity_um_per_s']:.4g}"
    assert number("V/V_H") == f"{report['velocity_ratio']:.4g}"
    assert lines["state"].split()[-1] == report["state"]
    assert number("paused fraction") == f"{report['paused_fraction']:.3f}"
    for name in ("selectin", "integrin"):
        line = next(line for line in out.splitlines() if line.startswith(f"mean bonds {name}"))
        assert f"{report['mean_bonds'][name]:.3f}" in line
    assert lines["overflow"].split()[1] == str(report["overflow"])
    assert str(out_csv) in lines["trajectory"]


def test_progress_on_stderr(capsys, scene_path, tmp_path, monkeypatch):
    monkeypatch.setattr(progress_module, "PROGRESS_AFTER_S", 0.0)
    out_csv = tmp_path / "p.csv"
    report, err = run_json(capsys, "simulate", scene_path, "--trajectory", out_csv)
    assert "[jaxad]" in err and "100.0%" in err
    assert f"{DURATION_S:.3g}/{DURATION_S:.3g} s simulated" in err
    assert report["state"] in STATES  # stdout is still one JSON object
    _, err = run_json(capsys, "simulate", scene_path, "--trajectory", out_csv, "--quiet")
    assert err == ""


def test_seed_override(capsys, scene_path, tmp_path):
    # --trajectory only so that the compiled chunk of the other tests is reused
    report, _ = run_json(capsys, "simulate", scene_path, "--seed", "3", "--quiet",
                         "--trajectory", tmp_path / "s.csv")
    assert report["seed"] == 3
    assert report["velocity_ratio"] == pytest.approx(
        report["mean_velocity_um_per_s"] / report["hydrodynamic_velocity_um_per_s"], rel=1e-12)
    assert report["state"] == classify(report["velocity_ratio"])


def shortened(monkeypatch, duration_s=DURATION_S):
    """Make the CLI load scenes with a shorter duration (the shipped ones run 1 s and 10 s)."""
    real = cli.load_scene
    loaded = []

    def load(path):
        scene = real(path)
        loaded.append(Path(scene.source))
        return scene.replace(duration_s=duration_s)

    monkeypatch.setattr(cli, "load_scene", load)
    return loaded


def test_shipped_scene_names(capsys, scene_path, tmp_path, monkeypatch):
    for name in ("two_receptor", "selectin_rolling"):
        assert load_scene(name).source == str(example_scene_path(name))
        assert example_scene_path(name).is_file()
    assert load_scene(str(scene_path)).source == str(scene_path)

    default_dt = tmp_path / "default_dt.toml"  # the base scene at the default dt, as shipped
    default_dt.write_text(BASE_SCENE.replace("dt_s = 2e-5\n", ""), encoding="utf-8")
    base, _ = run_json(capsys, "simulate", default_dt, "--trajectory", tmp_path / "a.csv",
                       "--quiet")
    loaded = shortened(monkeypatch)
    shipped, _ = run_json(capsys, "simulate", "two_receptor", "--trajectory",
                          tmp_path / "b.csv", "--quiet")
    assert loaded == [example_scene_path("two_receptor")]
    # two_receptor spells out the defaults that the base scene leaves out: the same run
    for key in ("mean_velocity_um_per_s", "hydrodynamic_velocity_um_per_s", "mean_bonds",
                "state", "paused_fraction", "overflow"):
        assert shipped[key] == base[key], key
    # selectin_rolling (selectin only) would compile another step: check only that main loads
    # the shipped file, stopping right after
    def load_and_stop(path):
        loaded.append(Path(load_scene(path).source))
        raise SceneError("stopped by the test")

    monkeypatch.setattr(cli, "load_scene", load_and_stop)
    code, _, err = run_main(capsys, "simulate", "selectin_rolling")
    assert code == 2 and "stopped by the test" in err
    assert loaded[-1] == example_scene_path("selectin_rolling")


@pytest.mark.slow  # compiles another chunk length
def test_trajectory_when_duration_is_not_a_multiple_of_the_interval(capsys, tmp_path):
    path = tmp_path / "odd.toml"
    path.write_text(BASE_SCENE.replace(f"duration_s = {DURATION_S}", "duration_s = 0.0025"),
                    encoding="utf-8")
    out_csv = tmp_path / "odd.csv"
    report, _ = run_json(capsys, "simulate", path, "--trajectory", out_csv, "--quiet")
    _, data = read_csv(out_csv)
    assert data[-1, 0] == pytest.approx(0.0025, rel=1e-9)
    assert data[-1, 1] / 0.0025 == pytest.approx(report["mean_velocity_um_per_s"], rel=1e-6)


# --- bad input: exit code 2, the message on stderr --------------------------------------------


@pytest.mark.parametrize(
    "text, fragments",
    [
        ("[scene]\nduration_s = 0.002\ndt_s = 1e-3\n", ["scene.dt_s", "[1e-09, 0.0001] s"]),
        ('[scene]\nintegrator = "explicit"\ndt_s = 1e-5\n', ["scene.dt_s", "[1e-09, 1e-06] s"]),
        ("[scene]\nspeed = 1\n", ["scene.speed", "duration_s"]),
        ("[species.selectin]\nkr0_per_s = nan\n", ["species.selectin.kr0_per_s", "(0, 1e+06]"]),
        ("[species.integrin]\nkr0_per_s = -0.1\n", ["species.integrin.kr0_per_s", "(0, 1e+06]"]),
        ("[species.cadherin]\n", ["cadherin", "selectin, integrin"]),
        ("[scene]\ncapacity = 64.5\n", ["scene.capacity", "[1, 65536]"]),
        ("[flow]\nshear_rate_per_s = true\n", ["flow.shear_rate_per_s", "(0, 100000] 1/s"]),
        ('[scene]\neffects = ["wind"]\n', ["scene.effects", "'wind'", "gravity"]),
        ("[scene]\nduration_s = 1e-6\n", ["scene.duration_s", "scene.dt_s"]),
        ("[scene\n", ["not valid TOML"]),
    ],
)
def test_bad_scene_exits_2(capsys, tmp_path, text, fragments):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    code, out, err = run_main(capsys, "simulate", path, "--json")
    assert code == 2
    assert out == ""
    assert err.startswith("jaxad: error:")
    for fragment in fragments:
        assert fragment in err, f"{fragment!r} not in {err!r}"


def test_missing_scene_exits_2(capsys, tmp_path):
    missing = tmp_path / "missing.toml"
    code, out, err = run_main(capsys, "simulate", missing)
    assert (code, out) == (2, "")
    assert "jaxad: error:" in err and str(missing) in err
    code, _, err = run_main(capsys, "simulate", "no_such_shipped_scene")
    assert code == 2 and "no_such_shipped_scene" in err


def test_misspelt_shipped_scene_lists_the_shipped_ones(capsys):
    code, out, err = run_main(capsys, "simulate", "two_recepter")
    assert (code, out) == (2, "")
    assert "Did you mean 'two_receptor'?" in err
    assert "Shipped scenes: " + ", ".join(shipped_scene_names()) in err
    assert "selectin_rolling" in shipped_scene_names()
    assert "Errno" not in err


def test_help_and_version(capsys):
    with pytest.raises(SystemExit) as exited:
        cli.main(["--help"])
    assert exited.value.code == 0
    text = capsys.readouterr().out
    assert "layer" not in text and "shear flow" in text and "scene-keys" in text
    with pytest.raises(SystemExit) as exited:
        cli.main(["--version"])
    assert exited.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxad {jaxad.__version__}"


@pytest.mark.parametrize("seed", ["-1", "2147483648", "99999999999"])
def test_out_of_range_seed_exits_2(capsys, scene_path, seed):
    code, out, err = run_main(capsys, "simulate", scene_path, "--seed", seed)
    assert (code, out) == (2, "")
    assert "--seed" in err and "[0, 2147483647]" in err


@pytest.mark.parametrize("argv", [
    ["simulate", "x.toml", "--seed", "abc"],
    ["simulate", "x.toml", "--seed", "1.5"],
    ["simulate"],
    ["frobnicate"],
    [],
])
def test_bad_arguments_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as exited:
        cli.main(argv)
    assert exited.value.code == 2
    assert capsys.readouterr().err.strip()


def test_scene_keys(capsys):
    code, out, _ = run_main(capsys, "scene-keys")
    assert code == 0
    for key in ("scene.dt_s", "scene.integrator", "flow.shear_rate_per_s",
                "species.NAME.kr0_per_s", "analysis.pause_window_s"):
        assert f"| {key} |" in out
    # the species names, and each species' own default numbers
    assert "selectin, integrin" in out and "SPECIES_DEFAULTS" not in out
    # preset-dependent defaults are shown as the presets' values, not as a reference
    assert "preset's" not in out
    stiffness = next(line for line in out.splitlines()
                     if "| species.NAME.bond_stiffness_dyn_per_cm |" in line)
    for name, value in CALIBRATED_BOND_STIFFNESS_DYN_PER_CM.items():
        assert f"{name} {value:g}" in stiffness
    depletion = next(line for line in out.splitlines() if "| model.depletion |" in line)
    assert "calibrated: 'contact_disk'" in depletion and "literal: 'all_bonds'" in depletion
    for name, defaults in SPECIES_DEFAULTS.items():
        for key, value in defaults.items():
            row = next(line for line in out.splitlines() if f"| species.NAME.{key} |" in line)
            assert f"{name} {value:g}" in row, (name, key, row)


@pytest.mark.integration  # the CLI as processes
def test_real_exit_codes(tmp_path):
    """Run a few bad inputs as real processes (concurrently: each pays JAX's start-up)."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene]\ndt_s = 1e-3\n", encoding="utf-8")
    module = [sys.executable, "-m", "jaxad.cli"]
    script = Path(sys.executable).with_name("jaxad")  # the console script, where installed
    console = [str(script)] if script.exists() else module
    commands = {
        "scene error": (module + ["simulate", str(bad), "--json"],
                        ["scene.dt_s", "[1e-09, 0.0001] s"]),
        "missing file": (console + ["simulate", str(tmp_path / "missing.toml")],
                         ["missing.toml"]),
        "bad seed": (module + ["simulate", str(bad), "--seed", "abc"], ["--seed"]),
    }
    environment = {**os.environ, "JAX_PLATFORMS": "cpu"}
    processes = {
        name: subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=environment, cwd=tmp_path)
        for name, (command, _) in commands.items()
    }
    for name, process in processes.items():
        out, err = process.communicate(timeout=120)
        assert process.returncode == 2, (name, out, err)
        assert out == "", name
        assert "Traceback" not in err, (name, err)
        for fragment in commands[name][1]:
            assert fragment in err, (name, fragment, err)


# --- classification thresholds ------------------------------------------------------------------


def test_classify_thresholds():
    assert (NO_ADHESION_RATIO, FIRM_ADHESION_RATIO) == (0.5, 0.02)
    assert STATES == ("no_adhesion", "rolling", "firm_adhesion")
    assert classify(1.0) == "no_adhesion"
    assert classify(np.nextafter(0.5, 1.0)) == "no_adhesion"
    assert classify(0.5) == "rolling"  # V ≤ 0.5 V_H rolls
    assert classify(np.nextafter(0.5, 0.0)) == "rolling"
    assert classify(np.nextafter(0.02, 1.0)) == "rolling"
    assert classify(0.02) == "firm_adhesion"  # V ≤ 0.02 V_H is firm adhesion
    assert classify(0.0) == "firm_adhesion"
    assert classify(-0.1) == "firm_adhesion"
    assert classify(2.0) == "no_adhesion"
    assert isinstance(classify(0.3), str)
    names = classify(np.array([0.9, 0.5, 0.3, 0.02, 0.01]))
    assert list(names) == ["no_adhesion", "rolling", "rolling", "firm_adhesion", "firm_adhesion"]
    assert classify(np.array([[0.6], [0.1]])).shape == (2, 1)
