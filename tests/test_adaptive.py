"""Adaptive boundary mapping (jaxad/analysis/refine.py, partial_lattice.py, lattice.py,
jaxad/sweep/rounds.py, gathered in jaxad/adaptive.py): the decisions on fields whose
boundaries are known, the stated error rate of the sequential test, the partly run lattice's
boundaries against a full grid's, and the store (rounds, resuming, reproducibility) with a
stand-in engine whose cells depend on their parameters and seed only. The real engine's run is
in the integration set."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from jaxad import adaptive, analysis, sweep, timestep
from jaxad.analysis import partial_lattice, refine
from jaxad.scene import SceneError

X, Y = "selectin_wall_density_per_um2", "integrin_wall_density_per_um2"
LATTICE = "{log_from = 1, to = 100, points = 15, with_zero = true}"


def field(selectin, icam):
    """A monotone log10(V/V_H) over (selectin, ICAM-1) /µm² that crosses both levels along
    ICAM-1 at most selectin values: more molecules, slower cells."""
    position = lambda v: np.where(v > 0, np.log10(np.maximum(v, 1e-12)), -1.0)  # noqa: E731
    u, v = position(selectin) + 1, position(icam) + 1
    return 0.2 - 0.6 * v - 0.2 * u - 0.1 * u * v


def lattice_logs(design, values, seeds, noise=0.04, seed=1):
    """(points, seeds) floored log10 V/V_H of a full grid: `field` + noise per (point, seed)."""
    selectin, icam = np.meshgrid(*values, indexing="ij")
    generator = np.random.default_rng(seed)
    logs = field(selectin, icam).ravel()[:, None] + noise * generator.standard_normal(
        (selectin.size, seeds))
    return np.maximum(logs, math.log10(analysis.LOG_RATIO_FLOOR))


def grid_dataset(values, logs):
    """A labelled grid dataset over (X, Y, seed) with V/V_H = 10^logs."""
    nx, ny = (len(v) for v in values)
    coords = {name: (name, np.asarray(v), {"spacing": "log", "units": "1/µm²"})
              for name, v in zip((X, Y), values, strict=True)}
    coords["seed"] = np.arange(logs.shape[1])
    ratio = 10.0 ** logs.reshape(nx, ny, -1)
    return analysis.label_states(xr.Dataset(
        {"velocity_ratio": ((X, Y, "seed"), ratio),
         "paused_fraction": ((X, Y, "seed"), np.zeros_like(ratio))}, coords=coords))


def e2_like_design(seeds=4, **options):
    values = (np.array([0, *np.geomspace(1, 100, 15)]),) * 2
    positions = tuple(analysis.axis_positions(v, True) for v in values)
    return refine.Design(shape=(16, 16), positions=positions, seeds=seeds, **options), values


def test_looks_double_up_to_the_cap_and_start_points_cover_the_lattice_edges():
    design, _ = e2_like_design(seeds=16, start_seeds=2, start_stride=8)
    assert design.looks() == (2, 4, 8, 16)
    assert e2_like_design(seeds=4, start_seeds=3)[0].looks() == (3, 4)
    starts = np.unravel_index(refine.start_points(design), (16, 16))
    assert sorted(set(starts[0])) == sorted(set(starts[1])) == [0, 8, 15]
    assert len(refine.next_cells(design, np.full((256, 16), np.nan), np.zeros(256))) == 9 * 2


@pytest.mark.parametrize("start_stride", [4, 8])
def test_the_adaptive_map_finds_the_full_grids_boundaries_at_a_fraction_of_its_cells(
        start_stride):
    """On a monotone field with seed noise, every boundary of the adaptive map at every x
    value is the full grid's own (the same crossing from the same points and seeds), so it
    lies in the grid's 68% band, while it runs under half of the grid's cells."""
    design, values = e2_like_design(start_stride=start_stride, start_seeds=3)
    logs = lattice_logs(design, values, design.seeds)
    seeds_run, rounds = refine.replay(design, logs)
    assert seeds_run.sum() < 0.5 * logs.size and rounds > 3
    grid = grid_dataset(values, logs)
    known = np.where(np.arange(design.seeds) < seeds_run[:, None], logs, np.nan)
    for level in refine.LEVELS:
        estimate, lower, upper, _ = partial_lattice.boundary_along_y(design, known, seeds_run,
                                                                     level)
        full = analysis.boundary(grid, level, X, Y)
        position, low, high = (full[name].values for name in ("position", "lower", "upper"))
        assert np.isfinite(position).sum() >= 4, "the field crosses the level"
        np.testing.assert_allclose(estimate[0], position, rtol=0, atol=1e-12)
        with np.errstate(invalid="ignore"):
            inside = np.isnan(low) | ((np.log10(low) <= estimate[0] + 1e-12)
                                      & (estimate[0] <= np.log10(high) + 1e-12))
        assert inside.all()
        assert np.all(np.isfinite(lower[0]) == np.isfinite(low))


def test_brackets_run_every_seed_and_uniform_leaves_stay_coarse():
    design, values = e2_like_design(start_seeds=3)
    logs = lattice_logs(design, values, design.seeds)
    seeds_run, _ = refine.replay(design, logs)
    grid = grid_dataset(values, logs)
    mean = grid["log_velocity_ratio_mean"].values
    for level in refine.LOG_LEVELS:
        above = mean > level
        change = above[:, :-1] != above[:, 1:]
        rows, columns = np.nonzero(change)
        ran = seeds_run.reshape(16, 16)
        assert np.all(ran[rows, columns] == design.seeds)
        assert np.all(ran[rows, columns + 1] == design.seeds)
    # the deep firm corner (selectin and ICAM-1 above 30 /µm²) runs its start points only
    corner = np.zeros((16, 16), bool)
    corner[12:, 12:] = True
    starts = np.isin(np.arange(256), refine.start_points(design)).reshape(16, 16)
    assert np.array_equal((seeds_run.reshape(16, 16) > 0) & corner, starts & corner)


def test_the_sequential_test_keeps_its_stated_error_rate():
    """Points whose true mean lies near a threshold, noise 0.3 decades per seed, looks at 2, 4
    and 8 seeds: the fraction decided into a state their true mean is not in stays below
    α = 0.1 (module docstring of jaxad.analysis.refine: Bonferroni over the looks)."""
    design = refine.Design(shape=(1, 4000), positions=(np.zeros(1), np.arange(4000.0)),
                           seeds=8, start_seeds=2, error_rate=0.1)
    generator = np.random.default_rng(3)
    truth = generator.uniform(-2.3, -1.1, 4000)  # around log10 0.02 = -1.70
    draws = truth[:, None] + 0.3 * generator.standard_normal((4000, 8))
    wrong = decided = 0
    undecided = np.ones(4000, bool)
    for count in design.looks():
        logs = np.where(np.arange(8) < count, draws, np.nan)
        stats = refine.point_statistics(logs, design)
        now = undecided & stats["decided"]
        wrong += np.sum(now & (stats["state"] != refine.state_of_log(truth)))
        decided += now.sum()
        undecided &= ~now
    assert decided > 1000, "the test decides most points away from the threshold"
    assert wrong / 4000 <= 0.1
    assert wrong / 4000 < 0.02, "Bonferroni is conservative: far below α here"


def test_the_interpolated_field_is_exact_where_run_and_never_crosses_between_run_points():
    """Run points keep their seed means; a point not run lies between the run points of its
    column either side (or equals the nearest beyond the last); a column without run points
    lies between the nearest columns with some, row by row: no level is crossed between two
    run points on one side of it."""
    design, values = e2_like_design(start_seeds=3)
    logs = lattice_logs(design, values, design.seeds)
    seeds_run, _ = refine.replay(design, logs)
    run = (seeds_run > 0).reshape(16, 16)
    mean = refine.point_statistics(np.where(np.arange(4) < seeds_run[:, None], logs, np.nan),
                                   design)["mean"]
    filled = partial_lattice.lattice_field(mean, run, design)
    np.testing.assert_array_equal(filled[run], mean.reshape(16, 16)[run])
    assert np.isfinite(filled).all()
    with_points = [i for i in range(16) if run[i].any()]
    for i in range(16):
        if run[i].any():
            rows = np.flatnonzero(run[i])
            for j in range(16):
                below, above = rows[rows <= j], rows[rows >= j]
                ends = filled[i, [below[-1] if len(below) else above[0],
                                  above[0] if len(above) else below[-1]]]
                assert ends.min() - 1e-12 <= filled[i, j] <= ends.max() + 1e-12
        else:
            left = max(c for c in with_points if c < i)
            right = min(c for c in with_points if c > i)
            assert np.all(np.minimum(filled[left], filled[right]) - 1e-12 <= filled[i])
            assert np.all(filled[i] <= np.maximum(filled[left], filled[right]) + 1e-12)


def monotone_field(seed, shape=(16, 16)):
    """A random log10(V/V_H) that falls along both axes (increasing terms in x, y and their
    product, at random steps), from 0.3 to -2.9: it crosses both levels."""
    generator = np.random.default_rng(seed)
    u, v = (np.cumsum(generator.uniform(0, 1, n)) for n in shape)
    u, v = u / u[-1], v / v[-1]
    a, b, c = generator.uniform(0.5, 2, 3)
    falling = -(a * u[:, None] + b * v[None, :] + c * u[:, None] * v[None, :])
    return 0.3 + 3.2 * (falling - falling.max()) / (falling.max() - falling.min())


def seed_logs(values, seeds=4, noise=0.1, seed=0):
    """(points, seeds): `values` (x, y) plus seed noise whose mean over a point's seeds is 0,
    so that the full grid's seed-mean field is `values` exactly (monotone where it is)."""
    draws = np.random.default_rng(seed).normal(0, noise, (values.size, seeds))
    return values.ravel()[:, None] + draws - draws.mean(axis=1, keepdims=True)


