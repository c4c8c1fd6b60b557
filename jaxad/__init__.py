"""jaxad: batched, differentiable adhesive dynamics of leukocytes in shear flow.

Layers, bottom to top (imports go one way only, docs/design/overview.md, "Layers"): `units`,
`numerics` → `physics` → `parameters` → `state`, `scene` → `step` → `simulate` → `sweep` →
`analysis` → `refine` → `adaptive` → `fit` → `plot`, `cli`. The one exception: `sweep.run`,
`sweep.assemble`, `analysis.label_states` and `analysis.boundary` hand an adaptive sweep's
store or dataset to `adaptive` through an import inside the function.
"""

import os as _os

import jax as _jax

__version__ = "0.1.0"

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
