"""What a new user hit (issue 33): figures in a notebook, output paths checked before the run,
inputs that should not run, Ctrl-C in a sweep, the sweep's progress lines and `jaxad fit
--quick`. Nothing here compiles a simulation: a run that must not start is replaced by one that
fails the test."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


# --- figures in a notebook ----------------------------------------------------------------------


def test_importing_the_plots_keeps_the_notebooks_backend():
    """A Jupyter kernel selects its inline backend before the user's imports; importing
    jaxad.plot switched it to Agg, so a notebook showed no figure. Here a non-default backend
    (svg, which needs no display) stands in for the kernel's."""
    script = ("import matplotlib; before = matplotlib.get_backend(); import jaxad.plot; "
              "print(before, matplotlib.get_backend())")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "svg", "PYTHONPATH": str(ROOT)},
                          timeout=120, check=True)
    assert done.stdout.split() == ["svg", "svg"], done.stdout


# --- inputs that ran when they should not --------------------------------------------------------


@pytest.fixture
def never_runs(monkeypatch):
    """Fail the test if a simulation starts."""

    def run(*_args, **_kwargs):
        raise AssertionError("bad input reached the run")

    monkeypatch.setattr("jaxad.simulate.loop.run_batch", run)


def run_main(capsys, *argv):
    """`jaxad.cli.main(argv)` in-process: (exit code, stdout, stderr)."""
    from jaxad import cli

    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("text, fragments", [
    # an empty file ran a 10-s free sphere with no species, exit code 0
    ("", ["the scene is empty", "[species.selectin]", "scene-keys"]),
    ("# only a comment\n\n", ["the scene is empty"]),
    # 1e16 steps: an uncaught OverflowError from JAX (exit code 1, an "invalid run")
    ("[scene]\ndt_s = 1e-15\n", ["scene.dt_s = 1e-15 s", "allowed [1e-09, 0.0001] s"]),
    # accepted, with an estimate of 148 038 s for one cell
    ("[scene]\ndt_s = 1e-10\n[species.selectin]\n", ["scene.dt_s = 1e-10 s",
                                                      "allowed [1e-09, 0.0001] s"]),
    ('[scene]\nintegrator = "explicit"\ndt_s = 1e-12\n', ["allowed [1e-09, 1e-06] s"]),
    # dt in range, but 1e10 steps: more than the int32 step counter holds
    ("[scene]\ndt_s = 1e-9\nduration_s = 10.0\n",
     ["scene.duration_s / scene.dt_s", "1e+10 steps", "2**31 - 1",
      "scene.dt_s in [4.66e-09, 0.0001] s", "scene.duration_s ≤ 2.15 s"]),
])
def test_scenes_that_should_not_run_exit_2(capsys, tmp_path, never_runs, text, fragments):
    path = tmp_path / "scene.toml"
    path.write_text(text, encoding="utf-8")
    code, out, err = run_main(capsys, "simulate", path, "--quiet")
    assert (code, out) == (2, "")
    assert err.startswith("jaxad: error:") and "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


def test_the_step_bounds_hold_at_their_edges():
    """The smallest dt and the most steps are allowed; one step more is not."""
    from jaxad.scene import DT_MIN_S, MAX_TOTAL_STEPS, SceneError, check_total_steps, parse_scene

    assert parse_scene(f"[scene]\ndt_s = {DT_MIN_S!r}\nduration_s = 1.0\n").total_steps == 10**9
    assert check_total_steps(MAX_TOTAL_STEPS * 5e-5, 5e-5) == MAX_TOTAL_STEPS == 2**31 - 1
    with pytest.raises(SceneError, match="scene.duration_s / scene.dt_s"):
        check_total_steps((MAX_TOTAL_STEPS + 1) * 5e-5, 5e-5)
    # the longest duration at the default dt is within the bound
    assert parse_scene("[scene]\nduration_s = 1e5\n").total_steps == 2 * 10**9