def grid_and_adaptive_crossings(design, values, logs):
    """Per level: (the full grid's crossing positions, the replayed adaptive map's), and the
    seeds each point ran."""
    seeds_run, _ = refine.replay(design, logs)
    known = np.where(np.arange(design.seeds) < seeds_run[:, None], logs, np.nan)
    grid = grid_dataset(values, logs)
    found = {level: (analysis.boundary(grid, level, X, Y, resamples=2)["position"].values,
                     partial_lattice.boundary_along_y(design, known, seeds_run, level,
                                                      resamples=2)[0][0])
             for level in refine.LEVELS}
    return found, seeds_run


# points that the quadtree of rules version 1 ran on `monotone_field(seed)` with `seed_logs`,
# by start stride and seed (measured with that code): the envelopes run about half
TREE_POINTS = {8: (117, 113, 113, 120), 4: (117, 111, 119, 116)}


@pytest.mark.parametrize("start_stride", [4, 8])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_on_monotone_fields_the_map_finds_every_crossing_of_the_grid_with_fewer_points(
        seed, start_stride):
    """On a field monotone in x and y (seed noise around it, the grid's seed mean monotone),
    the adaptive map's crossing at every x value and level is the full grid's own, found in
    the envelopes of the columns searched before; it runs under 70% of the points that the
    quadtree did."""
    design, values = e2_like_design(start_stride=start_stride, start_seeds=3)
    field_values = monotone_field(seed)
    found, seeds_run = grid_and_adaptive_crossings(design, values, seed_logs(field_values))
    for grid, adaptive_map in found.values():
        assert np.isfinite(grid).sum() >= 4, "the field crosses the level"
        np.testing.assert_array_equal(np.isnan(adaptive_map), np.isnan(grid))
        np.testing.assert_allclose(adaptive_map, grid, rtol=0, atol=1e-12)
    assert (seeds_run > 0).sum() < 0.7 * TREE_POINTS[start_stride][seed]


