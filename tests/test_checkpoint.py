"""Checkpoints inside a run (`jaxad.checkpoint`): a run interrupted after a checkpoint and
rerun ends with exactly the uninterrupted result, growth of its sizes included; a checkpoint
of another run, or a damaged one, is set aside and never changes a result; and a sweep killed
(kill -9) inside a chunk resumes that chunk from its checkpoint to the identical dataset.

Equality is exact: the rerun steps the same float operations from the saved state (the
cells' random numbers depend on seed and event count only, `jaxad.simulate` docstring), and
the host-side sums are restored as saved.
"""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from test_sweep import SWEEP, environment

from jaxad import checkpoint as checkpoint_module
from jaxad import sweep
from jaxad.checkpoint import Checkpoint
from jaxad.scene import parse_scene
from jaxad.simulate import simulate, sized_static

# 600 steps of 3e-5 s in 3 blocks, sized as `jaxad.simulate` would but with 2 selectin slots,
# far below the ~15 bonds of 100 /µm², so the first block grows the capacity in place before
# the first checkpoint
_SCENE = parse_scene("""
[scene]
duration_s = 0.018
dt_s = 3e-5
chunk_steps = 200
effects = ["gravity", "repulsion", "trajectory"]
[species.selectin]
wall_density_per_um2 = 100.0
""")
SCENE = _SCENE.replace(static=sized_static(_SCENE, _SCENE.parameters()).with_capacities(2))
SEEDS = [3, 4, 5]
FIELDS = ("mean_velocity_um_per_s", "paused_fraction", "windows", "velocity_histogram",
          "flags", "capacity_growths", "capacity")
PER_SPECIES = ("mean_bonds", "max_bonds", "formations", "breakages", "mean_lifetime_s")


class _Interrupted(Exception):
    pass


def _interrupt_after(steps):
    def report(done_steps, total_steps):
        if done_steps >= steps:
            raise _Interrupted(done_steps)
    return report


def _assert_same_result(actual, expected):
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(actual, field), getattr(expected, field), field)
    for field in PER_SPECIES:
        np.testing.assert_array_equal(getattr(actual, field)["selectin"],
                                      getattr(expected, field)["selectin"], field)
    assert actual.trajectory.keys() == expected.trajectory.keys()
    for key, values in expected.trajectory.items():
        np.testing.assert_array_equal(actual.trajectory[key], values, key)
    assert actual.final_static == expected.final_static


@pytest.fixture(scope="module")
def uninterrupted():
    return simulate(SCENE, seeds=SEEDS, fixed_sizes=True)


def test_an_interrupted_run_resumes_to_the_uninterrupted_result(uninterrupted, tmp_path,
                                                                capsys):
    assert uninterrupted.final_static.capacity > 2, "the run must grow before its checkpoint"
    path = tmp_path / "run.checkpoint"
    with pytest.raises(_Interrupted):
        simulate(SCENE, seeds=SEEDS, fixed_sizes=True, progress=_interrupt_after(400),
                 checkpoint=Checkpoint(path, interval_s=0.0))
    assert path.exists()
    reported = []
    resumed = simulate(SCENE, seeds=SEEDS, fixed_sizes=True, checkpoint=path,
                       progress=lambda done, total: reported.append(done))
    assert reported == [600], "the rerun started from the checkpoint after step 400"
    assert "resuming" in capsys.readouterr().err
    _assert_same_result(resumed, uninterrupted)


def test_a_short_run_writes_no_checkpoint(tmp_path):
    path = tmp_path / "run.checkpoint"
    simulate(SCENE, seeds=SEEDS, fixed_sizes=True, checkpoint=path)
    assert not path.exists(), "a run shorter than CHECKPOINT_INTERVAL_S writes nothing"
    assert checkpoint_module.CHECKPOINT_INTERVAL_S >= 60


def test_the_fingerprint_is_the_same_in_every_process():
    """Sets (the scene's effects) are ordered by Python's per-process hash seed: a fingerprint
    taken from their repr would refuse every checkpoint written by another process."""
    script = ("from jaxad.checkpoint import fingerprint; from jaxad.scene import parse_scene; "
              "print(fingerprint(parse_scene('[scene]\\neffects = [\"gravity\", "
              "\"repulsion\", \"trajectory\"]').static))")
    prints = {subprocess.run([sys.executable, "-c", script], env=environment(
        PYTHONHASHSEED=str(hash_seed)), capture_output=True, text=True, check=True).stdout
              for hash_seed in (1, 2, 3)}
    assert len(prints) == 1


@pytest.mark.parametrize("damage", ["other seeds", "truncated"])
def test_a_foreign_or_damaged_checkpoint_is_set_aside(uninterrupted, tmp_path, capsys,
                                                      damage):
    path = tmp_path / "run.checkpoint"
    seeds = [9, 9, 9] if damage == "other seeds" else SEEDS
    with pytest.raises(_Interrupted):
        simulate(SCENE, seeds=seeds, fixed_sizes=True, progress=_interrupt_after(200),
                 checkpoint=Checkpoint(path, interval_s=0.0))
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    result = simulate(SCENE, seeds=SEEDS, fixed_sizes=True, checkpoint=path)
    message = capsys.readouterr().err
    assert "not used" in message and ("another run" if damage == "other seeds"
                                      else "cannot be read") in message
    assert not path.exists() and path.with_name(path.name + ".stale").exists()
    _assert_same_result(result, uninterrupted)


@pytest.mark.integration  # a process killed with kill -9
def test_a_sweep_killed_inside_a_chunk_resumes_it_from_its_checkpoint(tmp_path, capsys):
    """kill -9 once the first chunk's checkpoint (after its first of two blocks) is on disk;
    the rerun resumes that chunk from step 5000 and assembles the uninterrupted dataset."""
    scene_path = tmp_path / "sweep.toml"
    scene_path.write_text(SWEEP, encoding="utf-8")
    out, reference_out = tmp_path / "store", tmp_path / "reference"
    reference = sweep.run(sweep.parse_sweep(SWEEP), reference_out, progress=False)
    script = ("import sys; import jaxad.checkpoint as c; c.CHECKPOINT_INTERVAL_S = 0.0; "
              "from jaxad import sweep; "
              "sweep.run(sweep.parse_sweep(open(sys.argv[1]).read()), sys.argv[2], "
              "progress=False)")
    process = subprocess.Popen([sys.executable, "-c", script, str(scene_path), str(out)],
                               env=environment(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    checkpoint = sweep.checkpoint_path(out, 0)
    deadline = time.monotonic() + 240
    while not checkpoint.exists() and process.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint written in time"
        time.sleep(0.01)
    process.kill()
    process.wait()
    assert process.returncode == -9, process.stderr.read().decode()
    assert not sweep.chunk_done(out, 0), "kill -9 should land inside the first chunk"
    resumed = sweep.run(sweep.parse_sweep(SWEEP), out, progress=False)
    message = capsys.readouterr().err
    assert "resuming" in message and "step 5000 of 10000" in message
    xr.testing.assert_identical(resumed, reference)
    assert not list(out.glob("chunks/*.checkpoint*")), "a finished chunk keeps no checkpoint"
    records = [json.loads(sweep.chunk_paths(out, index)[1].read_text())
               for index in range(len(list(out.glob("chunks/*.json"))))]
    assert [record["resumed_share"] for record in records] == [0.5] + [0.0] * (len(records) - 1)
