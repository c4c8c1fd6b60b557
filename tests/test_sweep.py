"""Sweeps: parsing and errors, the grid against individual runs, the resumable store (kill -9,
corruption, changed scenes), sharding, one compiled program per capacity bucket, and the CLI.

Runs are short (0.2 s simulated at dt 2e-5 s, two whole 5000-step chunks, selectin only,
without the slip-dependent on rate: the sweep machinery does not depend on the physics) and
share one scene, so that the compiled chunk programs are reused between tests; subprocesses
share them through the persistent compilation cache set up in conftest.py.
"""

import io
import json
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest
import xarray as xr
from conftest import counting_step_traces

from jaxad import cli, sweep, timestep
from jaxad.analysis import INVALID, STATES, label_states, state_counts
from jaxad.checkpoint import canonical_json
from jaxad.progress import SweepProgress
from jaxad.scene import (
    DEFAULT_DT_S,
    DEFAULT_DT_SHEAR_PRODUCT,
    SceneError,
    TimeStepWarning,
    default_dt_s,
    parse_scene,
)
from jaxad.simulate import simulate
from jaxad.sweep.store import plan_runs_time_steps

ROOT = Path(__file__).resolve().parent.parent
BASE = """
[scene]
duration_s = 0.2
dt_s = 2e-5
chunk_steps = 5000
effects = ["gravity", "repulsion"]
[species.selectin]
"""
SWEEP = BASE + """
[sweep]
seeds = 3
chunk_cells = 3
capacity_buckets = 2
species.selectin.wall_density_per_um2 = [1, 30]
flow.shear_rate_per_s = [50, 100]
"""


def environment(**changes):
    """This process's environment for a subprocess, with this checkout on the path and
    `changes` (JAXAD_CPU_DEVICES sets the subprocess's device count)."""
    return {**os.environ, "PYTHONPATH": str(ROOT), **changes}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The shared sweep run once, uninterrupted, counting traces of the chunk program."""
    out = tmp_path_factory.mktemp("sweep") / "store"
    with counting_step_traces() as traces:
        dataset = sweep.run(sweep.parse_sweep(SWEEP), out, progress=False)
    return out, dataset, traces


# --- parsing ---------------------------------------------------------------------------------


@pytest.mark.parametrize("table, message", [
    ("species.selectin.wall_density = [1]", "unknown parameter path"),
    ("flow.shear = [1]", "unknown parameter path"),
    ("species.integrin.wall_density_per_um2 = [1]", "not in this scene"),
    ("scene.dt_s = [1e-5, 2e-5]", "cannot be swept"),
    ("analysis.pause_window_s = [0.01, 0.1]", "cannot be swept"),
    ("species.selectin.limiting = ['wall']", "choice"),
    ("flow.shear_rate_per_s = []", "empty"),
    ("flow.shear_rate_per_s = [100, 50]", "strictly increasing"),
    ("flow.shear_rate_per_s = ['a']", "list of numbers"),
    ("flow.shear_rate_per_s = {log_from = 0, to = 10, points = 3}", "must be > 0"),
    ("flow.shear_rate_per_s = {log_from = 10, to = 1, points = 3}", "must be greater"),
    ("flow.shear_rate_per_s = {from = 1, to = 10, points = 1}", "points"),
    ("flow.shear_rate_per_s = {from = 1, log_from = 1, to = 10, points = 3}", "exactly one"),
    ("flow.shear_rate_per_s = {from = 1, to = 10, points = 3, step = 2}", "exactly one"),
    ("flow.shear_rate_per_s = [-1, 10]", "flow.shear_rate_per_s = -1.0 is out of range"),
    ("species.selectin.wall_density_per_um2 = [1, 2e6]", "out of range"),
    ("seeds = 0\nflow.shear_rate_per_s = [1]", "sweep.seeds"),
    ("seeds = 2", "names no axis"),
])
def test_bad_sweeps_name_the_problem(table, message):
    with pytest.raises(SceneError, match=message):
        sweep.parse_sweep(BASE + "[sweep]\n" + table)


def test_missing_sweep_table_and_ranges():
    with pytest.raises(SceneError, match="needs a \\[sweep\\] table"):
        sweep.parse_sweep(BASE)
    # BASE's dt 2e-5 s is above the rule's min(5e-5, 5e-3/G) s from G = 250 1/s: one warning
    with pytest.warns(TimeStepWarning, match="dt_s") as caught:
        parsed = sweep.parse_sweep(BASE + """[sweep]