def test_an_envelope_one_row_high_runs_its_bracket_and_nothing_else():
    """A field that falls along y only (the same crossing row in every column): each column
    between the start columns runs exactly the two rows either side of each crossing, at the
    cap, and the start columns their start points and bisections."""
    design, values = e2_like_design(start_stride=8, start_seeds=3)
    field_values = np.tile(np.linspace(0.3, -2.9, 16), (16, 1))
    seeds_run, _ = refine.replay(design, seed_logs(field_values))
    ran = seeds_run.reshape(16, 16)
    brackets = set()
    for level in refine.LOG_LEVELS:
        row = int(np.flatnonzero(field_values[0] <= level)[0]) - 1
        brackets |= {row, row + 1}
    for column in set(range(16)) - {0, 8, 15}:
        assert set(np.flatnonzero(ran[column]).tolist()) == brackets
        assert np.all(ran[column][sorted(brackets)] == design.seeds)


def test_what_a_field_that_turns_back_hides_from_the_envelopes():
    """The limits stated in jaxad.analysis.refine: where the field is not monotone, a column
    crossing a level twice shows the crossing in its envelope, not the grid's first (a firm
    island below the firm boundary in column 5); and a level crossed in a column whose parents
    both lie on one side of it is missed (a pocket above V/V_H = 0.5 in column 3). Every other
    column agrees with the grid."""
    design, values = e2_like_design(start_stride=8, start_seeds=3)
    field_values = np.tile(np.linspace(-0.8, -2.9, 16), (16, 1))  # rolling to firm at row 6
    field_values[5, 2:4] = -2.5  # firm at rows 2–3 of column 5: it turns back
    field_values[3, 0] = 0.0  # no adhesion at the bottom of column 3 only
    found, _ = grid_and_adaptive_crossings(design, values, seed_logs(field_values, noise=0.02))
    firm_grid, firm_map = found[analysis.FIRM_ADHESION_RATIO]
    others = np.arange(16) != 5
    np.testing.assert_allclose(firm_map[others], firm_grid[others], atol=1e-12)
    positions = design.positions[1]
    assert positions[1] < firm_grid[5] < positions[2], "the grid: its first crossing"
    assert positions[6] < firm_map[5] < positions[7], "the map: the one in its envelope"
    none_grid, none_map = found[analysis.NO_ADHESION_RATIO]
    assert np.isfinite(none_grid[3]) and np.isnan(none_map[3]), "missed between its parents"
    assert np.isnan(np.delete(none_grid, 3)).all() and np.isnan(none_map).all()


