"""Shared fixtures: building scenes and hand-placed bond states for mechanics tests."""

import contextlib
import dataclasses
import gc
import os
import tempfile

# Share compiled programs between this process and the CLI subprocesses of the tests.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), "jaxad-test-compilation-cache"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxad import simulate as simulate_module  # noqa: E402
from jaxad import step as step_module  # noqa: E402
from jaxad.scene import parse_scene  # noqa: E402


def tethered(scene_text, bonds, species="integrin"):
    """(static, parameters, state) for a scene with hand-placed, unbreakable bonds.

    `bonds` is a list of (wall_anchor_x, wall_anchor_y) in µm relative to the centre; each bond
    starts vertical (zero extension). Thresholds are huge so that no bond breaks, and the scene
    should set kf0_per_s = 0 so that no bond forms.
    """
    scene = parse_scene(scene_text)
    static = dataclasses.replace(scene.static, events_per_chunk=4,
                                 capacity=max(4, len(bonds)))
    parameters = scene.parameters()
    state = simulate_module.initial_state(static, parameters)
    slots = state.bonds[species]
    count = len(bonds)
    wall = np.zeros((static.capacity, 2))
    wall[:count] = np.asarray(bonds, float).reshape(count, 2)
    active = np.arange(static.capacity) < count
    slots = dataclasses.replace(
        slots,
        active=jnp.asarray(active),
        wall_anchor_x=jnp.asarray(wall[:, 0], static.dtype),
        wall_anchor_y=jnp.asarray(wall[:, 1], static.dtype),
        threshold=jnp.full((static.capacity,), 1e30, static.dtype),
    )
    return static, parameters, dataclasses.replace(state, bonds={**state.bonds, species: slots})


def run_steps(step, state, parameters, steps, record):
    """Scan `step` for `steps` steps, returning the final state and `record(state)` per step."""
    velocity = parameters.hydrodynamic_velocity_um_per_s()

    def body(current, _):
        current = step(current, parameters, velocity)
        return current, record(current)

    return jax.lax.scan(body, state, None, length=steps)


@contextlib.contextmanager
def counting_step_traces():
    """Within the block, record the `StaticConfig` of every trace of the step (each call of
    `jaxad.step.make_step`, which `jaxad.simulate` makes once per compiled chunk program);
    yields the list. Clear JAX's caches first where an earlier test may have compiled the same
    program, or it is not traced again."""
    traces = []
    original = step_module.make_step

    def counting(static, *arguments, **keywords):
        traces.append(static)
        return original(static, *arguments, **keywords)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(step_module, "make_step", counting)
        yield traces


@pytest.fixture(autouse=True, scope="module")
def release_compiled_programs():
    """Drop this module's compiled programs when it ends. XLA's CPU backend maps memory for each
    executable it keeps, and one process running the whole suite kept them all: the map count
    grew steadily, past 36 000 at 42% of the suite (2026-12-19), and a compile near the end
    segfaulted in two runs out of two, where the count extrapolates to the kernel's limit of
    65 530 maps (`vm.max_map_count`). Dropped per module, it peaked at 20 800 and the suite
    passed. A later module that needs a dropped program loads it from the persistent cache."""
    yield
    jax.clear_caches()
    gc.collect()


@pytest.fixture
def float64():
    """Enable float64 for one test and restore the previous setting afterwards."""
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", previous)


@dataclasses.dataclass
class DrawnAxes:
    """What one axes of a saved figure shows: its texts, and the data of its artists."""

    title: str
    xlabel: str
    ylabel: str
    lines: list  # (x, y, label) of each line with data
    meshes: list  # the value array of each pcolormesh (masked points as NaN)
    bars: list  # the height of each bar
    legend: list  # the legend's texts

    def line(self, label):
        """(x, y) of the line labelled `label`."""
        found = [(x, y) for x, y, name in self.lines if name == label]
        assert len(found) == 1, (label, [name for *_, name in self.lines])
        return found[0]


def _drawn(figure):
    import matplotlib.collections
    import matplotlib.patches

    drawn = []
    for ax in figure.axes:
        if ax.get_label() == "<colorbar>":
            continue
        legend = ax.get_legend()
        drawn.append(DrawnAxes(
            title=ax.get_title(), xlabel=ax.get_xlabel(), ylabel=ax.get_ylabel(),
            lines=[(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float),
                    line.get_label()) for line in ax.get_lines() if len(line.get_xdata())],
            meshes=[np.ma.filled(np.ma.asarray(mesh.get_array(), float), np.nan)
                    for mesh in ax.collections
                    if isinstance(mesh, matplotlib.collections.QuadMesh)],
            bars=[patch.get_height() for patch in ax.patches
                  if isinstance(patch, matplotlib.patches.Rectangle)],
            legend=[text.get_text() for text in legend.get_texts()] if legend else []))
    return drawn


@pytest.fixture
def saved_figures(monkeypatch):
    """Every figure the test saves (`matplotlib.figure.Figure.savefig`, which still writes the
    file), as {file name: (suptitle, [DrawnAxes per axes, colour bars left out])}, recorded as
    it is saved: tests then assert what a figure shows, not the size of its PNG."""
    from matplotlib.figure import Figure

    saved = {}
    original = Figure.savefig

    def savefig(figure, path, *args, **kwargs):
        title = figure._suptitle.get_text() if figure._suptitle else ""
        saved[os.path.basename(str(path))] = (title, _drawn(figure))
        return original(figure, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return saved


def assert_drew_data(saved_figures, name):
    """The figure saved as `name` has a titled axes that draws finite data (lines, bars or a
    mesh): a check of what it shows for figures whose exact content a test does not rebuild."""
    assert name in saved_figures, sorted(saved_figures)
    _, axes = saved_figures[name]
    drawn = [ax for ax in axes if ax.title or ax.xlabel or ax.ylabel]
    assert drawn, name
    values = [np.asarray(y, float) for ax in drawn for _, y, _ in ax.lines]
    values += [np.asarray(ax.bars, float) for ax in drawn] + [m for ax in drawn for m in ax.meshes]
    assert any(np.isfinite(v).any() for v in values if v.size), name


def pytest_collection_modifyitems(items):
    """The notebooks that nbmake collects (`--nbmake tests notebooks`) belong to the integration
    set, with the end-to-end tests: the default `python -m pytest` collects tests/ only, and
    `-m integration` selects them. (A notebooks/conftest.py would shadow this module for the
    tests' `from conftest import …` when both folders are collected in one run.)"""
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.integration)


def previous_model(scene_text):
    """`scene_text` on the previous calibrated model (`[model] preset = "previous"`), for tests
    of the engine's mechanics (sizing, growth, the reference's slip) whose cases were chosen on
    it."""
    return '[model]\npreset = "previous"\n' + scene_text