seeds = 4
species.selectin.wall_density_per_um2 = {log_from = 1, to = 100, points = 3, with_zero = true}
flow.shear_rate_per_s = {from = 100, to = 400, points = 4}
""")
    assert len(caught) == 1
    density, shear = parsed.axes
    np.testing.assert_allclose(density.values, [0, 1, 10, 100])
    np.testing.assert_allclose(shear.values, [100, 200, 300, 400])
    assert density.log and not shear.log
    assert parsed.shape == (4, 4) and parsed.cells == 64
    assert density.name == "selectin_wall_density_per_um2"
    # a single run of a sweep scene ignores [sweep] and runs the base point
    assert parse_scene(SWEEP).static == parse_scene(BASE).static


def test_too_large_sweeps_are_refused_before_running():
    small = SWEEP.replace("chunk_cells = 3", "chunk_cells = 3\nmemory_limit_gb = 1e-6")
    with pytest.raises(sweep.SweepTooLarge, match="memory limit"):
        sweep.make_plan(sweep.parse_sweep(small))
    recorded = (BASE.replace('effects = ["gravity", "repulsion"]', "effects = ['trajectory']\n"
                             "trajectory_interval_s = 1e-5")
                .replace("duration_s = 0.2", "duration_s = 100.0")
                + "[sweep]\nseeds = 1000\nflow.shear_rate_per_s = {from = 1, to = 100, "
                  "points = 100}\nmemory_limit_gb = 8\n")
    with pytest.raises(sweep.SweepTooLarge, match="dataset"):
        sweep.make_plan(sweep.parse_sweep(recorded))


# --- running ---------------------------------------------------------------------------------


def test_a_runtime_setting_axis_repeats_the_same_trajectories(tmp_path):
    """The pause threshold is a value of each cell, not of the compiled program, so it can be
    an axis: its points run the same seeds, hence the same trajectories, and a window slower
    than a threshold is slower than every larger one, so the paused share cannot fall as the
    threshold rises. The 1e5 µm/s threshold, far above V_H, pauses every window."""
    text = BASE + """[sweep]
