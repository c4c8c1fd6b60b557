"""Reproducibility: same seed, same result; a vmapped element equals its single run; runs in
one process do not affect each other.

The tests share one scene, so that its compiled programs (per batch size, precision and chunk
length) serve several of them; the one that clears JAX's caches to count traces runs last."""

import jax
import numpy as np
import pytest
from conftest import counting_step_traces

from jaxad.scene import parse_scene
from jaxad.simulate import even_chunk_steps, simulate

SCENE = """
[scene]
duration_s = 0.1
chunk_steps = 3000
[species.selectin]
wall_density_per_um2 = 50.0
[species.integrin]
wall_density_per_um2 = 5.0
"""


def fingerprint(result, index=0):
    """Integer event counts (exact) and float statistics of one cell."""
    names = sorted(result.mean_bonds)
    counts = [int(result.formations[n][index]) for n in names]
    counts += [int(result.breakages[n][index]) for n in names]
    floats = [result.mean_velocity_um_per_s[index], result.paused_fraction[index]]
    floats += [result.mean_bonds[n][index] for n in names]
    return counts, np.asarray(floats)


def test_same_seed_same_result_and_different_seeds_differ():
    scene = parse_scene(SCENE)
    first = simulate(scene, progress=False)
    second = simulate(scene, progress=False)
    assert fingerprint(first)[0] == fingerprint(second)[0]
    np.testing.assert_array_equal(fingerprint(first)[1], fingerprint(second)[1])  # bitwise
    other = simulate(scene.replace(seed=1), progress=False)
    assert fingerprint(other)[0] != fingerprint(first)[0]
    assert first.formations["selectin"][0] > 3  # the run has enough events to tell


def test_vmapped_element_equals_its_single_run():
    scene = parse_scene(SCENE)
    batch = simulate(scene, seeds=[7, 8, 9, 10, 11], progress=False)
    for index, seed in [(0, 7), (3, 10)]:
        single = simulate(scene.replace(seed=seed), progress=False)
        counts, floats = fingerprint(batch, index)
        single_counts, single_floats = fingerprint(single)
        # Events are drawn per cell from its seed alone, so the event history is identical.
        assert counts == single_counts
        # Batch and single programs are compiled for different shapes; XLA may round sums over
        # slots differently (float32 ulp ~ 1e-7), which can shift a breakage by one step: with
        # ~7 bonds over 1e4 steps that moves the mean bond count by ~1e-4 of itself.
        np.testing.assert_allclose(floats, single_floats, rtol=1e-4, atol=1e-7)


def test_results_do_not_depend_on_chunk_length():
    scene = parse_scene(SCENE)
    long_chunks = simulate(scene, progress=False)
    short_chunks = simulate(scene.with_static(chunk_steps=700), progress=False)
    # pause windows (3300 steps) span chunks: every whole window closes, in both
    whole_windows = scene.total_steps // scene.static.pause_window_steps
    assert long_chunks.windows[0] == short_chunks.windows[0] == whole_windows > 0
    np.testing.assert_array_equal(long_chunks.velocity_histogram, short_chunks.velocity_histogram)
    assert fingerprint(long_chunks)[0] == fingerprint(short_chunks)[0]
    np.testing.assert_allclose(fingerprint(long_chunks)[1], fingerprint(short_chunks)[1],
                               rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("total, longest, stride, expected", [
    (333_333, 5000, 0, 4329),   # 10 s at 3e-5 s: 3²·7·11·13·37 steps
    (333_333, 5000, 33, 3663),  # with a trajectory every 33 steps: a multiple of 33 = 3·11
    (500_000, 5000, 50, 5000),  # even already
    (120, 5000, 0, 120),        # a run shorter than a chunk is one chunk
    (7919, 5000, 0, 5000),      # a prime: no even length, the old rule (and a shorter last)
    (7, 5000, 2, 6)])           # no even multiple of the stride: rounded down to it
def test_even_chunk_length_divides_the_run(total, longest, stride, expected):
    length = even_chunk_steps(total, longest, stride)
    assert length == expected and length <= longest and length % max(stride, 1) == 0


def test_two_simulations_in_one_process_do_not_interfere():
    scene = parse_scene(SCENE)
    before = simulate(scene, progress=False)
    # a different scene in between, in float64 (run inside jax.enable_x64)
    other = parse_scene(SCENE.replace("[scene]", '[scene]\nprecision = "float64"'))
    heavy = simulate(other, seeds=[3, 4], progress=False)
    assert heavy.mean_velocity_um_per_s.dtype == np.float64
    after = simulate(scene, progress=False)
    assert fingerprint(before)[0] == fingerprint(after)[0]
    np.testing.assert_array_equal(fingerprint(before)[1], fingerprint(after)[1])


def test_float32_and_float64_runs_of_a_seed_share_their_events():
    """Both precisions draw a seed's event uniforms in float32 (`EVENT_UNIFORM_DTYPE`), so a
    short run makes the same formations and breakages in each, and its statistics differ only
    by float32 rounding: 1e-3 relative allows a float32 drift of a few µm/s·ulp over 1e4 steps
    (an event flipped by rounding would shift the integer counts, which must match exactly; the
    seeds make at least 5 events each, enough for one flip to show)."""
    scene = parse_scene(SCENE)
    single = simulate(scene, seeds=[3, 4], progress=False)
    double = simulate(parse_scene(SCENE.replace("[scene]", '[scene]\nprecision = "float64"')),
                      seeds=[3, 4], progress=False)
    for index in range(2):
        counts, floats = fingerprint(single, index)
        double_counts, double_floats = fingerprint(double, index)
        assert counts == double_counts and sum(counts) >= 5
        np.testing.assert_allclose(floats, double_floats, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("seeds", [[0, 2**31], [5]])
def test_seeds_round_trip_in_result(seeds):
    # the module's scene, in batches of 2 and 1: the programs the tests above compiled
    result = simulate(parse_scene(SCENE), seeds=seeds, progress=False)
    np.testing.assert_array_equal(result.seeds, seeds)


def test_a_run_of_uneven_steps_compiles_one_chunk_program(monkeypatch):
    """3333 steps (0.1 s at 3e-5 s) with chunk_steps 3000 run as three chunks of 1111: the step
    is traced once, where the split 3000 + 333 (`even_chunk_steps` replaced by the plain
    `min`) traces it twice, and gives the same result (module docstring of `jaxad.simulate`)."""
    scene = parse_scene(SCENE.replace("duration_s = 0.1", "duration_s = 0.1\ndt_s = 3e-5"))
    assert scene.total_steps == 3333 and scene.static.chunk_steps == 3000

    def run_counting_traces():
        jax.clear_caches()  # an earlier test may have traced the same program
        with counting_step_traces() as traces:
            return simulate(scene, progress=False), len(traces)

    even, even_traces = run_counting_traces()
    monkeypatch.setattr("jaxad.simulate.sizing.even_chunk_steps",
                        lambda total, longest, stride: min(total, longest))
    uneven, uneven_traces = run_counting_traces()
    assert (even_traces, uneven_traces) == (1, 2)
    assert fingerprint(even)[0] == fingerprint(uneven)[0]
    np.testing.assert_allclose(fingerprint(even)[1], fingerprint(uneven)[1], rtol=1e-5, atol=1e-7)
