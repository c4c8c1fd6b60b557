"""The default time step is the measured 2% rule, dt = min(5e-5 s, 5e-3 / G)
(docs/results/accuracy.md, "Defaults"): scenes, sweeps over shear (each shear rate at its own rule
dt), and the fit's scenes. Parse-only, except short sweeps that check the dataset records the dt
each point ran and that a time-step group gives what its points give run alone."""

import dataclasses
import warnings

import numpy as np
import pytest
from conftest import counting_step_traces

from jaxad import fit, sweep
from jaxad.scene import (
    DEFAULT_DT_S,
    DEFAULT_DT_SHEAR_PRODUCT,
    TimeStepWarning,
    default_dt_s,
    parse_scene,
    schema_table,
)
from jaxad.simulate import simulate


def scene_at(shear_rate, dt=None):
    dt_line = "" if dt is None else f"dt_s = {dt}\n"
    return f"[scene]\nduration_s = 1.0\n{dt_line}[flow]\nshear_rate_per_s = {shear_rate}\n"


def parse_quietly(text):
    """`parse_scene(text)` and the TimeStepWarnings it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = parse_scene(text)
    return scene, [w for w in caught if issubclass(w.category, TimeStepWarning)]


@pytest.mark.parametrize("shear_rate, expected", [
    (10.0, 5e-5), (100.0, 5e-5), (200.0, 2.5e-5), (400.0, 1.25e-5), (1000.0, 5e-6), (1e4, 5e-7)])
def test_default_dt_is_the_measured_rule(shear_rate, expected):
    scene, caught = parse_quietly(scene_at(shear_rate))
    assert scene.static.dt_s == pytest.approx(expected, rel=1e-12)
    assert default_dt_s(shear_rate) == pytest.approx(expected, rel=1e-12)
    assert not caught
    # what dt sets follows it: steps, pause window
    assert scene.total_steps == round(1.0 / expected)
    assert scene.static.pause_window_steps == round(0.033 / expected)


def test_rule_constants_and_schema_table():
    assert (DEFAULT_DT_S, DEFAULT_DT_SHEAR_PRODUCT) == (5e-5, 5e-3)
    row = next(line for line in schema_table().splitlines() if line.startswith("| scene.dt_s"))
    assert "min(5e-05, 0.005 / flow.shear_rate_per_s)" in row and "None" not in row


@pytest.mark.parametrize("dt, shear_rate", [(5e-6, 1000.0), (1e-6, 1000.0), (5e-5, 100.0),
                                            (2e-5, 100.0), (1e-7, 100.0), (1.25e-5, 400.0)])
def test_explicit_dt_at_or_below_the_rule_is_kept_silently(dt, shear_rate):
    scene, caught = parse_quietly(scene_at(shear_rate, dt))
    assert scene.static.dt_s == dt and not caught


@pytest.mark.parametrize("dt, shear_rate, rule, bias", [
    (1e-5, 1000.0, "5e-06 s", "−3%"), (8e-6, 1000.0, "5e-06 s", "−2.4%"),
    (6e-5, 100.0, "5e-05 s", "−1.8%"), (1e-4, 100.0, "5e-05 s", "−3%")])
def test_explicit_dt_above_the_rule_runs_with_a_warning(dt, shear_rate, rule, bias):
    scene, caught = parse_quietly(scene_at(shear_rate, dt))
    assert scene.static.dt_s == dt  # kept as given: the integrator's limit is the hard bound
    assert len(caught) == 1
    message = str(caught[0].message)
    for fragment in (f"scene.dt_s = {dt:g} s", "above the measured 2% rule",
                     f"G = {shear_rate:g} 1/s", f"= {rule}", bias, "docs/results/accuracy.md"):
        assert fragment in message, (fragment, message)
    assert caught[0].filename == __file__  # points at the caller of parse_scene


SHEAR_SWEEP = """[scene]
duration_s = 2e-4
{dt}effects = []
[sweep]
chunk_cells = 3
flow.shear_rate_per_s = [100, 400, 1000]
"""


def sweep_quietly(text):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parsed = sweep.parse_sweep(text)
    return parsed, [w for w in caught if issubclass(w.category, TimeStepWarning)]


def test_sweep_over_shear_runs_each_shear_rate_at_its_own_rule_dt():
    parsed, caught = sweep_quietly(SHEAR_SWEEP.format(dt=""))
    assert parsed.time_step_by_shear_rate and not caught
    rules = [5e-5, 1.25e-5, 5e-6]  # min(5e-5, 5e-3 / G) at G = 100, 400, 1000 1/s
    np.testing.assert_allclose(parsed.point_time_steps(), rules, rtol=1e-12)
    for point, rule in enumerate(rules):  # each point's document parses to the dt it runs
        assert parse_scene(parsed.point_document(point)).static.dt_s == pytest.approx(
            rule, rel=1e-12)
    # the base scene is the most demanding group's: sizes and memory are bounded by it
    assert parsed.scene.static.dt_s == pytest.approx(5e-6, rel=1e-12)
    plan = sweep.make_plan(parsed)
    assert sorted(bucket["dt_s"] for bucket in plan["buckets"]) == pytest.approx(sorted(rules))


def test_sweep_over_shear_recording_trajectories_runs_one_dt():
    """Trajectory samples share one time axis, so the largest shear rate's dt runs everywhere."""
    recording = SHEAR_SWEEP.format(dt="").replace("effects = []", 'effects = ["trajectory"]')
    parsed, _ = sweep_quietly(recording)
    assert not parsed.time_step_by_shear_rate
    np.testing.assert_allclose(parsed.point_time_steps(), 5e-6, rtol=1e-12)
    for point in range(parsed.points):
        assert parse_scene(parsed.point_document(point)).static.dt_s == parsed.scene.static.dt_s
    low, _ = sweep_quietly(recording.replace("400, 1000", "150, 200"))
    assert low.scene.static.dt_s == pytest.approx(2.5e-5, rel=1e-12)
    assert np.all(low.point_time_steps() == low.scene.static.dt_s)


