"""`[sweep] cases`: points picked by hand, each setting several scene keys, run through the same
plan, store and dataset as a grid (jaxad/sweep.py, docs/guide/sweeps.md)."""

import numpy as np
import pytest

from jaxad import sweep
from jaxad.scene import SceneError

BASE = """
[scene]
duration_s = 0.1
[species.selectin]
[species.integrin]
"""


def test_cases_give_the_grid_points_they_name(tmp_path):
    """Two cases that name points of a grid give those points' per-seed results exactly (the
    same seeds at every point), with each key's values as a coordinate along `case`."""
    grid = sweep.run(sweep.parse_sweep(BASE + """
[sweep]
seeds = 2
species.selectin.wall_density_per_um2 = [1, 10]
species.integrin.wall_density_per_um2 = [0, 4]
"""), tmp_path / "grid", progress=False)
    cases = sweep.run(sweep.parse_sweep(BASE + """
[sweep]
seeds = 2
cases = [
  {name = "rolling", species.selectin.wall_density_per_um2 = 10, species.integrin.wall_density_per_um2 = 0},
  {name = "firm", species.selectin = {wall_density_per_um2 = 10}, species.integrin = {wall_density_per_um2 = 4}},
]
"""), tmp_path / "cases", progress=False)  # noqa: E501
    assert cases["velocity_ratio"].dims == ("case", "seed")
    assert list(cases["case_name"].values) == ["rolling", "firm"]
    np.testing.assert_array_equal(cases["selectin_wall_density_per_um2"].values, [10, 10])
    np.testing.assert_array_equal(cases["integrin_wall_density_per_um2"].values, [0, 4])
    for case, icam in enumerate((0.0, 4.0)):
        expected = grid["velocity_ratio"].sel(selectin_wall_density_per_um2=10.0,
                                              integrin_wall_density_per_um2=icam)
        np.testing.assert_array_equal(cases["velocity_ratio"].isel(case=case).values,
                                      expected.values)
    assert cases.attrs["pause_window_s"] == pytest.approx(0.033, rel=0.02)


def test_cases_combine_with_axes_as_a_product():
    parsed = sweep.parse_sweep(BASE + """
[sweep]
seeds = 1
species.integrin.kf0_per_s = [10, 1000]
[[sweep.cases]]
species.selectin.wall_density_per_um2 = 1
[[sweep.cases]]
species.selectin.wall_density_per_um2 = 30
""")
    assert parsed.shape == (2, 2) and parsed.points == 4
    assert parsed.point_values(3) == {"species.integrin.kf0_per_s": 1000.0,
                                      "species.selectin.wall_density_per_um2": 30.0}


@pytest.mark.parametrize("cases, named", [
    ("cases = []", "non-empty list"),
    ("cases = [{species.selectin.wall_density_per_um2 = 1}, "
     "{species.integrin.wall_density_per_um2 = 1}]", "same keys"),
    ('cases = [{species.selectin.wall_density_per_um2 = "ten"}]', "finite number"),
    ("cases = [{species.selectin.bogus = 1}]", "species.selectin.bogus"),
    ("cases = [{scene.duration_s = 1}]", "cannot be swept"),
    ("cases = [{species.selectin.wall_density_per_um2 = -1}]", "case 0"),
    ("cases = [{name = 3, species.selectin.wall_density_per_um2 = 1}]", "name"),
    ("species.selectin.wall_density_per_um2 = [1, 2]\n"
     "cases = [{species.selectin.wall_density_per_um2 = 1}]", "set each key once"),
])
def test_bad_cases_are_refused_before_anything_runs(cases, named):
    with pytest.raises(SceneError, match=named):
        sweep.parse_sweep(BASE + f"[sweep]\nseeds = 1\n{cases}\n")


def test_cases_that_set_the_shear_rate_run_its_time_step():
    """With no scene dt_s, each case runs the rule's dt at its own shear rate."""
    parsed = sweep.parse_sweep(BASE + """
[sweep]
seeds = 1
cases = [{flow.shear_rate_per_s = 100}, {flow.shear_rate_per_s = 1000}]
""")
    np.testing.assert_allclose(parsed.point_time_steps(), [5e-5, 5e-6])