seeds = 3
species.selectin.wall_density_per_um2 = [10]
analysis.pause_threshold_um_per_s = [0, 1, 30, 1e5]
"""
    data = sweep.run(sweep.parse_sweep(text), tmp_path / "store", progress=False).squeeze(
        "selectin_wall_density_per_um2")
    assert data["velocity_ratio"].dims == ("analysis_pause_threshold_um_per_s", "seed")
    velocity = data["mean_velocity_um_per_s"].values  # (threshold, seed)
    np.testing.assert_array_equal(velocity, np.broadcast_to(velocity[:1], velocity.shape))
    assert np.unique(velocity[0]).size == 3  # the seeds differ; the thresholds do not
    paused = data["paused_fraction"].values
    assert np.all(np.diff(paused, axis=0) >= 0)
    np.testing.assert_array_equal(paused[0], 0.0)
    np.testing.assert_array_equal(paused[-1], 1.0)
    assert paused[2].mean() > paused[1].mean()


def test_one_compiled_program_per_capacity_bucket(uninterrupted):
    out, dataset, traces = uninterrupted
    plan = json.loads((out / "manifest.json").read_text())["plan"]
    assert len(plan["chunks"]) == 4 and len(plan["buckets"]) == 2
    capacities = [bucket["sizes"].get("capacity") for bucket in plan["buckets"]]
    assert capacities[0] < capacities[1], "the low-density bucket needs fewer bond slots"
    assert np.all(dataset["capacity_growths"].values == 0)
    assert len(traces) == 2 and len(set(traces)) == 2


def test_grid_matches_individual_runs(uninterrupted):
    _, dataset, _ = uninterrupted
    for density in (1.0, 30.0):
        for shear in (50.0, 100.0):
            scene = parse_scene(BASE.replace("[species.selectin]",
                                             f"[flow]\nshear_rate_per_s = {shear}\n"
                                             f"[species.selectin]\nwall_density_per_um2 = "
                                             f"{density}"))
            result = simulate(scene, seeds=[0, 1, 2], progress=False)
            point = dataset.sel(selectin_wall_density_per_um2=density,
                                flow_shear_rate_per_s=shear)
            np.testing.assert_array_equal(point["formations_selectin"], result.formations[
                "selectin"])
            # float sums over slots may round differently at another capacity (simulate docs)
            np.testing.assert_allclose(point["mean_velocity_um_per_s"],
                                       result.mean_velocity_um_per_s, rtol=1e-5)
            np.testing.assert_allclose(point["mean_bonds_selectin"],
                                       result.mean_bonds["selectin"], rtol=1e-6)
    assert dataset["seed"].values.tolist() == [0, 1, 2]
    assert dataset["mean_velocity_um_per_s"].attrs["units"] == "µm/s"
    assert "[sweep]" in dataset.attrs["scene_text"] and dataset.attrs["jaxad_version"]
    # more ligand, more bonds
    bonds = dataset["mean_bonds_selectin"].mean("seed")
    assert np.all(bonds.sel(selectin_wall_density_per_um2=30.0)
                  > bonds.sel(selectin_wall_density_per_um2=1.0))


@pytest.mark.integration  # the CLI as a process, kill -9
def test_killed_sweep_resumes_to_the_identical_dataset(uninterrupted, tmp_path):
    reference_store, reference, _ = uninterrupted
    scene_path = tmp_path / "sweep.toml"
    scene_path.write_text(SWEEP, encoding="utf-8")
    out = tmp_path / "store"
    process = subprocess.Popen(
        [sys.executable, "-m", "jaxad.cli", "sweep", str(scene_path), "--out", str(out),
         "--quiet"], env=environment(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240
    while not list(out.glob("chunks/*.json")) and process.poll() is None:
        assert time.monotonic() < deadline, "no chunk finished in time"
        time.sleep(0.01)
    process.kill()
    process.wait()
    assert process.returncode == -9, process.stderr.read().decode()
    done = [i for i in range(4) if sweep.chunk_done(out, i)]
    assert 1 <= len(done) < 4, f"kill -9 should land mid-way, found chunks {done} done"
    stream = _Stream()
    resumed = sweep.run(sweep.parse_sweep(SWEEP), out, stream=stream)
    assert f"{len(done)} already done" in stream.text
    xr.testing.assert_identical(resumed, reference)
    for index in done:  # the killed process wrote exactly the uninterrupted run's bytes
        assert (sweep.chunk_paths(out, index)[0].read_bytes()
                == sweep.chunk_paths(reference_store, index)[0].read_bytes())


class _Stream:
    def __init__(self):
        self.text = ""

    def write(self, text):
        self.text += text

    def flush(self):
        pass


def test_partial_assembly_reads_the_finished_chunks_only(uninterrupted, tmp_path):
    """A look at a sweep before it ends: the finished chunks' cells equal the complete run's,
    the others are NaN with `finished` 0; without `partial` the gap is an error that names
    the way to read it; with no chunk finished there is nothing to read."""
    reference_store, reference, _ = uninterrupted
    out = tmp_path / "store"
    shutil.copytree(reference_store, out)
    missing = json.loads((out / "manifest.json").read_text())["plan"]["chunks"][1]["cells"]
    sweep.chunk_paths(out, 1)[1].unlink()  # a chunk not yet recorded (still running)
    with pytest.raises(SceneError, match="chunk 1 is missing.*partial=True"):
        sweep.assemble(out)
    seen = sweep.assemble(out, partial=True)
    cells = reference["velocity_ratio"].size
    assert (seen.attrs["cells_finished"], seen.attrs["cells_total"]) == (cells - len(missing),
                                                                         cells)
    unfinished = np.zeros(cells, bool)
    unfinished[missing] = True
    finished = seen["finished"].values.ravel()
    np.testing.assert_array_equal(finished, ~unfinished)
    per_cell = [name for name, variable in reference.data_vars.items() if "seed" in variable.dims]
    assert len(per_cell) > 10
    for name in per_cell:
        values = seen[name].values.reshape(cells, -1)
        np.testing.assert_array_equal(values[~unfinished],
                                      reference[name].values.reshape(cells, -1)[~unfinished],
                                      err_msg=name)
        assert np.all(np.isnan(values[unfinished])), name
    xr.testing.assert_identical(seen["time_step_s"], reference["time_step_s"])
    for index in range(4):
        sweep.chunk_paths(out, index)[1].unlink(missing_ok=True)
    with pytest.raises(SceneError, match="no chunk has finished yet"):
        sweep.assemble(out, partial=True)


def test_damaged_chunks_are_rerun_never_merged(uninterrupted, tmp_path):
    reference_store, reference, _ = uninterrupted
    out = tmp_path / "store"
    shutil.copytree(reference_store, out)
    truncated, _ = sweep.chunk_paths(out, 1)
    truncated.write_bytes(truncated.read_bytes()[:200])
    altered, _ = sweep.chunk_paths(out, 2)
    content = bytearray(altered.read_bytes())
    content[-3] ^= 0xFF
    altered.write_bytes(bytes(content))
    sweep.chunk_paths(out, 3)[1].unlink()  # killed between the data and its record
    with pytest.raises(SceneError, match="chunk 1 is missing or damaged"):
        sweep.assemble(out)
    # a reader deletes nothing: a running sweep may be between writing a chunk and its record
    assert all(sweep.chunk_paths(out, i)[0].exists() for i in range(4))
    assert [sweep.chunk_done(out, i) for i in range(4)] == [True, False, False, False]
    assert not any(sweep.chunk_paths(out, i)[0].exists() for i in (1, 2, 3))
    stream = _Stream()
    xr.testing.assert_identical(sweep.run(sweep.parse_sweep(SWEEP), out, stream=stream),
                                reference)
    assert "1 already done" in stream.text


def test_changed_scene_refuses_to_resume(uninterrupted, tmp_path):
    reference_store, reference, _ = uninterrupted
    out = tmp_path / "store"
    shutil.copytree(reference_store, out)
    changed = SWEEP.replace("duration_s = 0.2", "duration_s = 0.3")
    with pytest.raises(sweep.StoreMismatch, match="duration_s was 0.2, now 0.3"):
        sweep.run(sweep.parse_sweep(changed), out, progress=False)
    changed = SWEEP.replace("[1, 30]", "[1, 20]")
    with pytest.raises(sweep.StoreMismatch, match="wall_density_per_um2 was"):
        sweep.run(sweep.parse_sweep(changed), out, progress=False)
    # comments and layout are not part of the sweep: this resumes (everything is done)
    same = "# a comment\n" + SWEEP.replace("seeds = 3", "seeds   =   3")
    resumed = sweep.run(sweep.parse_sweep(same), out, progress=False)
    xr.testing.assert_equal(resumed, reference)  # attrs differ only by the scene text
    assert resumed.attrs["sweep_hash"] == reference.attrs["sweep_hash"]


COMMITTED_STORES = sorted((Path(__file__).resolve().parent.parent / "results" / "studies")
                          .glob("*_run/store/*/manifest.json"))
"""The full studies' stores in results/studies (E2's, E7's and E9's, and E6's as it runs): hours
of work each, which their commands rebuild or resume only if the sweep still hashes the same."""

DT_RULES = {"2026-12-19": (3e-5, 3e-3), "2026-12-20": (5e-5, 5e-3)}
"""(`DEFAULT_DT_S` s, `DEFAULT_DT_SHEAR_PRODUCT`) of each default dt rule a committed store
ran, by the date it became the default (docs/results/accuracy.md, "Defaults"): E2, E7 and E9 ran
min(3e-5 s, 3e-3 / G), E6 the rule after it. A store records the dt it ran, so a new default
refuses it, by design."""


MODEL_PATHS = ("resolved.static.slip_form", "resolved.static.capture_limit",
               "resolved.values.slip_diffusivity_um2_per_s", "resolved.values.slip_max_enhancement",
               "resolved.values.slip_rest_fraction", ".bond_spring_constant", ".max_enhancement")
"""Where a store that ran the previous calibrated model (the saturating slip factor, docs/design/
model.md, "The previous model") may differ from today's parse of its scene: the model's
conventions and constants, nothing of the grid or of the other values."""


def _as_tree(value):
    """A scene's values, (name, value) pairs nested in lists, as nested dicts."""
    if isinstance(value, list) and value and all(
            isinstance(item, list) and len(item) == 2 and isinstance(item[0], str)
            for item in value):
        return {name: _as_tree(item) for name, item in value}
    if isinstance(value, dict):
        return {key: _as_tree(item) for key, item in value.items()}
    return value