def test_sweep_keeps_an_explicit_dt_and_warns_once_at_the_largest_shear():
    kept, caught = sweep_quietly(SHEAR_SWEEP.format(dt="dt_s = 5e-6\n"))
    assert kept.scene.static.dt_s == 5e-6 and not caught
    above, caught = sweep_quietly(SHEAR_SWEEP.format(dt="dt_s = 1e-5\n"))
    assert above.scene.static.dt_s == 1e-5
    assert len(caught) == 1 and "G = 1000 1/s" in str(caught[0].message)


def test_sweep_without_shear_axis_keeps_the_scene_default():
    parsed, _ = sweep_quietly("[flow]\nshear_rate_per_s = 1000\n[species.selectin]\n[sweep]\n"
                              "species.selectin.wall_density_per_um2 = [1, 10]\n")
    assert parsed.scene.static.dt_s == pytest.approx(5e-6, rel=1e-12)
    assert "dt_s" not in parsed.document.get("scene", {})


@pytest.mark.parametrize("dt_line, dts, warned", [("", [5e-5, 1.25e-5, 5e-6], 0),
                                                   ("dt_s = 8e-6\n", [8e-6] * 3, 1)])
def test_sweep_dataset_records_the_dt_it_ran(dt_line, dts, warned, tmp_path):
    """`time_step_s` is the dt each point ran, and the `dt_s` attribute is there only when one
    dt ran everywhere; parsing and running warn once at most."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = sweep.run(sweep.parse_sweep(SHEAR_SWEEP.format(dt=dt_line)), tmp_path / "store",
                         progress=False)
    np.testing.assert_allclose(data["time_step_s"].values, dts, rtol=1e-12)
    assert data["time_step_s"].attrs["units"] == "s"
    assert data.attrs.get("dt_s") == (pytest.approx(dts[0], rel=1e-12)
                                      if len(set(dts)) == 1 else None)
    assert len([w for w in caught if issubclass(w.category, TimeStepWarning)]) == warned


def test_time_step_groups_match_points_run_alone(tmp_path):
    """A sweep over G = 100 and 1000 1/s with bonds (20 and 200 steps) gives, at each shear
    rate, the events of that point run alone at its own default dt; one program per group."""
    body = ('[scene]\nduration_s = 1e-3\neffects = ["gravity", "repulsion"]\n'
            "[species.selectin]\nwall_density_per_um2 = 1000.0\n")
    with counting_step_traces() as traces:
        data = sweep.run(sweep.parse_sweep(body + "[sweep]\nseeds = 2\n"
                                           "flow.shear_rate_per_s = [100, 1000]\n"),
                         tmp_path / "store", progress=False)
    assert sorted(static.dt_s for static in traces) == pytest.approx([5e-6, 5e-5])
    for shear in (100.0, 1000.0):
        alone = simulate(parse_scene(body.replace("[species", f"[flow]\nshear_rate_per_s = "
                                                             f"{shear}\n[species", 1)),
                         seeds=[0, 1], progress=False)
        point = data.sel(flow_shear_rate_per_s=shear)
        assert point["time_step_s"] == alone.scene.static.dt_s
        np.testing.assert_array_equal(point["formations_selectin"], alone.formations["selectin"])
        assert np.all(point["formations_selectin"] > 0), "the test needs bonds to mean anything"
        # float sums over slots may round differently at another capacity (simulate docs)
        np.testing.assert_allclose(point["mean_velocity_um_per_s"],
                                   alone.mean_velocity_um_per_s, rtol=1e-5)


def test_fit_scenes_take_the_default_dt():
    """A fit's rows run at the rule's dt at their own shear rate (E10's rows at 1000 1/s and one
    at 100 1/s: two groups); a user's dt above the rule warns, QUICK's (jaxad's) does not."""
    rows = [fit.Row(1, "a", "CD18-/-", 20.0, 2.0, None, ""),
            fit.Row(2, "b", "CD18-/-", 20.0, 2.0, 100.0, "")]
    problem = fit.Problem(fit.from_genotype_rows(rows), (), fit.Settings(duration_s=0.01))
    time_steps = sorted(group["scene"].static.dt_s for group in problem.groups)
    assert time_steps == [pytest.approx(5e-6, rel=1e-12), 5e-5]
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimeStepWarning)
        quick = fit.Problem(fit.from_genotype_rows(rows[:1]), (),
                            dataclasses.replace(fit.QUICK, duration_s=0.01))
    assert quick.groups[0]["scene"].static.dt_s == 1e-5
    with pytest.warns(TimeStepWarning, match="above the measured 2% rule"):
        fit.Problem(fit.from_genotype_rows(rows[:1]), (),
                    fit.Settings(duration_s=0.01, dt_s=1e-5))