def test_on_a_full_lattice_the_boundary_is_the_grids():
    design, values = e2_like_design()
    logs = lattice_logs(design, values, 4)
    estimate, lower, upper, crossed = partial_lattice.boundary_along_y(
        design, logs, np.full(256, 4), 0.02, resamples=2000)
    full = analysis.boundary(grid_dataset(values, logs), 0.02, X, Y, resamples=2000)
    np.testing.assert_allclose(estimate[0], full["position"], atol=1e-12)
    # the same bootstrap distribution, other draws: bands agree to Monte Carlo error
    np.testing.assert_allclose(lower[0], np.log10(full["lower"]), atol=0.03)
    np.testing.assert_allclose(upper[0], np.log10(full["upper"]), atol=0.03)


BASE = f"""
[scene]
duration_s = 0.2
[species.selectin]
[species.integrin]
[sweep]
seeds = 4
species.selectin.wall_density_per_um2 = {LATTICE}
species.integrin.wall_density_per_um2 = {LATTICE}
"""


@pytest.mark.parametrize("table, message", [
    ("[sweep.adaptive]\nstart_seeds = 2\n", 'needs \\[sweep\\] mode = "adaptive"'),
    ('[sweep.adaptive]\nbogus = 1\n', "sweep.adaptive.bogus"),
    ("[sweep.adaptive]\nstart_seeds = 5\n", "allowed \\[2, 4\\]"),
    ("[sweep.adaptive]\nstart_seeds = 1\n", "start_seeds"),
    ("[sweep.adaptive]\nerror_rate = 0.0\n", "error_rate"),
    ("[sweep.adaptive]\nerror_rate = 0.7\n", "error_rate"),
    ("[sweep.adaptive]\nstart_stride = 0\n", "start_stride"),
    ('[sweep.adaptive]\nx = "flow.shear_rate_per_s"\n', "one of the sweep's axes"),
    ('[sweep.adaptive]\nx = "species.integrin.wall_density_per_um2"\n', "same axis"),
    ("[sweep.adaptive]\nrefine_uncertain = 1\n", "refine_uncertain"),
])
def test_bad_adaptive_options_are_refused_before_anything_runs(table, message):
    mode = "" if "needs" in message else 'mode = "adaptive"\n'
    text = BASE.replace("seeds = 4\n", f"seeds = 4\n{mode}") + table
    with pytest.raises(SceneError, match=message):
        sweep.parse_sweep(text)


