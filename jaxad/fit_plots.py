"""Figures of a fit (layer 9): data against fit, bars per measurement, and the loss curve of a
`jaxad.fit.fit` report, drawn with matplotlib.

Each function returns the `matplotlib.axes.Axes` it drew on; save it with `jaxad.plot.save`.
Scene keys are labelled in plain words with their units (`key_label`).
"""

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from matplotlib.axes import Axes

from .plot import SHORT_NAMES


def fit_bars(report: dict, ax: Axes | None = None) -> Axes:
    """Simulated and measured mean velocities (µm/s) per measurement of a `jaxad.fit.fit`
    report (or of `jaxad.fit.predict`'s list under "measurements"), with error bars: the row's
    σ (sem² + the simulation's sem²)^½, and the simulation's standard error over seeds.
    Returns: the axes."""
    rows = report["measurements"]
    labels = [(row["label"] or ", ".join(f"{key.split('.')[-1]} {value:g}"
                                          for key, value in row["settings"].items()))
              + f"\n(row {row['row']})" for row in rows]
    ax = ax or plt.subplots(figsize=(1.8 * len(labels) + 2, 4.2))[1]
    positions = np.arange(len(labels))
    ax.bar(positions - 0.2, [r["measured_um_per_s"] for r in rows], 0.4,
           yerr=[r["sigma_um_per_s"] for r in rows], capsize=4, label="measured")
    ax.bar(positions + 0.2, [r["simulated_um_per_s"] for r in rows], 0.4,
           yerr=[r["simulated_sem_um_per_s"] for r in rows], capsize=4, label="simulated")
    ax.set_xticks(positions, labels, fontsize=8)
    ax.set_ylabel("mean rolling velocity (µm/s)")
    ax.set_title("Mean rolling velocity: simulation vs measurement")
    ax.legend()
    return ax


def _fit_axis_key(rows):
    """The scene key to put on the x axis: set in every row, with the most distinct values (at
    least 2); None if there is none."""
    keys = [key for key in rows[0]["settings"] if all(key in r["settings"] for r in rows)]
    counts = {key: len({r["settings"][key] for r in rows}) for key in keys}
    best = max(counts, key=counts.get, default=None)
    return best if best is not None and counts[best] >= 2 else None


def key_label(key: str) -> str:
    """A scene key in words with its unit, e.g. "selectin wall density (1/µm²)"."""
    from .scene import SCHEMA, SPECIES_SCHEMA

    parts = key.split(".")
    schema = SPECIES_SCHEMA.get(parts[-1]) if parts[0] == "species" else SCHEMA.get(
        parts[0], {}).get(parts[-1])
    unit = schema.unit if schema is not None else ""
    name = SHORT_NAMES.get(parts[-1], parts[-1].replace("_", " "))
    if parts[0] == "species":
        name = f"{parts[1]} {name}"
    return f"{name} ({unit})" if unit else name


def _value_with_unit(key, value):
    label = key_label(key)
    name, _, unit = label.partition(" (")
    return f"{name} {value:g} {unit.rstrip(')')}".rstrip()


def _fit_series(ax, rows, x, measured, measured_error, simulated, simulated_error):
    """One measured (points) and simulated (line) series per combination of the other keys."""
    others = sorted({tuple((k, v) for k, v in r["settings"].items() if k != x) for r in rows})
    for colour, other in enumerate(others):
        members = sorted((r for r in rows if tuple((k, v) for k, v in r["settings"].items()
                                                    if k != x) == other),
                         key=lambda r: r["settings"][x])
        xs = [r["settings"][x] for r in members]
        name = ", ".join(_value_with_unit(k, v) for k, v in other) or "data"
        ax.errorbar(xs, [r[measured] for r in members],
                    yerr=[r[measured_error] for r in members], fmt="o", color=f"C{colour}",
                    capsize=3, label=f"measured: {name}")
        ax.errorbar(xs, [r[simulated] for r in members],
                    yerr=[r[simulated_error] for r in members], fmt="s--", color=f"C{colour}",
                    alpha=0.7, capsize=2, markerfacecolor="none", label=f"fit: {name}")
    positive = min(r["settings"][x] for r in rows) > 0
    spread = max(r["settings"][x] for r in rows) / max(min(r["settings"][x] for r in rows),
                                                        1e-300)
    if positive and spread >= 10:
        ax.set_xscale("log")
        plain = matplotlib.ticker.FuncFormatter(lambda value, _: f"{value:g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain if spread < 100 else matplotlib.ticker.NullFormatter())
    ax.set_xlabel(key_label(x))


def fit_figure(report: dict) -> Axes:
    """Data against fit of a `jaxad.fit.fit` report: the measured mean velocities (µm/s, ± σ of
    the row's sem) and the fitted model's (± its sem over seeds) against the scene key that varies
    most over the rows, one series per combination of the other keys (and a panel of paused
    fractions when the data give them); bars per row when no key varies.
    Returns: the first axes (save with `save`)."""
    rows = report["measurements"]
    x = _fit_axis_key(rows)
    if x is None:
        return fit_bars(report)
    paused = [r for r in rows if "measured_paused_fraction" in r]
    panels = plt.subplots(1, 2 if paused else 1, figsize=(11 if paused else 6.4, 4.4),
                          squeeze=False)[1][0]
    _fit_series(panels[0], rows, x, "measured_um_per_s", "sem_um_per_s",
                "simulated_um_per_s", "simulated_sem_um_per_s")
    panels[0].set_ylabel("mean rolling velocity (µm/s)")
    panels[0].set_title(f"Data against fit ({report.get('estimator', '')}, "
                        f"{report.get('model', '')} model)")
    panels[0].legend(fontsize=7)
    if paused:
        _fit_series(panels[1], paused, x, "measured_paused_fraction", "paused_fraction_sem",
                    "simulated_paused_fraction", "simulated_paused_fraction_sem")
        panels[1].set_ylabel("paused fraction")
        panels[1].legend(fontsize=7)
    return panels[0]


def loss_curve(report: dict, ax: Axes | None = None) -> Axes:
    """The best start's loss (mean squared standardised residual) against optimiser step, from
    a `jaxad.fit.fit` report. Returns: the axes."""
    ax = ax or plt.subplots(figsize=(5.0, 3.6))[1]
    ax.semilogy(np.arange(1, len(report["loss_history"]) + 1), report["loss_history"], "o-")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("loss (mean squared residual / σ², dimensionless)")
    ax.set_title("Fit progress (best of the starts)")
    return ax
