"""The step's runtime settings: the pause threshold (`[analysis] pause_threshold_um_per_s`) and
the smoothed kinetics' temperature (`[scene] smoothing_temperature`) are leaves of
`jaxad.state.Parameters`, not fields of the compiled `StaticConfig`, so scenes that differ only
in them run one compiled program, and each still does what it says.
"""

import jax
import numpy as np
from conftest import counting_step_traces

from jaxad.scene import parse_scene
from jaxad.simulate import simulate

SEEDS = np.arange(2)

PAUSE_SCENE = """
[scene]
duration_s = 0.3
chunk_steps = 2000
effects = ["gravity", "repulsion", "slip_on_rate", "trajectory"]
[analysis]
pause_threshold_um_per_s = {threshold}
[species.selectin]
wall_density_per_um2 = 10.0
"""

THRESHOLDS_UM_PER_S = (0.0, 1.0, 30.0, 1e5)
"""0 pauses only a window in which the cell went back, 1e5 µm/s (above V_H ≈ 300 µm/s) every
window; between, rolling at 10 sLeˣ/µm² pauses in some windows."""


def _recounted_paused_windows(scene, result, threshold):
    """Paused windows per cell recounted from the trajectory, whose samples close the same
    pause windows (tests/test_formation_supply.py counts pauses the same way)."""
    window = scene.static.pause_window_steps // scene.static.trajectory_stride_steps
    samples = result.trajectory["distance_um"]
    distance = np.concatenate([np.zeros((len(samples), 1)), samples], axis=1)
    closed = (distance.shape[1] - 1) // window
    moved = distance[:, window:closed * window + 1:window] - distance[:, 0:closed * window:window]
    interval = scene.static.trajectory_stride_steps * scene.static.dt_s
    return (moved / (window * interval) < threshold).sum(axis=1)


def test_pause_threshold_changes_no_program_and_the_paused_fraction():
    """Four thresholds, one trace of the step: the first scene compiles the chunk program and
    the others reuse it. The runs move identically (the threshold is analysis only), and each
    one's paused windows are those of its own threshold, recounted from the trajectory: all at
    1e5 µm/s, and counts that grow with the threshold and differ between thresholds."""
    scenes = [parse_scene(PAUSE_SCENE.format(threshold=t)) for t in THRESHOLDS_UM_PER_S]
    assert len({scene.static for scene in scenes}) == 1
    jax.clear_caches()  # an earlier test may have traced the same program
    with counting_step_traces() as traces:
        results = [simulate(scenes[0], seeds=SEEDS, progress=False)]
        first_traces = len(traces)
        results += [simulate(scene, seeds=SEEDS, progress=False) for scene in scenes[1:]]
    assert first_traces >= 1 and len(traces) == first_traces
    paused = []
    for scene, result, threshold in zip(scenes, results, THRESHOLDS_UM_PER_S, strict=True):
        np.testing.assert_array_equal(result.trajectory["distance_um"],
                                      results[0].trajectory["distance_um"])
        assert np.all(result.windows > 0)
        counted = np.rint(result.paused_fraction * result.windows).astype(int)
        np.testing.assert_array_equal(counted,
                                      _recounted_paused_windows(scene, result, threshold))
        paused.append(counted)
    paused = np.asarray(paused)
    assert np.all(paused[-1] == results[-1].windows)
    assert np.all(np.diff(paused, axis=0) >= 0) and len({tuple(row) for row in paused}) >= 3


def test_smoothing_temperature_changes_no_program():
    """Smoothed kinetics at two temperatures: one trace of the step, and results that differ
    (T moves each event's decision by c·T of integrated hazard), from the same seeds."""
    text = ("[scene]\nduration_s = 0.05\nkinetics = 'smoothed'\nsmoothing_temperature = {t}\n"
            "[species.selectin]\nwall_density_per_um2 = 10.0\n")
    scenes = [parse_scene(text.format(t=t)) for t in (1e-3, 0.5)]
    assert scenes[0].static == scenes[1].static
    jax.clear_caches()
    with counting_step_traces() as traces:
        cold = simulate(scenes[0], seeds=SEEDS, progress=False)
        first_traces = len(traces)
        warm = simulate(scenes[1], seeds=SEEDS, progress=False)
    assert first_traces >= 1 and len(traces) == first_traces
    assert cold.formations["selectin"].sum() > 0
    assert not np.array_equal(cold.mean_velocity_um_per_s, warm.mean_velocity_um_per_s)