@pytest.mark.parametrize("change, fragments", [
    (dict(dt_s=1e-12), ["scene.dt_s = 1e-12", "[1e-09, 0.0001] s"]),
    (dict(dt_s=1e-9), ["scene.duration_s / scene.dt_s", "1e+10 steps"]),
])
def test_a_scene_changed_in_python_is_bounded_too(never_runs, change, fragments):
    from jaxad.scene import parse_scene
    from jaxad.simulate import simulate
    from jaxad.validation import ParameterError

    scene = parse_scene("[scene]\nduration_s = 10.0\n[species.selectin]\n")
    with pytest.raises(ParameterError) as caught:
        simulate(scene.with_static(**change))
    for fragment in fragments:
        assert fragment in str(caught.value), (fragment, str(caught.value))


def test_a_folder_given_as_the_scene_is_named(capsys, tmp_path):
    """It gave a raw "[Errno 21] Is a directory"."""
    code, out, err = run_main(capsys, "simulate", tmp_path)
    assert (code, out) == (2, "")
    assert f"{str(tmp_path)!r} is a folder, not a scene file" in err
    assert "two_receptor" in err and "Errno" not in err
    code, _, err = run_main(capsys, "sweep", tmp_path, "--out", tmp_path / "store")
    assert code == 2 and "is a folder, not a scene file" in err and "Errno" not in err
    assert not (tmp_path / "store").exists()


# --- output paths are checked before the run, and nothing computed is lost ----------------------

SCENE = "[scene]\nduration_s = 0.002\ndt_s = 2e-5\n[species.selectin]\n"
SWEEP = """
[scene]
duration_s = 0.2
dt_s = 2e-5
chunk_steps = 5000
effects = ["gravity", "repulsion"]
[species.selectin]
[sweep]
seeds = 3
chunk_cells = 3
capacity_buckets = 2
species.selectin.wall_density_per_um2 = [1, 30]
flow.shear_rate_per_s = [50, 100]
"""
DATA = ("source,genotype,mean_um_per_s,sem_um_per_s,wall_shear_rate_per_s,note\n"
        "a,CD18-/-,20,2,100,\n")


@pytest.fixture
def files(tmp_path):
    """A scene, a sweep scene, a data CSV and an existing regular file, in `tmp_path`."""
    paths = {"scene": tmp_path / "scene.toml", "sweep": tmp_path / "sweep.toml",
             "data": tmp_path / "data.csv", "file": tmp_path / "afile"}
    for name, text in (("scene", SCENE), ("sweep", SWEEP), ("data", DATA), ("file", "x")):
        paths[name].write_text(text, encoding="utf-8")
    return paths


@pytest.fixture
def nothing_runs(monkeypatch, never_runs):
    """Fail the test if a simulation, a sweep's chunk or a fit starts."""
    from jaxad import fit, sweep

    def refuse(*_args, **_kwargs):
        raise AssertionError("an output path that cannot be written reached the run")

    monkeypatch.setattr(sweep.execute, "run_stored_chunk", refuse)
    monkeypatch.setattr(fit, "fit", refuse)


@pytest.mark.parametrize("command, fragments", [
    # ran the whole simulation, then failed and printed no statistics
    (["simulate", "{scene}", "--trajectory", "{tmp}/nodir/x.csv"],
     ["--trajectory", "nodir/x.csv", "the folder", "does not exist"]),
    (["simulate", "{scene}", "--trajectory", "{tmp}"], ["--trajectory", "is a folder"]),
    # failed after the whole fit, and the JSON report was lost
    (["fit", "{data}", "--quick", "--out", "{file}"],
     ["--out", "afile", "is an existing file, not a folder"]),
    (["fit", "{data}", "--quick", "--out", "{file}/fit"], ["--out", "lies under the file"]),
    # a raw "[Errno 17] File exists"
    (["sweep", "{sweep}", "--out", "{file}"], ["--out", "is an existing file, not a folder"]),
    (["diagram", "--scene", "{sweep}", "--out", "{file}"],
     ["--out", "is an existing file, not a folder"]),
])
def test_an_output_path_that_cannot_be_written_is_refused_before_the_run(
        capsys, files, tmp_path, nothing_runs, command, fragments):
    names = {**{name: str(path) for name, path in files.items()}, "tmp": str(tmp_path)}
    code, out, err = run_main(capsys, *(part.format(**names) for part in command), "--quiet")
    assert (code, out) == (2, "")
    assert err.startswith("jaxad: error:") and "Errno" not in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)