def _leaf_differences(old, new, prefix=""):
    """Dotted paths of the leaves that differ between two nested dicts (a scene's values read
    as dicts, `_as_tree`)."""
    old, new = _as_tree(json.loads(canonical_json(old))), _as_tree(
        json.loads(canonical_json(new)))
    paths = []
    for key in set(old) | set(new):
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            paths += _leaf_differences(a, b, f"{prefix}{key}.")
        elif json.loads(canonical_json(a)) != json.loads(canonical_json(b)):
            paths.append(f"{prefix}{key}")
    return paths


@pytest.mark.parametrize("manifest", COMMITTED_STORES, ids=lambda path: path.parent.name)
def test_committed_study_stores_still_match_their_sweeps(manifest, monkeypatch):
    """The sweep hash covers the resolved scene, every `StaticConfig` field included: a field
    added to it must not change the hash of scenes that leave it at its default (a
    per-species capacity, set only by sizing, once made E7's store refuse to resume). Under the
    rule the store ran it hashes the same, or, for a store of the previous model, differs in
    the model's conventions and constants alone; under today's rule, if another, also in dt."""
    record = json.loads(manifest.read_text())

    def parsed_under(rule):
        """The store's sweep parsed under `rule`, and the dt each of its points runs there."""
        monkeypatch.setattr(timestep, "DEFAULT_DT_S", rule[0])
        monkeypatch.setattr(timestep, "DEFAULT_DT_SHEAR_PRODUCT", rule[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TimeStepWarning)
            parsed = sweep.parse_sweep(record["scene_text"])
        return parsed, parsed.point_time_steps()

    today = max(DT_RULES)
    assert (DEFAULT_DT_S, DEFAULT_DT_SHEAR_PRODUCT) == DT_RULES[today]
    parsed, time_steps, differences = {}, {}, {}
    for date, rule in DT_RULES.items():
        parsed[date], time_steps[date] = parsed_under(rule)
        differences[date] = [path for path in _leaf_differences(record["identity"],
                                                                parsed[date].identity())
                             if not any(model in path for model in MODEL_PATHS)]
    previous_model = any(any(model in path for model in MODEL_PATHS)
                         for path in _leaf_differences(record["identity"],
                                                       parsed[today].identity()))
    # a rule the store ran: the same identity and (the identity holds only the smallest dt of
    # a shear-rate axis) the same planned time steps
    matching = [date for date in DT_RULES if not differences[date]
                and plan_runs_time_steps(record.get("plan", {}), time_steps[date])]
    assert matching, differences
    if not previous_model:  # a store of today's model hashes the same under its rule
        assert parsed[matching[0]].digest() == record["sweep_hash"]
    if today not in matching:  # an earlier rule ran it
        # dt and what follows from it (the pause window in steps), not the grid or the values
        rest = differences[today]
        assert any(path.endswith("static.dt_s") for path in rest), rest
        assert not any(path.startswith(("document.sweep", "resolved.values")) for path in rest)
    store = manifest.parent
    if record.get("mode") == "adaptive":  # its rounds are stores of their own (jaxad.adaptive)
        return
    chunks = len(record["plan"]["chunks"])
    if all(sweep.chunk_done(store, i, delete_incomplete=False) for i in range(chunks)):
        # today's code assembles it with the dt each point ran under its own rule
        assembled = sweep.assemble(store)["time_step_s"].values.ravel()
        np.testing.assert_array_equal(assembled, time_steps[matching[0]])


def test_a_store_of_an_earlier_dt_rule_is_refused_but_still_assembles(tmp_path, monkeypatch):
    """A sweep run under another default dt rule is refused by `run` (its dt changed), and
    `assemble` still reads it as it was run: the same results, with the dt it ran, not today's."""
    text = ("[scene]\nduration_s = 0.0006\neffects = []\n[species.selectin]\n"
            "[sweep]\nseeds = 2\nspecies.selectin.wall_density_per_um2 = [0, 10]\n")
    monkeypatch.setattr(timestep, "DEFAULT_DT_S", 3e-5)
    earlier = sweep.run(sweep.parse_sweep(text), tmp_path / "store", progress=False)
    monkeypatch.undo()
    assert earlier["time_step_s"].values.tolist() == [3e-5, 3e-5]
    with pytest.raises(sweep.StoreMismatch, match="dt_s was 3e-05, now 5e-05.*assemble"):
        sweep.run(sweep.parse_sweep(text), tmp_path / "store", progress=False)
    xr.testing.assert_identical(sweep.assemble(tmp_path / "store"), earlier)
    assert earlier.attrs["dt_s"] == 3e-5
    with pytest.raises(SceneError, match="holds no sweep store"):
        sweep.assemble(tmp_path / "elsewhere")


def test_a_new_dt_rule_is_refused_where_the_hash_cannot_see_it(tmp_path, monkeypatch):
    """Over a shear-rate axis each point runs the rule's dt at its own G, and the sweep's hash
    holds only the base scene's dt, the smallest. Under pade, the earlier rule (3e-5 s cap)
    and today's (5e-5 s) give the same dt at 1000 1/s (1.5e-5 s) and different ones at
    100 1/s (3e-5 and 5e-5 s): E6's pade store was hashed the same under both. The store must
    still be refused, by its planned dt, or a resumed store would mix two rules' chunks."""
    text = ("[scene]\nduration_s = 0.0003\neffects = []\nintegrator = \"pade\"\n"
            "[species.selectin]\n[sweep]\nseeds = 1\nflow.shear_rate_per_s = [100, 1000]\n")
    monkeypatch.setattr(timestep, "DEFAULT_DT_S", 3e-5)
    monkeypatch.setattr(timestep, "DEFAULT_DT_SHEAR_PRODUCT", 3e-3)
    earlier = sweep.parse_sweep(text)
    earlier_steps, earlier_digest = earlier.point_time_steps().tolist(), earlier.digest()
    sweep.run(earlier, tmp_path / "store", progress=False)
    monkeypatch.undo()
    today = sweep.parse_sweep(text)
    assert today.digest() == earlier_digest, "the premise: the hash does not see the change"
    assert today.point_time_steps().tolist() != earlier_steps
    with pytest.raises(sweep.StoreMismatch, match=r"planned with dt.*3e-05.*5e-05.*assemble"):
        sweep.run(today, tmp_path / "store", progress=False)
    assert sweep.assemble(tmp_path / "store")["time_step_s"].values.tolist() == earlier_steps


SHARDED = """
[scene]
duration_s = 0.002
effects = ["gravity", "repulsion"]
[species.selectin]
[sweep]
seeds = 3
chunk_cells = 64
species.selectin.wall_density_per_um2 = [1, 3, 10, 30]
flow.shear_rate_per_s = [50, 75, 100]
"""


@pytest.mark.integration  # the CLI as a process
def test_sharded_equals_unsharded(tmp_path):
    assert jax.device_count() >= 2, "conftest-less runs: set JAXAD_CPU_DEVICES=2"
    path = tmp_path / "sharded.toml"
    path.write_text(SHARDED, encoding="utf-8")
    single = tmp_path / "one-device"
    subprocess.run([sys.executable, "-m", "jaxad.cli", "sweep", str(path), "--out",
                    str(single), "--quiet"], env=environment(JAXAD_CPU_DEVICES="1"),
                   check=True, capture_output=True)
    parsed = sweep.parse_sweep(SHARDED)
    assert parsed.cells >= 32, "simulate splits batches of 32 cells or more over devices"
    sharded = sweep.run(parsed, tmp_path / "two-devices", progress=False)
    xr.testing.assert_identical(sharded, sweep.assemble(single))
    devices = [json.loads(p.read_text())["devices"]
               for store in (single, tmp_path / "two-devices")
               for p in store.glob("chunks/*.json")]
    assert devices == [1, 2]


def test_cli_sweep_and_diagram(uninterrupted, tmp_path, capsys, saved_figures):
    reference_store, reference, _ = uninterrupted
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP, encoding="utf-8")
    out = tmp_path / "store"
    shutil.copytree(reference_store, out)  # the CLI resumes into a finished store
    assert cli.main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0
    written = xr.open_dataset(out / "sweep.nc", engine="scipy")
    assert written["state"].attrs["flag_meanings"] == " ".join((INVALID, *STATES))
    xr.testing.assert_identical(written.load(), label_states(reference))
    counts = state_counts(written["point_state"].values)
    assert sum(counts.values()) == 4
    assert (f"points                 4 ({', '.join(f'{n} {s}' for s, n in counts.items())})"
            in capsys.readouterr().out)
    diagram = tmp_path / "diagram"
    assert cli.main(["diagram", "--scene", str(path), "--out", str(diagram), "--quiet"]) == 0
    drawn = xr.open_dataset(diagram / "state_diagram.nc", engine="scipy").load()
    title, (state_map, velocity_map) = saved_figures["state_diagram.png"]
    np.testing.assert_array_equal(state_map.meshes[0], drawn["point_state"].transpose(
        "flow_shear_rate_per_s", "selectin_wall_density_per_um2").values)
    # the second panel: the mean velocity, the geometric mean over seeds, µm/s
    free = float(drawn["hydrodynamic_velocity_um_per_s"].mean())
    np.testing.assert_allclose(velocity_map.meshes[0], free * 10.0 ** drawn[
        "log_velocity_ratio_mean"].transpose("flow_shear_rate_per_s",
                                             "selectin_wall_density_per_um2").values, rtol=1e-6)
    assert title.startswith("Adhesive states in shear flow")
    assert cli.main(["sweep", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE + "[sweep]\nflow.shear = [1]\n", encoding="utf-8")
    assert cli.main(["sweep", str(bad), "--out", str(out)]) == 2
    assert "unknown parameter path" in capsys.readouterr().err
    assert cli.main(["scene-keys"]) == 0
    assert "| sweep.seeds | 1 | [1, 1048576] |" in capsys.readouterr().out


@pytest.mark.slow  # 25–50 s: two worker processes start JAX and compile (default-suite budget)
@pytest.mark.integration
def test_dask_cluster_run_equals_local_run(uninterrupted, tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    _, reference, _ = uninterrupted
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the worker processes import this jaxad
    monkeypatch.setenv("JAXAD_CPU_DEVICES", "1")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        stream = _Stream()
        result = sweep.run(sweep.parse_sweep(SWEEP), tmp_path / "store",
                           scheduler=cluster.scheduler_address, stream=stream)
    assert "chunk 4/4" in stream.text
    xr.testing.assert_identical(result, reference)


@pytest.mark.slow
@pytest.mark.integration
def test_quick_diagram_shows_the_three_calibration_states(tmp_path):
    """`jaxad diagram --quick` as a user runs it: under 10 minutes on 2 cores, and its points
    (selectin, ICAM-1) = (1, 0), (10, 0), (10, 10) /µm² are no adhesion, rolling and firm
    adhesion, the published states (Fig. 2's first two points; above ICAM-1 4 adhesion is firm
    whatever the selectin density, which the quick grid tests at 10 in place of Fig. 2's 4;
    needs the calibrated physics)."""
    started = time.monotonic()
    subprocess.run([sys.executable, "-m", "jaxad.cli", "diagram", "--quick", "--out",
                    str(tmp_path), "--quiet"], env=environment(), check=True, timeout=600)
    assert time.monotonic() - started < 600
    data = xr.open_dataset(tmp_path / "state_diagram.nc", engine="scipy").load()
    state = data["point_state"]
    for (selectin, icam), expected in zip([(1, 0), (10, 0), (10, 10)], STATES, strict=True):
        point = state.sel(selectin_wall_density_per_um2=selectin,
                          integrin_wall_density_per_um2=icam)
        assert STATES[int(point)] == expected, (selectin, icam, STATES[int(point)])
    assert (tmp_path / "state_diagram.png").is_file()  # drawn in the subprocess


def test_every_chunk_reports_its_progress_over_steps(tmp_path, monkeypatch):
    """Progress over chunks says nothing until a chunk ends (an E9 chunk runs for an hour), so a
    local sweep hands each chunk's run a callback for its progress over steps
    (`jaxad.progress.SweepProgress.within_chunk`); with progress off, the runs stay silent."""
    shown = []
    real = sweep.execute.simulate
    monkeypatch.setattr(sweep.execute, "simulate",
                        lambda *a, **k: shown.append(k["progress"]) or real(*a, **k))
    with open(os.devnull, "w") as quiet:
        sweep.run(sweep.parse_sweep(SWEEP), tmp_path / "on", stream=quiet)
    assert len(shown) == 4 and all(callable(report) for report in shown)
    sweep.run(sweep.parse_sweep(SWEEP), tmp_path / "off", progress=False)
    assert shown[4:] == [False] * 4


def test_within_chunk_progress_excludes_the_first_block_and_paces_a_log():
    """A running chunk's line: the first report (which may include compiling) only starts the
    clock; the time left is this chunk's steps at its own pace plus the other chunks' work at
    the finished chunks' seconds per unit (this chunk's while none has finished); in a log a
    new line waits `WITHIN_CHUNK_LOG_INTERVAL_S`."""
    now = [0.0]
    stream = io.StringIO()
    bar = SweepProgress(3, 6, 4.0, stream, True, clock=lambda: now[0])
    report = bar.within_chunk(1.0)
    now[0] = 40.0
    report(100, 1000)  # compiled and ran its first block: nothing shown
    assert stream.getvalue() == ""
    now[0] = 50.0
    report(600, 1000)  # 0.02 s per step: 8 s left of it, and 3 units more at 20 s each
    assert stream.getvalue() == (
        "[jaxad sweep] chunk 1/3: 60% of its steps, 50 s elapsed, ~68 s left\n")
    now[0] = 55.0
    report(850, 1000)
    assert stream.getvalue().count("\n") == 1
    bar.chunk_done({"cells": 2, "wall_time_s": 60.0, "compile_time_s": 30.0}, 1.0)
    report = bar.within_chunk(2.0)
    now[0] = 100.0
    report(0, 500)
    now[0] = 110.0
    report(100, 500)  # 0.1 s per step: 40 s left of it, and 1 unit more at the measured 30 s
    assert stream.getvalue().splitlines()[-1] == (
        "[jaxad sweep] chunk 2/3: 20% of its steps, 110 s elapsed, ~70 s left")


def test_a_paused_chunk_does_not_inflate_the_sweeps_time_left():
    """Chunks of 10 s per unit of work, the second stretched to 610 s by a suspended process:
    after three of five the estimate is the median pace's 20 s, not the mean's 420 s."""
    stream = io.StringIO()
    bar = SweepProgress(5, 5, 5.0, stream, True, clock=lambda: 0.0)
    for wall in (12.0, 612.0, 12.0):  # 2 s of compiling in each
        bar.chunk_done({"cells": 1, "wall_time_s": wall, "compile_time_s": 2.0}, 1.0)
    assert stream.getvalue().splitlines()[-1].endswith("~20 s left"), stream.getvalue()


def test_a_chunk_resumed_from_its_checkpoint_is_paced_on_the_steps_it_ran():
    """A chunk resumed at 60% of its steps ran 40% of its work in its 42 s (2 s compiling):
    100 s per unit, so 200 s for the two units left, where its whole work would say 80 s."""
    stream = io.StringIO()
    bar = SweepProgress(2, 2, 3.0, stream, True, clock=lambda: 0.0)
    bar.chunk_done({"cells": 1, "wall_time_s": 42.0, "compile_time_s": 2.0,
                    "resumed_share": 0.6}, 1.0)
    assert stream.getvalue().splitlines()[-1].endswith("~200 s left"), stream.getvalue()


def test_progress_estimate_counts_each_chunks_steps_and_slots():
    """Chunks of a 1000-1/s time-step group (dt 5e-6 s) take 10× the steps of the 100-1/s
    group's (5e-5 s), and the estimate of the time left weighs them so: after a cheap chunk, the
    expensive one left is estimated at 10× its time, not at its share of the cells."""
    text = BASE.replace("dt_s = 2e-5\n", "") + """wall_density_per_um2 = 10.0
[sweep]
seeds = 2
chunk_cells = 2
flow.shear_rate_per_s = [100, 1000]
"""
    shear_sweep = sweep.parse_sweep(text)
    plan = sweep.make_plan(shear_sweep)
    fine, coarse = sorted(bucket["dt_s"] for bucket in plan["buckets"])
    assert (fine, coarse) == (default_dt_s(1000.0), default_dt_s(100.0)) == pytest.approx(
        (5e-6, 5e-5), rel=1e-12)
    work = sweep.chunk_work(shear_sweep, plan, range(len(plan["chunks"])))
    by_dt = {plan["buckets"][chunk["bucket"]]["dt_s"]: w for chunk, w in
             zip(plan["chunks"], work, strict=True)}
    slots = {bucket["dt_s"]: sum(sweep.bucket_scene(shear_sweep, bucket).static.capacities
                                 .values()) for bucket in plan["buckets"]}
    assert slots[fine] == slots[coarse]  # the same cells: only the steps differ
    assert by_dt[fine] / by_dt[coarse] == pytest.approx(round(0.2 / fine) / round(0.2 / coarse))
    stream = io.StringIO()
    bar = SweepProgress(2, 4, by_dt[coarse] + by_dt[fine], stream, True)
    bar.chunk_done({"cells": 2, "wall_time_s": 31.0, "compile_time_s": 30.0}, by_dt[coarse])
    seconds_left = float(stream.getvalue().rsplit("~", 1)[1].split(" s left")[0])
    assert seconds_left == pytest.approx(by_dt[fine] / by_dt[coarse], abs=0.5)
