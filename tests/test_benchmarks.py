"""The accuracy-cost, cost-scaling and roofline benchmarks: their summaries (fast) and their
--quick runs (slow and integration: each compiles several step programs). The paired statistics
they share are `jaxad.analysis`'s (tests/test_statistics.py)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import accuracy_cost  # noqa: E402
import accuracy_report  # noqa: E402
from accuracy_report import STATISTICS, pareto_front  # noqa: E402
from conftest import assert_drew_data  # noqa: E402


def _point(cost, relative_bias, relative_ci, dt=1e-5):
    bias = dict(relative_bias=relative_bias, relative_ci=relative_ci)
    return dict(cost=dict(wall_s_per_simulated_cell_s=cost), setting=dict(dt_s=dt),
                bias={name: bias for name in STATISTICS}, group="long")


def test_cheapest_prefers_confirmed_and_names_a_cheaper_unresolved_point():
    points = [_point(1.0, 0.001, 0.002, 1e-6), _point(0.1, 0.004, 0.003, 1e-5),
              _point(0.05, 0.01, 0.05, 5e-5), _point(0.01, 0.2, 0.01, 1e-4)]
    confirmed, unresolved = accuracy_report.cheapest(points, "velocity_ratio", 0.01)
    assert confirmed["setting"]["dt_s"] == 1e-5
    assert unresolved["setting"]["dt_s"] == 5e-5
    confirmed, unresolved = accuracy_report.cheapest(points, "velocity_ratio", 0.05)
    assert confirmed["setting"]["dt_s"] == 1e-5 and unresolved is None
    assert [p["setting"]["dt_s"] for p in pareto_front(points)] == [1e-4, 5e-5, 1e-5, 1e-6]


def test_passes_everywhere_needs_every_scene_and_statistic():
    setting = dict(dt_s=1e-5)
    good = dict(points=[dict(_point(0.1, 0.004, 0.003), setting=setting)])
    biased = dict(points=[dict(_point(0.1, 0.03, 0.003), setting=setting)])
    assert accuracy_report.passes_everywhere({"a": good}, setting, 0.02)
    assert not accuracy_report.passes_everywhere({"a": good, "b": biased}, setting, 0.02)
    assert not accuracy_report.passes_everywhere({"a": good}, dict(dt_s=1e-4), 0.02)
    noisy = dict(points=[dict(_point(0.1, 0.015, 0.01), setting=setting)])
    assert not accuracy_report.passes_everywhere({"a": noisy}, setting, 0.02)
    assert accuracy_report.passes_everywhere({"a": noisy}, setting, 0.02, rule="point")
    unresolved = dict(points=[dict(_point(0.1, 0.01, 0.03), setting=setting)])
    assert not accuracy_report.passes_everywhere({"a": unresolved}, setting, 0.02)


@pytest.mark.slow
@pytest.mark.integration
def test_accuracy_cost_quick(tmp_path, capsys, saved_figures):
    report = accuracy_cost.main(["--quick", "--out", str(tmp_path)])
    printed = json.loads(capsys.readouterr().out)
    assert printed["scenes"].keys() == {"rolling"} == report["scenes"].keys()
    for name in ("pareto.png", "bias_vs_dt.png", "statistical_error.png"):
        assert_drew_data(saved_figures, name)
    assert "Cheapest setting per bias level" in (tmp_path / "tables.md").read_text()
    scene = report["scenes"]["rolling"]
    ratio = np.asarray(scene["reference"]["statistics"]["velocity_ratio"])
    assert np.all((ratio > 0) & (ratio <= 1))
    points = sorted(scene["points"], key=lambda p: p["setting"]["dt_s"])
    assert all(p["invalid_cells"] == 0 and p["bias"] is not None for p in points)
    velocity = [p["bias"]["velocity_ratio"] for p in points]
    assert all(b["ci"] > 0 and b["ci"] < b["unpaired_ci"] for b in velocity)
    assert abs(velocity[0]["relative_bias"]) < abs(velocity[1]["relative_bias"])
    for point in points:
        cost = point["cost"]
        assert cost["wall_s_per_simulated_cell_s"] > 0
        assert 0 < cost["fraction_of_roofline"] <= 1
    assert points[0]["cost"]["cell_steps_per_s"] > 0
    for row in scene["duration_study"]:
        assert row["velocity_ratio"]["seed_sd"] > 0


@pytest.mark.slow
@pytest.mark.integration
def test_accuracy_low_shear_narrowed_to_one_scene_and_dt(capsys):
    """`accuracy_low_shear.py --scenes rolling --time-steps 5e-5 --duration D`: the 1e-6-s
    reference and the one dt asked for, on that scene only, over D seconds; the paired biases
    carry CIs and a verdict per statistic."""
    import accuracy_low_shear

    accuracy_low_shear.main(["--seeds", "4", "--duration", "0.02", "--scenes", "rolling",
                             "--time-steps", "5e-5"])
    report = json.loads(capsys.readouterr().out)
    assert report["duration_s"] == 0.02 and report["reference_dt_s"] == 1e-6
    assert report["scenes"].keys() == {"rolling"}
    (dt, row), = report["scenes"]["rolling"]["by_dt_s"].items()
    assert dt == "5e-05" and set(row["qualifies"]) == set(STATISTICS)
    assert row["wall_s_per_simulated_cell_s"] > 0


@pytest.mark.slow
@pytest.mark.integration
def test_cost_scaling_quick(tmp_path, saved_figures):
    import cost_scaling

    report = cost_scaling.main(["--quick", "--out", str(tmp_path), "--steps", "500"])
    assert [r["cells"] for r in report["batch"]] == [1, 16, 256]
    rates = [r["cell_steps_per_s"] for r in report["batch"]]
    # the figure's first panel: the measured cell-steps per second against the batch size
    batch_panel = saved_figures["cost_scaling.png"][1][0]
    assert any(list(x) == [1, 16, 256] and np.allclose(y, rates) for x, y, _ in batch_panel.lines)
    assert rates[-1] > rates[0]  # batching pays
    assert [r["capacity"] for r in report["capacity"]] == [16, 64]
    assert all(0 < r["fraction_of_roofline"] <= 1 for r in report["batch"] + report["capacity"])
    assert report["effects"].keys() == set(cost_scaling.EFFECTS)
    assert len(report["duration"]) == 4


def test_roofline_probes_count_what_they_do():
    """The probes' rates are positive and finite, and XLA's cost analysis, as the roofline reads
    it, counts an axpy as 2 flops and 12 bytes per element (an independent count)."""
    import jax
    import jax.numpy as jnp
    import roofline

    for timer in (roofline.matmul_probe(64), roofline.bandwidth_probe(1 << 12),
                  roofline.cached_bandwidth_probe(1 << 10, repeats=4)):
        assert 0 < timer() < 1e15
    x = jnp.ones(1 << 12, jnp.float32)
    cost = jax.jit(lambda x, y: 1.0001 * x + y).lower(x, x).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    assert cost["flops"] == 2 * (1 << 12)
    assert cost["bytes accessed"] == 12 * (1 << 12)


@pytest.mark.integration
def test_roofline_tiny_reports_fractions_of_each_peak(capsys):
    """`benchmarks/roofline.py --tiny` (a check of its fields, compiling the step twice)."""
    import roofline

    roofline.main(["--tiny"])
    report = json.loads(capsys.readouterr().out)
    (row,) = report["rows"]
    assert row["capacity"] == 16 and row["batch"] == 16
    # Each fraction is a ratio of two rates timed on a shared machine, so none is capped at 1:
    # at 16 cells the step's bytes sit in cache and may outrun a probe (seen in CI: 1.2 of the
    # elementwise probe). What must hold is that each is the ratio of the row's own fields, and
    # that it is within 100x of 1, which a unit slip (s for us, bytes for elements) would break.
    rate = row["cell_steps_per_s"]
    expected = {
        "fraction_of_peak_flops": row["achieved_flops_per_s"] / row["peak_flops_per_s"],
        "fraction_of_peak_bandwidth": row["achieved_bytes_per_s"] / row["peak_bytes_per_s"],
        "fraction_of_cached_bandwidth": row["achieved_bytes_per_s"] / row["cached_bytes_per_s"],
        "fraction_of_elementwise_probe": rate / row["elementwise_probe_cell_steps_per_s"],
    }
    for name, value in expected.items():
        assert row[name] == pytest.approx(value, rel=1e-12), name
        assert 1e-6 < row[name] < 100, (name, row[name])
    assert row["achieved_flops_per_s"] == pytest.approx(rate * row["flops_per_cell_step"])
    assert 1e-6 < row["fraction_of_roof"] < 100
    assert row["flops_per_cell_step"] > 1000 and row["bytes_per_cell_step"] > 1000
    assert row["transcendentals_per_cell_step"] >= 16, "Bell's exponential per slot at least"
    assert row["roof"] in ("bandwidth", "flops")
    assert (row["roof"] == "bandwidth") == (row["arithmetic_intensity_flops_per_byte"]
                                            < row["ridge_flops_per_byte"])
    assert row["kernels_per_step"] > 10 and row["microseconds_per_kernel"] > 0
    assert report["machine"]["cpu_count"] >= 1
