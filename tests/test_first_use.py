"""What a new user hit (issue 33): figures in a notebook, output paths checked before the run,
inputs that should not run, Ctrl-C in a sweep, the sweep's progress lines and `jaxad fit
--quick`. Nothing here compiles a simulation: a run that must not start is replaced by one that
fails the test."""

import json
import os
import subprocess
import sys
import warnings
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
    from jaxad import simulate as simulate_module

    def run(*_args, **_kwargs):
        raise AssertionError("bad input reached the run")

    monkeypatch.setattr(simulate_module, "_run", run)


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
