"""Runtime guards under jit (issue 9, item 6): a cell whose state goes non-finite mid-run is
reported with the step at which it happened, marked invalid, and never averaged in."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxad import simulate as simulate_module
from jaxad.analysis import INVALID, classify, standard_error, summary, valid_mean
from jaxad.scene import parse_scene
from jaxad.simulate import simulate
from jaxad.step import FLAG_NONFINITE

FLOAT32_MAX = float(np.finfo(np.float32).max)


def test_overflowing_cell_is_reported_at_its_step_and_invalid(monkeypatch):
    """Two free spheres; the second at a shear rate (1e35 1/s, dt 1 s) no scene allows, so that
    its float32 distance passes FLOAT32_MAX after about a thousand steps. The validators are
    bypassed: this is the guard for what validation cannot foresee. The step recorded must be
    the one predicted from the (linear in G) free velocity; the first cell is untouched."""
    monkeypatch.setattr("jaxad.simulate.inputs.validate_parameters", lambda parameters: parameters)
    monkeypatch.setattr("jaxad.simulate.loop.validate_scene", lambda scene: scene)
    scene = parse_scene("[scene]\nduration_s = 2000.0\ndt_s = 1e-4\nchunk_steps = 500\n")
    scene = scene.with_static(dt_s=1.0, pause_window_steps=1)
    shear = np.array([100.0, 1e35])
    parameters = dataclasses.replace(simulate_module.batch_parameters(scene.parameters(), 2),
                                     shear_rate_per_s=jnp.asarray(shear, jnp.float32))
    result = simulate(scene, parameters, seeds=[0, 1])

    velocity_per_shear = float(scene.parameters().hydrodynamic_velocity_um_per_s()) / 100.0
    predicted = FLOAT32_MAX / (velocity_per_shear * shear[1] * 1.0) - 1  # 0-based step index
    assert result.first_nonfinite_step[0] == -1 and result.valid[0]
    assert result.first_nonfinite_step[1] == pytest.approx(predicted, rel=0.01)
    assert 0 < result.first_nonfinite_step[1] < scene.total_steps
    assert result.flags[1] & FLAG_NONFINITE and not result.flags[0] & FLAG_NONFINITE
    assert not result.valid[1]

    # never averaged in: its statistics are NaN, its state "invalid", and the analysis helpers
    # average over the valid cell only
    assert np.isnan(result.mean_velocity_um_per_s[1]) and np.isnan(result.paused_fraction[1])
    assert np.isfinite(result.velocity_ratio[0])
    assert result.velocity_ratio[0] == pytest.approx(1.0, abs=1e-4)
    assert list(classify(result.velocity_ratio)) == ["no_adhesion", INVALID]
    assert valid_mean(result.velocity_ratio) == result.velocity_ratio[0]
    report = summary(result, 1)
    assert report["valid"] is False and report["state"] == INVALID
    assert report["first_nonfinite_step"] == result.first_nonfinite_step[1]
    assert report["mean_velocity_um_per_s"] is None  # JSON null, not NaN


def test_classify_and_averages_treat_nan_as_invalid():
    assert classify(np.nan) == INVALID and classify(np.inf) == INVALID
    assert list(classify(np.array([0.9, np.nan, 0.01]))) == ["no_adhesion", INVALID,
                                                            "firm_adhesion"]
    values = np.array([1.0, np.nan, 3.0])
    assert valid_mean(values) == 2.0
    assert standard_error(values) == pytest.approx(np.std([1.0, 3.0], ddof=1) / np.sqrt(2))
    assert np.isnan(standard_error(np.array([1.0, np.nan])))
    assert np.isnan(valid_mean(np.array([np.nan, np.nan])))