def test_adaptive_mode_needs_grid_axes_and_two_seeds():
    with pytest.raises(SceneError, match="needs seeds >= 2"):
        sweep.parse_sweep(BASE.replace("seeds = 4", 'seeds = 1\nmode = "adaptive"'))
    with pytest.raises(SceneError, match="grid axes, not cases"):
        sweep.parse_sweep('[scene]\nduration_s = 0.1\n[species.selectin]\n[sweep]\nseeds = 2\n'
                          'mode = "adaptive"\n'
                          'cases = [{species.selectin.wall_density_per_um2 = 1}]\n')
    with pytest.raises(SceneError, match="mode = .grid. conflicts"):
        adaptive.with_adaptive_mode(BASE.replace("seeds = 4", 'seeds = 4\nmode = "grid"'))
    text = adaptive.with_adaptive_mode(BASE)
    assert sweep.parse_sweep(text).mode == "adaptive"
    assert adaptive.with_adaptive_mode(text) == text
    assert sweep.parse_sweep(BASE).digest() != sweep.parse_sweep(text).digest()


# --- the store, with a stand-in engine -----------------------------------------------------------


def stand_in_chunk(swept, plan, index, progress=False, checkpoint=None):
    """`jaxad.sweep.run_chunk` with V/V_H = 10^(`field` + noise of the cell's point and seed):
    what a chunk returns, depending on nothing but each cell's parameters and seed."""
    cells = np.asarray(plan["chunks"][index]["cells"], np.int64)
    logs = []
    for cell in cells:
        values = swept.point_values(int(cell // swept.seeds))
        seed = swept.scene.seed + int(cell % swept.seeds)
        point = (values["species.selectin.wall_density_per_um2"],
                 values["species.integrin.wall_density_per_um2"])
        noise = np.random.default_rng([seed, *(int(v * 1000) for v in point)]).normal(0, 0.04)
        logs.append(field(*point) + noise)
    ratio = 10.0 ** np.asarray(logs)
    return xr.Dataset({"velocity_ratio": ("cell", ratio),
                       "hydrodynamic_velocity_um_per_s": ("cell", np.full(len(cells), 500.0)),
                       "mean_velocity_um_per_s": ("cell", 500.0 * ratio),
                       "paused_fraction": ("cell", np.clip(1 - 2 * ratio, 0, 1)),
                       "overflow": ("cell", np.zeros(len(cells), np.int8)),
                       "flags": ("cell", np.zeros(len(cells), np.int32))},
                      coords={"cell": ("cell", cells.astype(np.int32))})


@pytest.fixture
def stand_in(monkeypatch):
    monkeypatch.setattr(sweep.execute, "run_chunk", stand_in_chunk)
    return monkeypatch


ADAPTIVE = BASE.replace("seeds = 4", 'seeds = 4\nmode = "adaptive"\nchunk_cells = 24') + (
    '[sweep.adaptive]\nx = "species.selectin.wall_density_per_um2"\n'
    'y = "species.integrin.wall_density_per_um2"\n')


def test_the_adaptive_store_runs_rounds_of_grid_cells_at_a_fraction_of_the_cost(stand_in,
                                                                                tmp_path):
    """Every cell the adaptive sweep ran is the grid's same cell; its boundaries are the
    grid's at every selectin value; it counts its simulated cell-seconds against the grid's."""
    full = analysis.label_states(sweep.run(sweep.parse_sweep(BASE), tmp_path / "grid",
                                           progress=False))
    data = analysis.label_states(sweep.run(sweep.parse_sweep(ADAPTIVE), tmp_path / "adaptive",
                                           progress=False))
    assert data.attrs["complete"] == 1 and data.attrs["rounds"] > 3
    ran = data["ran"].values == 1
    np.testing.assert_array_equal(data["velocity_ratio"].values[ran],
                                  full["velocity_ratio"].values[ran])
    assert np.all(np.isnan(data["velocity_ratio"].values[~ran]))
    assert full.attrs["simulated_cell_seconds"] == pytest.approx(256 * 4 * 0.2)
    assert data.attrs["grid_cell_seconds"] == full.attrs["simulated_cell_seconds"]
    assert data.attrs["simulated_cell_seconds"] == pytest.approx(ran.sum() * 0.2)
    assert data.attrs["simulated_cell_seconds"] < 0.5 * data.attrs["grid_cell_seconds"]
    records = sorted((tmp_path / "adaptive" / "rounds").glob("round-*/chunks/*.json"))
    assert sum(json.loads(r.read_text())["cell_seconds"] for r in records) == pytest.approx(
        data.attrs["simulated_cell_seconds"])
    for level in refine.LEVELS:
        found, expected = (analysis.boundary(d, level, X, Y) for d in (data, full))
        np.testing.assert_allclose(found["value"], expected["value"], rtol=1e-12)
        assert np.all(np.isnan(expected["lower"]) | ((expected["lower"] <= found["value"])
                                                     & (found["value"] <= expected["upper"])))
    decided = data["decided"].values == 1
    np.testing.assert_array_equal(data["point_state"].values[decided],
                                  full["point_state"].values[decided])
    assert set(np.unique(data["seeds_run"])) <= {0, 3, 4}
    # replaying the rules on the grid's store reads exactly the cells the run ran
    replay = adaptive.replayed(sweep.assemble(tmp_path / "grid"), X, Y)
    np.testing.assert_array_equal(replay["seeds_run"].values, data["seeds_run"].values)
    assert replay.attrs["rounds"] == data.attrs["rounds"]
    assert replay.attrs["simulated_cell_seconds"] == data.attrs["simulated_cell_seconds"]


def test_an_interrupted_adaptive_sweep_resumes_to_the_identical_dataset(stand_in, tmp_path):
    parsed = sweep.parse_sweep(ADAPTIVE)
    reference = sweep.run(parsed, tmp_path / "reference", progress=False)
    calls = []

    def interrupted(*arguments, **keywords):
        calls.append(1)
        if len(calls) == 4:  # in round 2 or 3: rounds finished before it are kept
            raise KeyboardInterrupt
        return stand_in_chunk(*arguments, **keywords)

    stand_in.setattr(sweep.execute, "run_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweep.run(parsed, tmp_path / "resumed", progress=False)
    partway = sweep.assemble(tmp_path / "resumed")
    assert partway.attrs["complete"] == 0
    assert 0 < partway.attrs["rounds"] < reference.attrs["rounds"]
    stand_in.setattr(sweep.execute, "run_chunk", stand_in_chunk)
    xr.testing.assert_identical(sweep.run(parsed, tmp_path / "resumed", progress=False),
                                reference)
    xr.testing.assert_identical(sweep.run(parsed, tmp_path / "again", progress=False),
                                reference)


def test_a_round_that_the_rules_no_longer_decide_is_refused(stand_in, tmp_path):
    parsed = sweep.parse_sweep(ADAPTIVE)
    sweep.run(parsed, tmp_path / "store", progress=False)
    path = adaptive.round_path(tmp_path / "store", 1) / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["cells"] = manifest["cells"][:-1]
    path.write_text(json.dumps(manifest))
    with pytest.raises(sweep.StoreMismatch, match="round-001"):
        sweep.run(parsed, tmp_path / "store", progress=False)


def test_a_store_decided_by_other_rules_is_read_but_not_resumed(stand_in, tmp_path):
    """A store whose rounds record no rules version (version 1, before it was recorded) is
    refused with a message naming both versions; assemble reads it as it ran, not complete."""
    parsed = sweep.parse_sweep(ADAPTIVE)
    reference = sweep.run(parsed, tmp_path / "store", progress=False)
    assert reference.attrs["adaptive_rules"] == refine.RULES
    path = adaptive.round_path(tmp_path / "store", 0) / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["rules"]
    path.write_text(json.dumps(manifest))
    with pytest.raises(sweep.StoreMismatch, match=f"rules of version 1; this jaxad's are "
                                                  f"version {refine.RULES}"):
        sweep.run(parsed, tmp_path / "store", progress=False)
    old = sweep.assemble(tmp_path / "store")
    assert old.attrs["adaptive_rules"] == 1 and old.attrs["complete"] == 0
    np.testing.assert_array_equal(old["seeds_run"].values, reference["seeds_run"].values)


def test_a_round_planned_under_another_dt_rule_is_refused(stand_in, tmp_path):
    """The grid store's dt check holds for each adaptive round, whose plan is its own: over a
    shear-rate axis the sweep's hash sees only the smallest dt, so an earlier rule (3e-5 s
    cap) hashes the same as today's (5e-5 s), and only the rounds' planned dt tell them
    apart (tests/test_sweep.py checks the same for a grid store)."""
    text = ADAPTIVE.replace("[scene]\n", '[scene]\nintegrator = "pade"\n').replace(
        "[sweep]\n", "[sweep]\nflow.shear_rate_per_s = [100, 1000]\n")
    with stand_in.context() as earlier_rule:
        earlier_rule.setattr(timestep, "DEFAULT_DT_S", 3e-5)
        earlier_rule.setattr(timestep, "DEFAULT_DT_SHEAR_PRODUCT", 3e-3)
        earlier = sweep.parse_sweep(text)
        reference = sweep.run(earlier, tmp_path / "store", progress=False)
    today = sweep.parse_sweep(text)
    assert today.digest() == earlier.digest(), "the premise: the hash does not see the change"
    with pytest.raises(sweep.StoreMismatch, match=r"round-000 was planned with dt.*3e-05"):
        sweep.run(today, tmp_path / "store", progress=False)
    xr.testing.assert_identical(sweep.assemble(tmp_path / "store"), reference)


def test_round_progress_lines_count_cells_against_the_grid(stand_in, tmp_path, capsys):
    import io

    stream = io.StringIO()
    sweep.run(sweep.parse_sweep(ADAPTIVE), tmp_path / "store", stream=stream)
    lines = [line for line in stream.getvalue().splitlines() if "[jaxad adaptive]" in line]
    assert lines[0].startswith("[jaxad adaptive] round 0: 27 cells (9 new points")
    assert "of the grid's 1024" in lines[0]
    assert lines[-1].startswith("[jaxad adaptive] done after")


REAL = """
[scene]
duration_s = 0.1
[species.selectin]
[species.integrin]
kf0_per_s = 1000.0
[sweep]
seeds = 2
chunk_cells = 64
species.selectin.wall_density_per_um2 = [0, 1, 2, 3, 5, 7, 10, 20, 30]
species.integrin.wall_density_per_um2 = [0, 0.1, 0.2, 0.3, 0.5, 0.7, 1, 2, 4]
"""


@pytest.mark.integration
@pytest.mark.slow
def test_on_the_engine_the_adaptive_map_is_a_cheaper_subset_of_the_grid(tmp_path):
    """The engine's own cells (0.1-s runs): every cell the adaptive sweep ran is the grid's
    same cell bit for bit, whatever round and batch it ran in; the adhesion boundary agrees
    with the grid's at every selectin value; it runs fewer cell-seconds."""
    full = analysis.label_states(sweep.run(sweep.parse_sweep(REAL), tmp_path / "grid",
                                           progress=False))
    text = adaptive.with_adaptive_mode(REAL) + "[sweep.adaptive]\nstart_stride = 4\n"
    data = analysis.label_states(sweep.run(sweep.parse_sweep(text), tmp_path / "adaptive",
                                           progress=False))
    ran = data["ran"].values == 1
    for name in ("velocity_ratio", "paused_fraction", "formations_integrin"):
        np.testing.assert_array_equal(data[name].values[ran], full[name].values[ran])
    assert data.attrs["simulated_cell_seconds"] < full.attrs["simulated_cell_seconds"]
    rows = adaptive.compare(data, full, X, Y, levels=(0.5,))
    assert any(row["grid"] is not None for row in rows), "the lattice crosses V/V_H = 0.5"
    assert all(row["agrees"] for row in rows), [row for row in rows if not row["agrees"]]


def test_jaxad_diagram_adaptive_maps_a_two_axis_scene(stand_in, tmp_path, capsys, saved_figures):
    from jaxad import cli

    scene = tmp_path / "diagram.toml"
    scene.write_text(BASE, encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["diagram", "--adaptive", "--scene", str(scene), "--out", str(out),
                     "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "points run" in printed and "of the full grid's" in printed
    written = xr.open_dataset(out / "state_diagram.nc", engine="scipy").load()
    assert written.attrs["sweep_mode"] == "adaptive" and written.attrs["complete"] == 1
    (store,) = (out / "store").iterdir()
    assert store.name.startswith("diagram-adaptive-")
    left = saved_figures["state_diagram.png"][1][0]
    assert "point run (dot area: seeds)" in left.legend
    assert np.isfinite(left.meshes[0]).all(), "every lattice point has a state"
    scene.write_text(BASE.replace("seeds = 4", 'seeds = 4\nmode = "grid"'), encoding="utf-8")
    assert cli.main(["diagram", "--adaptive", "--scene", str(scene), "--out", str(out),
                     "--quiet"]) == 2
    assert "conflicts with --adaptive" in capsys.readouterr().err