def test_an_output_folder_is_created_before_the_run(capsys, files, tmp_path, monkeypatch):
    """A missing --out folder (with its parents) is made before the fit starts."""
    from jaxad import fit

    out = tmp_path / "new" / "fit"
    seen = []
    monkeypatch.setattr(fit, "fit", lambda *a, **k: seen.append(out.is_dir()) or 1 / 0)
    with pytest.raises(ZeroDivisionError):
        run_main(capsys, "fit", files["data"], "--quick", "--out", out, "--quiet")
    assert seen == [True]


def test_a_fit_whose_figures_cannot_be_written_still_reports(capsys, files, tmp_path,
                                                             monkeypatch):
    """If writing fails after the fit (a full disk), the report still reaches stdout and
    fit.json, and the error names --out."""
    from jaxad import fit, plot

    row = {"row": 1, "label": "a", "settings": {}, "measured_um_per_s": 20.0,
           "sigma_um_per_s": 2.0, "simulated_um_per_s": 19.0, "simulated_sem_um_per_s": 1.0}
    report = {"fitted": {"selectin.density_per_um2": {"value": 42.0}}, "measurements": [row],
              "loss_history": [1.0]}
    monkeypatch.setattr(fit, "fit", lambda *a, **k: dict(report))

    def full_disk(*_args, **_kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plot, "save", full_disk)
    code, out, err = run_main(capsys, "fit", files["data"], "--quick", "--out", tmp_path / "f",
                              "--quiet")
    assert code == 2
    assert json.loads(out)["fitted"] == report["fitted"]
    assert json.loads((tmp_path / "f" / "fit.json").read_text())["fitted"] == report["fitted"]
    assert "--out" in err and "No space left on device" in err and "stdout" in err


def test_a_trajectory_that_cannot_be_written_after_the_run_keeps_the_statistics(
        capsys, files, tmp_path, monkeypatch):
    from jaxad import analysis, cli
    from jaxad import simulate as simulate_module

    statistics = {"valid": True, "velocity_ratio": 0.25, "state": "rolling"}
    monkeypatch.setattr(simulate_module, "simulate", lambda *a, **k: None)
    monkeypatch.setattr(analysis, "summary", lambda result: dict(statistics))

    def full_disk(*_args, **_kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli, "_write_trajectory", full_disk)
    code, out, err = run_main(capsys, "simulate", files["scene"], "--json", "--quiet",
                              "--trajectory", tmp_path / "x.csv")
    assert code == 2
    assert json.loads(out) == statistics
    assert "--trajectory" in err and "No space left on device" in err


# --- Ctrl-C ---------------------------------------------------------------------------------------


def test_ctrl_c_in_a_sweep_says_how_to_resume(capsys, files, tmp_path, monkeypatch):
    """It printed a 40-line traceback; now one line, exit code 130 (128 + SIGINT)."""
    from jaxad import sweep

    def interrupt(*_args, **_kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep.execute, "run_stored_chunk", interrupt)
    out = tmp_path / "store"
    code, printed, err = run_main(capsys, "sweep", files["sweep"], "--out", out, "--quiet")
    assert (code, printed) == (130, "")
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "interrupted" in err and "rerun the same command to resume" in err
    assert str(out) in err
    assert (out / "manifest.json").is_file(), "the store it resumes from is there"


# --- the sweep's progress lines -------------------------------------------------------------------


class _Log:
    """A stream that is not a terminal (plain lines), keeping what was written."""

    def __init__(self):
        self.text = ""

    def write(self, text):
        self.text += text

    def flush(self):
        pass


