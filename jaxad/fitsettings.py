"""A fit's run settings (layer 8, below `jaxad.fitproblem`): the `Settings` record with its
checks, the gradient estimators' names, the `--quick` smoke-test settings and the command-line
options that map onto the fields. `jaxad.fitproblem`, `jaxad.estimators`, `jaxad.uncertainty`
and `jaxad.fit` all read this one record; `jaxad.fit` re-exports it.
"""

import argparse
import dataclasses
from collections.abc import Collection

from . import differentiable


class FitError(ValueError):
    """A fit was asked for something invalid (unknown parameter, empty box, no usable rows)."""


ESTIMATORS = ("differences", "spsa", "pathwise", "annealed", "straight-through",
              "control-variate")
"""The gradient estimators' names (`Settings.estimator`; module docstring)."""
SMOOTHED_ESTIMATORS = ("pathwise", "annealed")
"""Estimators whose loss is the smoothed model's; the others' is the exact model's."""
DEFAULT_ESTIMATOR = "differences"
"""The default gradient estimator (`jaxad.estimators`); docs/guide/fitting.md says why."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """Run settings of a fit.

    Arguments: `duration_s` simulated time per run (s; it replaces the scene's); `dt_s` the time
    step (s; None: the scene's, or the rule at each row's shear rate,
    `jaxad.scene.default_dt_s`); `seeds` the seeds every row runs (common random numbers);
    `steps`, `restarts` optimiser steps per start and starts; `learning_rate` Adam's step per
    unit ln θ, cosine-decayed to `final_learning_rate` at the last step (None: constant);
    `temperature` the smoothed model's T (units of integrated hazard), cooled to
    `final_temperature` by "annealed"; `estimator` one of `jaxad.estimators.ESTIMATORS`;
    `perturbation` the exact-model differences' ± step in ln θ; `polish_steps` the most
    Gauss–Newton steps after the optimiser (`polish`, 0: none); `control_seeds` the control
    variate's CRN seeds (None: a quarter of `seeds`, at least 2); `bootstrap` replicates of the
    bootstrap interval; `start_seed` the random seed of the starts and of the bootstrap.

    The defaults are those of the full-length parameter recovery
    (experiments/parameter_recovery.py, docs/results/gradients.md).
    Raises: `FitError` for a setting outside its range or an unknown estimator."""

    duration_s: float = 2.0
    dt_s: float | None = None
    seeds: tuple[int, ...] = tuple(range(16))
    steps: int = 30
    restarts: int = 1
    learning_rate: float = 0.2
    final_learning_rate: float | None = 0.02
    temperature: float = differentiable.DEFAULT_TEMPERATURE
    final_temperature: float = 0.01
    estimator: str = DEFAULT_ESTIMATOR
    perturbation: float = 0.1
    control_seeds: int | None = None
    bootstrap: int = 200
    polish_steps: int = 3
    start_seed: int = 0
    warn_dt: bool = True
    """Whether a `dt_s` above the 2% rule (`jaxad.scene.default_dt_s`) gives a
    `jaxad.scene.TimeStepWarning`: false for a dt that jaxad chose itself (`QUICK`'s), so that
    no one is warned about a setting they never made. A scene file's own dt above the rule
    always warns."""

    def __post_init__(self):
        for name in ("learning_rate", "perturbation", "duration_s", "temperature",
                     "final_temperature"):
            if not getattr(self, name) > 0:
                raise FitError(f"fit setting {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("steps", "restarts"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise FitError(f"fit setting {name} must be an integer ≥ 1, got "
                               f"{getattr(self, name)!r}")
        for name in ("bootstrap", "polish_steps"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise FitError(f"fit setting {name} must be an integer ≥ 0, got "
                               f"{getattr(self, name)!r}")
        if self.estimator not in ESTIMATORS:
            raise FitError(f"estimator {self.estimator!r} is not one of "
                           + ", ".join(ESTIMATORS))
        if len(self.seeds) == 0:
            raise FitError("fit setting seeds must name at least one seed")
        if self.control_seeds is not None and not (
                isinstance(self.control_seeds, int) and 1 <= self.control_seeds):
            raise FitError(f"fit setting control_seeds must be an integer ≥ 1 (or None), got "
                           f"{self.control_seeds!r}")
        if self.final_learning_rate is not None and not self.final_learning_rate > 0:
            raise FitError("fit setting final_learning_rate must be > 0 (or None for a "
                           f"constant learning rate), got {self.final_learning_rate!r}")

    @property
    def exact(self) -> bool:
        """Whether the fitted model is the exact one (every estimator but the smoothed ones)."""
        return self.estimator not in SMOOTHED_ESTIMATORS

    @property
    def model(self) -> str:
        """"exact" or "smoothed": the model whose loss the estimator descends."""
        return "exact" if self.exact else "smoothed"


QUICK = Settings(duration_s=0.1, dt_s=1e-5, seeds=(0, 1), steps=8, restarts=2,
                 learning_rate=0.25, final_learning_rate=None, bootstrap=50, polish_steps=1,
                 warn_dt=False)
"""A smoke test of the fitting pipeline (`jaxad fit --quick`) on this project's 2-core CI, not
a fit: 8 steps on 0.1-s runs over 2 seeds are too few and too short for the optimiser to
settle. Its dt is 1e-5 s, 2× the 2% rule's 5e-6 s at E10's 1000 1/s (its bias there:
docs/results/accuracy.md); jaxad chose it, so it gives no `jaxad.scene.TimeStepWarning`
(`warn_dt`)."""


SETTINGS_OPTIONS = {
    "duration": ("duration_s", float, "simulated s per run"),
    "seeds": ("seeds", int, "seeds per row (0, 1, …, N − 1)"),
    "steps": ("steps", int, "optimiser steps per start"),
    "restarts": ("restarts", int, "starts (the first at the given start, the others random "
                                  "in the box)"),
    "learning_rate": ("learning_rate", float, "Adam's step per unit ln θ"),
    "final_learning_rate": ("final_learning_rate", float,
                            "Adam's step at the last step (cosine decay)"),
    "estimator": ("estimator", str, "gradient estimator: " + ", ".join(ESTIMATORS)),
    "perturbation": ("perturbation", float, "the exact-model differences' ± step in ln θ"),
    "temperature": ("temperature", float, "the smoothed model's T"),
    "final_temperature": ("final_temperature", float, "T at the last step (annealed)"),
    "control_seeds": ("control_seeds", int, "seeds of the control variate's CRN differences"),
    "bootstrap": ("bootstrap", int, "bootstrap replicates of the intervals (0: none)"),
    "polish_steps": ("polish_steps", int, "most Gauss–Newton steps after the optimiser "
                                          "(0: none)"),
}
"""Command-line options of a fit's `Settings` (option dest → field, type, help)."""


def add_settings_options(parser: argparse.ArgumentParser, defaults: Settings,
                         omit: Collection[str] = ()) -> None:
    """Add the options of `SETTINGS_OPTIONS` to a parser.

    Arguments: `parser` the argparse parser (or subparser); `defaults` the settings each help
    text shows (an option left out keeps its value, `settings_from_options`); `omit` option
    names (the dests of `SETTINGS_OPTIONS`) not to add."""
    for dest, (field, kind, text) in SETTINGS_OPTIONS.items():
        if dest in omit:
            continue
        shown = getattr(defaults, field)
        shown = len(shown) if field == "seeds" else shown
        parser.add_argument("--" + dest.replace("_", "-"), dest=dest, type=kind, default=None,
                            choices=ESTIMATORS if field == "estimator" else None,
                            help=text + ("" if shown is None else f" (default {shown})"))


def settings_from_options(arguments: argparse.Namespace, base: Settings) -> Settings:
    """The settings a command line asks for.

    Arguments: `arguments` parsed by a parser with `add_settings_options`; `base` the
    settings of the options not given.
    Returns: `base` with the fields given on the command line replaced (`--seeds N` gives the
    seeds 0, 1, …, N − 1)."""
    given = {field: getattr(arguments, dest) for dest, (field, _, _) in SETTINGS_OPTIONS.items()
             if getattr(arguments, dest, None) is not None}
    if "seeds" in given:
        given["seeds"] = tuple(range(given["seeds"]))
    return dataclasses.replace(base, **given)