@pytest.mark.parametrize("shear_rate, expected", [
    (100.0, 5e-5), (300.0, 5e-5), (400.0, 3.75e-5), (1000.0, 1.5e-5)])
def test_pade_has_its_own_rule_three_times_implicits_dt_above_300_per_s(shear_rate, expected):
    """The second-order step's rule: 1.5e-2 / G, capped at 5e-5 s (PADE_DT_SHEAR_PRODUCT)."""
    text = scene_at(shear_rate).replace("[scene]\n", '[scene]\nintegrator = "pade"\n')
    scene, caught = parse_quietly(text)
    assert scene.static.integrator == "pade" and not caught
    assert scene.static.dt_s == pytest.approx(expected, rel=1e-12)
    assert default_dt_s(shear_rate, "pade") == pytest.approx(expected, rel=1e-12)
    # implicit Euler's dt at the same G is never larger, 3× smaller where both are uncapped
    assert default_dt_s(shear_rate) <= expected
    # and a dt above pade's rule warns, naming pade's rule
    _, caught = parse_quietly(text.replace("[scene]\n", f"[scene]\ndt_s = {2 * expected}\n"))
    assert len(caught) == 1 and "(pade)" in str(caught[0].message)


def test_pade_sweep_over_shear_runs_pades_rule_at_each_point():
    text = SHEAR_SWEEP.format(dt='integrator = "pade"\n')
    parsed, caught = sweep_quietly(text)
    assert parsed.time_step_by_shear_rate and not caught
    rules = [5e-5, 3.75e-5, 1.5e-5]  # min(5e-5, 1.5e-2 / G) at G = 100, 400, 1000 1/s
    np.testing.assert_allclose(parsed.point_time_steps(), rules, rtol=1e-12)
    assert parsed.scene.static.dt_s == pytest.approx(1.5e-5, rel=1e-12)
    for point, rule in enumerate(rules):
        point_scene = parse_scene(parsed.point_document(point))
        assert point_scene.static.integrator == "pade"
        assert point_scene.static.dt_s == pytest.approx(rule, rel=1e-12)