def _fake_sweep_run(monkeypatch, tmp_path, done=(), compile_s=30.0):
    """Run SWEEP (4 chunks in 2 capacity buckets) through `jaxad.sweep.run` with chunks that
    take no time but `compile_s` of compiling on each bucket's first chunk here, the chunks
    in `done` already finished; returns (the plan, the log, what the log held as each chunk
    started)."""
    from jaxad import sweep

    parsed = sweep.parse_sweep(SWEEP)
    out = tmp_path / "store"
    plan = sweep.open_store(parsed, out)["plan"]
    log, seen, compiled = _Log(), [], set()
    # a fresh process: no bucket's program has run yet (another test here may have run SWEEP's)
    monkeypatch.setattr(sweep.execute, "_PROGRAMS_RUN", set())

    def run_stored_chunk(_out, index, _progress=False):
        seen.append(log.text)
        bucket = plan["chunks"][index]["bucket"]
        first = bucket not in compiled
        compiled.add(bucket)
        return {"cells": len(plan["chunks"][index]["cells"]), "resumed_share": 0.0,
                "wall_time_s": (compile_s if first else 0.0) + 1e-6,
                "compile_time_s": compile_s if first else 0.0}

    monkeypatch.setattr(sweep.execute, "run_stored_chunk", run_stored_chunk)
    monkeypatch.setattr(sweep.execute, "chunk_done", lambda _out, index, **_: index in done)
    monkeypatch.setattr(sweep.entry, "assemble", lambda _out: None)
    sweep.run(parsed, out, stream=log)
    return plan, log.text, seen


def _seconds_left(line):
    return float(line.rsplit("~", 1)[1].split(" s left")[0])


def test_the_sweeps_time_left_counts_the_compiling_to_come(monkeypatch, tmp_path):
    """It left compiling out: "~4 s left" at 34 s, done at 63 s, while the second capacity
    bucket's program compiled. Chunks here take no time but 30 s of compiling per bucket: after
    the first bucket's chunks the second bucket's compile is still to come."""
    plan, text, _ = _fake_sweep_run(monkeypatch, tmp_path)
    buckets = [chunk["bucket"] for chunk in plan["chunks"]]
    assert len(set(buckets)) == 2 and buckets == sorted(buckets), buckets
    ends = [line for line in text.splitlines() if "s compiling), ~" in line]
    assert len(ends) == 4
    first_bucket = buckets.count(buckets[0])
    for number, line in enumerate(ends, start=1):
        # the second bucket's 30 s (the measured compile) until its first chunk has run
        expected = 30.0 if number <= first_bucket else 0.0
        assert _seconds_left(line) == pytest.approx(expected, abs=1.0), (number, line)


def test_a_resumed_sweep_numbers_its_chunks_against_the_whole_plan(monkeypatch, tmp_path):
    """A resumed run called its one chunk left "1/1" where it is 2 of 2; here 3 of 4 are left."""
    _, text, _ = _fake_sweep_run(monkeypatch, tmp_path, done=(0,))
    assert "4 chunks of 2 capacity bucket(s); 1 already done" in text
    ends = [line for line in text.splitlines() if "s compiling), ~" in line]
    assert [line.split()[3] for line in ends] == ["2/4", "3/4", "4/4"]
    assert "(12/12 cells)" in ends[-1]


def test_a_line_says_when_each_chunk_starts_and_whether_it_compiles(monkeypatch, tmp_path):
    """35 s passed with no output while a resumed run compiled its chunk: each chunk now says
    it started, before it runs, and whether it compiles first."""
    plan, text, seen = _fake_sweep_run(monkeypatch, tmp_path)
    starts = [line for line in text.splitlines() if "cells): " in line]
    assert len(starts) == 4 == len(seen)
    for number, (line, before) in enumerate(zip(starts, seen, strict=True), start=1):
        assert line in before, "the start line is written before the chunk runs"
        assert line.startswith(f"[jaxad sweep] chunk {number}/4 (3 cells): ")
        first_of_bucket = number == 1 or (plan["chunks"][number - 1]["bucket"]
                                          != plan["chunks"][number - 2]["bucket"])
        assert ("compiling its program" in line) == first_of_bucket, line
    assert "(~15 s)" in starts[0], "before any compile is measured: COMPILE_ESTIMATE_S"


# --- jaxad fit --quick ----------------------------------------------------------------------------


def test_fit_quick_is_named_a_smoke_test_in_its_help(capsys):
    """Its loss rose from 19 to 72 in 8 steps and it returned its start, while --help called
    it "short runs, few steps"."""
    from jaxad import cli

    with pytest.raises(SystemExit) as exited:
        cli.main(["fit", "--help"])
    assert exited.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--quick a smoke test of the pipeline, not a fit" in text
    assert "it may return its start" in text


