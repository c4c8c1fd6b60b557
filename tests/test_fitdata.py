"""The fit's data side (`jaxad.fitdata`, `jaxad.fitproblem`): the general CSV format, its errors
(exit code 2 from `jaxad fit`, naming the row and the column), E10's genotype preset, and the
map from fitted scene keys to the model's parameters. Nothing here runs a simulation."""

import re

import jax
import numpy as np
import pytest

from jaxad import fit, fitproblem
from jaxad.cli import main
from jaxad.fitdata import from_genotype_rows, load_data
from jaxad.fitproblem import FitError, FitParameter, Problem, canonical_name
from jaxad.scene import parse_scene

SCENE = "selectin_rolling"
HEADER = ("flow.shear_rate_per_s,species.selectin.wall_density_per_um2,"
          "mean_velocity_um_per_s,sem_um_per_s\n")


def _write(tmp_path, text, name="data.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_hand_written_csv_loads_with_comments_blanks_and_optional_columns(tmp_path):
    """Comment lines are skipped; a blank scene-key cell keeps the scene's value (the row sets
    fewer keys); the optional columns come through; rows count from 1 after the header, lines
    from 1 in the file."""
    path = _write(tmp_path, "# my flow chamber, 2024\n"
                  "flow.shear_rate_per_s,species.selectin.wall_density_per_um2,"
                  "mean_velocity_um_per_s,sem_um_per_s,paused_fraction,paused_fraction_sem,"
                  "weight,label\n"
                  "100,10,20.5,1.5,0.2,0.05,2,low density\n"
                  "# a comment between rows\n"
                  "200,,31,2,,,,\n")
    data = load_data(path, SCENE)
    first, second = data.measurements
    assert first.settings == (("flow.shear_rate_per_s", 100.0),
                              ("species.selectin.wall_density_per_um2", 10.0))
    assert (first.velocity_um_per_s, first.velocity_sem_um_per_s) == (20.5, 1.5)
    assert (first.paused_fraction, first.paused_fraction_sem, first.weight) == (0.2, 0.05, 2.0)
    assert first.label == "low density" and (first.row, first.line) == (1, 3)
    assert second.settings == (("flow.shear_rate_per_s", 200.0),)
    assert second.paused_fraction is None and second.weight == 1.0
    assert (second.row, second.line) == (2, 5)
    assert data.columns == ("flow.shear_rate_per_s", "species.selectin.wall_density_per_um2")


# The five errors of the general format, each through the command line: exit code 2 and a
# message naming the row (and its file line) and the column. None of them runs a simulation.
@pytest.mark.parametrize("header, body, parameter, expected", [
    # an unknown key (a misspelt species key)
    ("species.selectin.wall_density,mean_velocity_um_per_s,sem_um_per_s\n", "10,20,2\n",
     "species.selectin.kf0_per_s", "line 1, column species.selectin.wall_density: unknown"),
    # a value with its unit written in the cell
    (HEADER, "100,10,20,2\n100 1/s,30,8,1\n", "species.selectin.kf0_per_s",
     r"row 2 \(line 3\), column flow.shear_rate_per_s: '100 1/s' is not a plain number; "
     r"give the number alone, in 1/s"),
    # a value out of its key's range, which the message gives with its unit
    (HEADER, "-100,10,20,2\n", "species.selectin.kf0_per_s",
     r"row 1 \(line 2\), column flow.shear_rate_per_s: .*out of range; allowed \(0, 100000\] "
     r"1/s"),
    # a missing sem
    (HEADER, "100,10,20,2\n100,30,8,\n", "species.selectin.kf0_per_s",
     r"row 2 \(line 3\), column sem_um_per_s: empty; a number in µm/s is required"),
    # a duplicated row (the same scene as an earlier one)
    (HEADER, "100,10,20,2\n100,30,8,1\n100,10,22,2\n", "species.selectin.kf0_per_s",
     r"row 3 \(line 4\), columns flow.shear_rate_per_s, "
     r"species.selectin.wall_density_per_um2: duplicates row 1 \(line 2\)"),
    # a fitted parameter that is also a data column
    (HEADER, "100,10,20,2\n", "species.selectin.wall_density_per_um2",
     r"row 1 \(line 2\), column species.selectin.wall_density_per_um2: this key is also a "
     "fitted parameter"),
])
def test_malformed_general_csv_exits_2_naming_row_and_column(tmp_path, capsys, header, body,
                                                             parameter, expected):
    path = _write(tmp_path, header + body)
    code = main(["fit", str(path), "--scene", SCENE, "--parameter", f"{parameter}:1:1000:50",
                 "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 2
    error = capsys.readouterr().err
    assert error.startswith("jaxad: error: ") and re.search(expected, error), error


def test_missing_sem_column_and_missing_paused_sem_are_named(tmp_path):
    with pytest.raises(fit.DataError, match="line 1, column sem_um_per_s: missing"):
        load_data(_write(tmp_path, "flow.shear_rate_per_s,mean_velocity_um_per_s\n100,20\n"),
                  SCENE)
    path = _write(tmp_path, "flow.shear_rate_per_s,mean_velocity_um_per_s,sem_um_per_s,"
                            "paused_fraction\n100,20,2,0.3\n")
    with pytest.raises(fit.DataError, match=r"row 1 \(line 2\), column paused_fraction_sem"):
        load_data(path, SCENE)


def test_key_outside_a_sweepable_section_and_absent_species_are_refused(tmp_path):
    """Columns follow `[sweep]`'s rules: no [scene] key (it changes the compiled program), no
    species the scene lacks."""
    for column, reason in (("scene.dt_s", "cannot be swept"),
                           ("species.integrin.kf0_per_s", "not in this scene")):
        path = _write(tmp_path, f"{column},mean_velocity_um_per_s,sem_um_per_s\n1e-5,20,2\n")
        with pytest.raises(fit.DataError, match=f"column {column}: unknown scene key.*{reason}"):
            load_data(path, SCENE)


def test_general_data_requires_scene_and_parameter(tmp_path, capsys):
    path = _write(tmp_path, HEADER + "100,10,20,2\n")
    assert main(["fit", str(path), "--quiet"]) == 2
    assert "needs --scene" in capsys.readouterr().err
    assert main(["fit", str(path), "--scene", SCENE, "--quiet"]) == 2
    assert "at least one --parameter" in capsys.readouterr().err


def test_parameter_names_and_boxes_are_checked():
    """A parameter is a fittable scene key (E10's SPECIES.KEY spelling maps to it), and its box
    must lie inside the key's allowed range, which the message gives."""
    assert canonical_name("selectin.density_per_um2") == "species.selectin.wall_density_per_um2"
    assert FitParameter("integrin.kf0_per_s", 10, 1, 100).name == "species.integrin.kf0_per_s"
    with pytest.raises(FitError, match="not a fittable scene key"):
        FitParameter("scene.dt_s", 1e-5, 1e-6, 1e-4)
    with pytest.raises(FitError, match="low ≤ start ≤ high"):
        FitParameter("species.selectin.kf0_per_s", 100.0, 1.0, 10.0)
    data = fit.FitData({"species": {"selectin": {}}}, (fit.Measurement((), 20.0, 2.0, row=1),))
    settings = fit.Settings(duration_s=0.01)
    with pytest.raises(FitError, match=r"box \[0.5, 2\] leaves its allowed range \[0, 1\]"):
        Problem(data, (FitParameter("slip_on_rate.rest_fraction", 1.0, 0.5, 2.0),), settings)
    # a species the scene does not simulate is refused, not added by the fit
    with pytest.raises(FitError, match="species 'integrin' is not in this scene"):
        Problem(data, (FitParameter("species.integrin.kf0_per_s", 10, 1, 100),), settings)


def test_fitted_keys_reach_the_model_as_the_scene_converts_them():
    """The fit's map from scene keys to the model's parameters (a power law per leaf, measured
    at the start) agrees with `parse_scene` at another point, for keys converted in different
    ways: γ in Å (× 1e-4 µm), a decay length in Å (its inverse), the radius (the buoyant
    weight ∝ a³) and a density. Each fitted value is 1.7× or 0.6× its start."""
    names = ("species.selectin.gamma_angstrom", "repulsion.decay_length_angstrom",
             "cell.radius_um", "species.selectin.wall_density_per_um2")
    starts = (0.39, 5.0, 5.0, 10.0)
    moved = (1.7, 0.6, 1.7, 0.6)
    data = fit.FitData({"species": {"selectin": {}}},
                       (fit.Measurement((("flow.shear_rate_per_s", 150.0),), 20.0, 2.0, row=1),))
    parameters = tuple(FitParameter(n, s, s / 10, s * 10) for n, s in zip(names, starts,
                                                                           strict=True))
    problem = Problem(data, parameters, fit.Settings(duration_s=0.01))
    group = problem.groups[0]
    values = [s * m for s, m in zip(starts, moved, strict=True)]
    mapped = problem._parameters(group, np.log(values))
    expected = parse_scene({"flow": {"shear_rate_per_s": 150.0},
                            "scene": {"duration_s": 0.01},
                            "repulsion": {"decay_length_angstrom": values[1]},
                            "cell": {"radius_um": values[2]},
                            "species": {"selectin": {"gamma_angstrom": values[0],
                                                     "wall_density_per_um2": values[3]}}})
    for got, want in zip(jax.tree_util.tree_leaves(mapped),
                         jax.tree_util.tree_leaves(expected.parameters()), strict=True):
        assert float(got[0]) == pytest.approx(float(want), rel=2e-6)
    weight = [i for i, (path, _) in enumerate(jax.tree_util.tree_leaves_with_path(
        expected.parameters())) if "weight_pn" in jax.tree_util.keystr(path)][0]
    assert group["exponents"][0, weight, 2] == pytest.approx(3.0, abs=1e-4)  # W ∝ a³


def test_e10_rows_convert_to_the_general_format():
    """E10's genotypes are scene keys (a knockout is a ligand density of 0), at each row's shear
    rate or E10's 1000 1/s; rows without sem get 20% of their mean; rows of one genotype
    share one simulated case; rows of other genotypes are dropped."""
    rows = [fit.Row(1, "a", "wild-type", 5.0, 0.5, None, ""),
            fit.Row(2, "b", "wild-type", 7.0, None, None, ""),
            fit.Row(3, "c", "CD18-/-", 28.0, 2.0, 500.0, ""),
            fit.Row(4, "d", "LFA-1-/-", 9.0, 1.0, None, "")]
    data = from_genotype_rows(rows)
    assert [m.line for m in data.measurements] == [1, 2, 3]
    assert data.measurements[1].velocity_sem_um_per_s == pytest.approx(1.4)
    assert dict(data.measurements[2].settings) == {
        "flow.shear_rate_per_s": 500.0, "species.integrin.wall_density_per_um2": 0.0}
    problem = Problem(data, (FitParameter("species.integrin.kf0_per_s", 100, 10, 1000),),
                      fit.Settings(duration_s=0.01))
    assert list(problem.case_of) == [0, 0, 1]
    assert problem.groups[0]["scene"].static.species_names == ("selectin", "integrin")
    assert len(problem.groups) == 2  # 1000 and 500 1/s run at their own rule dt


def test_shipped_e10_data_maps_wild_type_and_cd18_rows():
    rows = fit.load_rolling_data()
    used, skipped = fit.map_rows(rows)
    assert {row.genotype for row in used} == {"wild-type", "CD18-/-"}
    assert all("maps to no scene" in reason for reason in skipped.values())
    assert len(used) + len(skipped) == len(rows)


E10_HEADER = "source,genotype,mean_um_per_s,sem_um_per_s,wall_shear_rate_per_s,note\n"


@pytest.mark.parametrize("body, line, column", [
    ("a,wild-type,fast,,,\n", 3, "mean_um_per_s"),
    ("a,wild-type,5,-1,,\n", 3, "sem_um_per_s"),
    ("a,wild-type,5,,0,\n", 3, "wall_shear_rate_per_s"),
    ("a,wild-type,5,1,,\na,,4,1,,\n", 4, "genotype"),
    ("a,wild-type,5,1\n", 3, "wall_shear_rate_per_s"),
])
def test_malformed_e10_csv_names_line_and_column(tmp_path, body, line, column):
    path = _write(tmp_path, "# comment\n" + E10_HEADER + body)
    with pytest.raises(fit.DataError, match=f"line {line}.*column {column}"):
        fit.load_rolling_data(path)


def test_e10_csv_missing_header_column_is_named(tmp_path):
    path = _write(tmp_path, "source,genotype,sem_um_per_s\na,wild-type,1\n")
    with pytest.raises(fit.DataError, match="line 1, column mean_um_per_s"):
        fit.load_rolling_data(path)


def test_cli_exit_code_2_on_malformed_e10_csv(tmp_path, capsys):
    path = _write(tmp_path, E10_HEADER + "a,CD18-/-,nan-ish,,,\n")
    assert main(["fit", str(path), "--quick"]) == 2
    assert "line 2, column mean_um_per_s" in capsys.readouterr().err


def test_chi_square_weighs_rows_and_adds_paused_fractions(tmp_path):
    """The loss is χ² / Σ weight with χ² = Σ w [((V − V̂)/σ_V)² + ((P − P̂)/σ_P)² where given],
    σ² = sem² + sem_sim²: here by hand for two rows of given simulated statistics (no run), the
    second with a paused fraction and weight 2."""
    path = _write(tmp_path, "flow.shear_rate_per_s,mean_velocity_um_per_s,sem_um_per_s,"
                            "paused_fraction,paused_fraction_sem,weight\n"
                            "100,20,2,,,\n200,30,3,0.4,0.1,2\n")
    data = load_data(path, SCENE)
    problem = Problem(data, (FitParameter("species.selectin.kf0_per_s", 84, 8.4, 840),),
                      fit.Settings(duration_s=0.01))
    simulated = fitproblem.Statistics(np.array([25.0, 27.0]), np.array([1.0, 4.0]),
                                          np.array([0.1, 0.5]), np.array([0.0, 0.05]))
    chi2 = ((25 - 20) ** 2 / (2**2 + 1**2)
            + 2 * ((27 - 30) ** 2 / (3**2 + 4**2) + (0.5 - 0.4) ** 2 / (0.1**2 + 0.05**2)))
    assert float(problem.residual_loss(simulated)) == pytest.approx(chi2 / 3.0, rel=1e-6)
