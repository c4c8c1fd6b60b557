"""jaxad: batched, differentiable adhesive dynamics of leukocytes in shear flow.

Layers, bottom to top (`LAYERS`; a module imports only its own layer and those below it, with
no import cycle anywhere: tests/test_imports.py; docs/design/overview.md, "Layers"): `units`,
`numerics`, `published` → `physics` → `parameters`, `presets`, `state`, `timestep`, `scene`,
`validation` → `step`, `formation_phase`, `integrators`, `kinetics_modes`, `pauses`,
`reference_state`, `reference` → `simulate`, `differentiable`, `checkpoint`, `progress` →
`analysis` → `sweep` → `fitdata`, `fitsettings`, `fitproblem`, `estimators`, `uncertainty`,
`fit` → `adaptive`, `plot`, `fit_plots`, `cli`.
"""

import os as _os

import jax as _jax

__version__ = "0.1.0"

LAYERS = (
    ("units", "numerics", "published"),
    ("physics",),
    ("parameters", "presets", "state", "timestep", "scene", "validation"),
    ("step", "formation_phase", "integrators", "kinetics_modes", "pauses", "reference_state",
     "reference"),
    ("simulate", "differentiable", "checkpoint", "progress"),
    ("analysis",),
    ("sweep",),
    ("fitdata", "fitsettings", "fitproblem", "estimators", "uncertainty", "fit"),
    ("adaptive", "plot", "fit_plots", "cli"),
)
"""The modules and packages of jaxad by layer, bottom to top (the module docstring)."""

# One XLA host device per core, so that `jaxad.simulate` can run batch slices on every core
# concurrently (XLA runs one CPU device's loop on one thread). Set JAXAD_CPU_DEVICES to
# override, or put your own --xla_force_host_platform_device_count in XLA_FLAGS. Set through
# JAX's config, not the environment, so that subprocesses a user starts inherit nothing; it
# only acts if JAX has not started its backends yet, and does not affect GPU devices.
if "xla_force_host_platform_device_count" not in _os.environ.get("XLA_FLAGS", ""):
    try:
        _jax.config.update("jax_num_cpu_devices",
                           int(_os.environ.get("JAXAD_CPU_DEVICES") or _os.cpu_count() or 1))
    except RuntimeError:  # the backends already run: keep the devices they have
        pass
