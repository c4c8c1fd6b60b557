"""Summaries, figures and Markdown tables of `accuracy_cost.py`'s report (its JSON object as a
dict): the cheapest setting per bias level, the defaults that pass everywhere, implicit against
explicit. It needs no simulation (`accuracy_cost.py` runs them and imports this module).

    python benchmarks/accuracy_report.py [DIR]   # redraw from DIR/accuracy_cost.json

Redrawing recomputes the summaries derived from the scenes (`defaults`,
`implicit_versus_explicit`) and writes them back into the JSON file.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np

from jaxad.analysis import bias_verdict, t_half_width

STATISTICS = ("velocity_ratio", "paused_fraction", "mean_bonds", "mean_lifetime_s")
STATISTIC_LABELS = {"velocity_ratio": "mean V/V_H", "paused_fraction": "paused fraction",
                    "mean_bonds": "mean bonds", "mean_lifetime_s": "mean bond lifetime"}
THRESHOLDS = (0.01, 0.02, 0.05)
"""The per-seed statistics of every run (`accuracy_cost.per_seed`), their labels, and the
relative bias levels the tables rank settings by."""


def reference_summary(record):
    """Mean, per-seed standard deviation and 95% CI of each statistic of the reference."""
    summary = {}
    for name in STATISTICS:
        values = np.asarray(record["statistics"][name], np.float64)
        finite = values[np.isfinite(values)]
        summary[name] = dict(mean=float(finite.mean()) if len(finite) else math.nan,
                             seed_sd=float(finite.std(ddof=1)) if len(finite) > 1 else math.nan,
                             ci=t_half_width(finite), seeds=int(len(finite)))
    return summary


def cheapest(points, statistic, threshold):
    """(the cheapest point whose `statistic` bias is under `threshold` with its whole CI,
    a cheaper point whose bias is not resolved from zero by a CI wider than the threshold or
    None) — by wall seconds per simulated cell-second."""
    ranked = sorted((p for p in points if p["bias"] is not None),
                    key=lambda p: p["cost"]["wall_s_per_simulated_cell_s"])
    confirmed = next((p for p in ranked
                      if bias_verdict(p["bias"][statistic], threshold) == "yes"), None)
    unresolved = next((p for p in ranked
                       if bias_verdict(p["bias"][statistic], threshold) == "unresolved"), None)
    if unresolved is not None and confirmed is not None and (
            unresolved["cost"]["wall_s_per_simulated_cell_s"]
            >= confirmed["cost"]["wall_s_per_simulated_cell_s"]):
        unresolved = None
    return confirmed, unresolved


def passes_everywhere(scenes, setting, threshold, rule="confirmed"):
    """Whether `setting` (a dict) has every statistic's bias under `threshold` on every scene.

    rule "confirmed": `bias_verdict` says "yes" (the whole 95% CI lies within ±threshold; a bias
    not resolved by a wider CI does not pass); rule "point": |bias| ≤ threshold.
    """
    for scene in scenes.values():
        point = next((p for p in scene["points"]
                      if p["setting"] == setting and p["group"] == "long"), None)
        if point is None or point["bias"] is None:
            return False
        for bias in point["bias"].values():
            if not math.isfinite(bias["relative_bias"]):
                continue
            if rule == "point" and abs(bias["relative_bias"]) > threshold:
                return False
            if rule == "confirmed" and bias_verdict(bias, threshold) != "yes":
                return False
    return True


def implicit_versus_explicit(scenes, threshold=0.02):
    """Largest valid explicit dt and largest implicit dt with |bias of V/V_H| under
    `threshold` (point estimate and 95% CI) over the short runs of each scene, and their ratio."""
    rows = {}
    for name, scene in scenes.items():
        largest = {}
        for point in scene["points"]:
            if point["group"] != "short" or point["bias"] is None:
                continue
            bias = point["bias"]["velocity_ratio"]
            if abs(bias["relative_bias"]) + bias["relative_ci"] <= threshold:
                integrator = point["setting"]["integrator"]
                largest[integrator] = max(largest.get(integrator, 0), point["setting"]["dt_s"])
        explicit, implicit = largest.get("explicit"), largest.get("implicit")
        invalid = [p["setting"]["dt_s"] for p in scene["points"]
                   if p["group"] == "short" and p["bias"] is None]
        rows[name] = dict(largest_explicit_dt_s=explicit, largest_implicit_dt_s=implicit,
                          ratio=implicit / explicit if explicit and implicit else None,
                          invalid_dt_s=invalid)
    return rows


def choose_defaults(scenes, threshold=0.02):
    """The cheapest implicit or explicit float32 exact setting (dt, auto or fixed capacity)
    that `passes_everywhere` at `threshold`, by each rule, with the settings tried."""
    candidates = {}
    for scene in scenes.values():
        for point in scene["points"]:
            setting = point["setting"]
            if (point["group"] == "long" and setting["kinetics"] == "exact"
                    and setting["precision"] == "float32"):
                key = json.dumps(setting, sort_keys=True)
                candidates.setdefault(key, []).append(point["cost"]["wall_s_per_simulated_cell_s"])
    ranked = sorted(candidates, key=lambda key: max(candidates[key]))
    tried = [dict(setting=json.loads(key), **{
        rule: passes_everywhere(scenes, json.loads(key), threshold, rule)
        for rule in ("confirmed", "point")}) for key in ranked]
    return dict(threshold=threshold, tried=tried, **{
        f"chosen_{rule}": next((row["setting"] for row in tried if row[rule]), None)
        for rule in ("confirmed", "point")})


def finite(value):
    """`value` with NaN and infinities replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value



FAMILY_STYLES = {
    "implicit float32": dict(color="tab:blue", marker="o"),
    "implicit float64": dict(color="tab:purple", marker="s"),
    "explicit float32": dict(color="tab:red", marker="^"),
    "smoothed": dict(color="tab:green", marker="D"),
    "fixed capacity": dict(color="tab:orange", marker="P"),
}


def _save(plt, figure, title, path):
    """Title, lay out and write `figure` to `path` (PNG, 120 dpi), then close it."""
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _valid_points(scene, statistic="velocity_ratio"):
    return [p for p in scene["points"] if p["bias"] is not None
            and math.isfinite(p["bias"][statistic]["relative_bias"])]


def pareto_front(points, statistic="velocity_ratio"):
    """Points not dominated in (cost, |bias| + CI): each cheaper point has a larger bound."""
    ranked = sorted(points, key=lambda p: p["cost"]["wall_s_per_simulated_cell_s"])
    front, best = [], math.inf
    for point in ranked:
        bias = point["bias"][statistic]
        bound = abs(bias["relative_bias"]) + bias["relative_ci"]
        if bound < best:
            front.append(point)
            best = bound
    return front


def _scene_axes(plt, count, width=4.6, height=3.8):
    columns = min(count, 2)
    rows = math.ceil(count / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(width * columns, height * rows),
                                squeeze=False)
    for axis in axes.flat[count:]:
        axis.set_visible(False)
    return figure, list(axes.flat[:count])


def plot_pareto(report, path):
    plt = _plt()
    scenes = report["scenes"]
    figure, axes = _scene_axes(plt, len(scenes))
    for axis, scene in zip(axes, scenes.values(), strict=True):
        points = _valid_points(scene)
        for point in points:
            bias = point["bias"]["velocity_ratio"]
            size, ci = abs(bias["relative_bias"]) * 100, bias["relative_ci"] * 100
            style = FAMILY_STYLES[point["family"]]
            cost = point["cost"]["wall_s_per_simulated_cell_s"]
            hollow = point["group"] == "short"
            if size <= ci:  # not resolved from zero: plot the CI as an upper bound
                axis.plot(cost, ci, marker="v", color=style["color"], linestyle="none",
                          markerfacecolor="none" if hollow else style["color"])
            else:
                axis.errorbar(cost, size, yerr=ci, marker=style["marker"], color=style["color"],
                              markerfacecolor="none" if hollow else style["color"], capsize=2)
            axis.annotate(f"{point['setting']['dt_s']:g}", (cost, max(size, ci)), fontsize=6,
                          xytext=(3, 3), textcoords="offset points")
        front = pareto_front([p for p in points if p["group"] == "long"])
        axis.plot([p["cost"]["wall_s_per_simulated_cell_s"] for p in front],
                  [max(abs(p["bias"]["velocity_ratio"]["relative_bias"]),
                       p["bias"]["velocity_ratio"]["relative_ci"]) * 100 for p in front],
                  color="grey", linewidth=0.8, zorder=0)
        statistical = reference_summary(scene["float32_reference"])["velocity_ratio"]
        axis.axhline(100 * statistical["ci"] / abs(statistical["mean"]), color="grey",
                     linestyle="--", linewidth=0.8,
                     label=f"statistical 95% CI, {statistical['seeds']} seeds")
        axis.axhline(2.0, color="black", linestyle=":", linewidth=0.8, label="2% bias")
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("cost (wall s per simulated cell-second)")
        axis.set_ylabel("|bias of mean V/V_H| (% of reference)")
        axis.set_title(scene["description"], fontsize=9)
    for family, style in FAMILY_STYLES.items():
        axes[0].plot([], [], linestyle="none", label=family, **style)
    axes[0].plot([], [], marker="v", color="black", linestyle="none", label="below its CI")
    axes[0].plot([], [], marker="o", color="black", markerfacecolor="none", linestyle="none",
                 label=f"short run ({report['explicit_duration_s']:g} s)")
    axes[0].legend(fontsize=6)
    _save(plt, figure, "Bias of mean V/V_H against cost (labels: dt in s; bars: paired 95% CI)",
          path)


def plot_bias_against_dt(report, path):
    plt = _plt()
    figure, axes = plt.subplots(1, len(STATISTICS), figsize=(4.2 * len(STATISTICS), 3.6))
    for axis, statistic in zip(axes, STATISTICS, strict=True):
        for number, (name, scene) in enumerate(report["scenes"].items()):
            color = f"C{number}"
            for group, integrator, line in (("long", "implicit", "-"),
                                            ("short", "explicit", "none")):
                points = sorted((p for p in _valid_points(scene, statistic)
                                 if p["group"] == group and p["family"] == f"{integrator} float32"),
                                key=lambda p: p["setting"]["dt_s"])
                if not points:
                    continue
                axis.errorbar([p["setting"]["dt_s"] for p in points],
                              [100 * p["bias"][statistic]["relative_bias"] for p in points],
                              yerr=[100 * p["bias"][statistic]["relative_ci"] for p in points],
                              color=color, linestyle=line, capsize=2,
                              marker="o" if integrator == "implicit" else "^",
                              label=f"{name}, {integrator}")
        axis.axhline(0.0, color="black", linewidth=0.6)
        axis.set_xscale("log")
        axis.set_xlabel("time step dt (s)")
        axis.set_ylabel(f"bias of {STATISTIC_LABELS[statistic]} (% of reference)")
        axis.set_title(STATISTIC_LABELS[statistic], fontsize=9)
    axes[0].legend(fontsize=6)
    _save(plt, figure, "Bias against dt (float32; explicit over the short runs)", path)


def plot_statistical_error(report, path):
    plt = _plt()
    figure, (by_seeds, by_duration) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    seeds = np.geomspace(4, 1024, 30)
    for number, (name, scene) in enumerate(report["scenes"].items()):
        rows = scene["duration_study"]
        at_duration = next(r for r in rows if r["duration_s"] == report["duration_s"])
        spread = at_duration["velocity_ratio"]
        by_seeds.plot(seeds, 100 * 1.96 * spread["seed_sd"] / abs(spread["mean"])
                      / np.sqrt(seeds), color=f"C{number}", label=name)
        by_duration.plot([r["duration_s"] for r in rows],
                         [100 * r["velocity_ratio"]["relative_ci"] for r in rows],
                         marker="o", color=f"C{number}", label=name)
    by_seeds.set_title(f"Against seeds ({report['duration_s']:g} s runs)", fontsize=9)
    by_seeds.set_xlabel("seeds (cells)")
    by_duration.set_title(f"Against simulated duration ({report['seeds']} seeds)", fontsize=9)
    by_duration.set_xlabel("simulated duration per cell (s)")
    for axis in (by_seeds, by_duration):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_ylabel("95% CI half-width of mean V/V_H (%)")
        axis.legend(fontsize=7)
    _save(plt, figure, "Statistical error of the mean velocity (implicit, dt 1e-5 s, float32)",
          path)


def write_figures(report, out):
    plot_pareto(report, out / "pareto.png")
    plot_bias_against_dt(report, out / "bias_vs_dt.png")
    plot_statistical_error(report, out / "statistical_error.png")


def _percent(bias):
    if bias is None or not math.isfinite(bias["relative_bias"]):
        return "–"
    return f"{100 * bias['relative_bias']:+.2f} ± {100 * bias['relative_ci']:.2f}"


def _points_table(name, scene):
    lines = [f"**{name}**: {scene['description']}. Reference: "
             + ", ".join(f"{STATISTIC_LABELS[s]} {v['mean']:.4g} ± {v['ci']:.2g}"
                         for s, v in scene["reference_summary"].items()) + ".", "",
             "| setting | run (s) | wall s per cell-s | cell-steps/s | roofline fraction | "
             + " | ".join(f"{STATISTIC_LABELS[s]} bias (%)" for s in STATISTICS) + " |",
             "|---|---|---|---|---|" + "---|" * len(STATISTICS)]
    for point in scene["points"]:
        cost = point["cost"]
        if point["bias"] is None:
            biases = [f"invalid: {point['invalid_cells']} of {point['seeds']} cells "
                      f"(gap guard {point['gap_guard_cells']})"] + ["–"] * (len(STATISTICS) - 1)
        else:
            biases = [_percent(point["bias"][s]) for s in STATISTICS]
        lines.append(f"| {point['label']} | {point['duration_s']:g} | "
                     f"{cost['wall_s_per_simulated_cell_s']:.3g} | "
                     f"{cost['cell_steps_per_s']:.3g} | {cost['fraction_of_roofline']:.3f} | "
                     + " | ".join(biases) + " |")
    return lines + [""]


def _cheapest_cell(scene, statistic, threshold):
    if not scene["reference_summary"][statistic]["mean"]:
        return "reference is 0"
    points = [p for p in scene["points"] if p["group"] == "long"]
    confirmed, unresolved = cheapest(points, statistic, threshold)
    parts = []
    if confirmed is not None:
        parts.append(f"{confirmed['label']} "
                     f"({confirmed['cost']['wall_s_per_simulated_cell_s']:.2g} s)")
    if unresolved is not None:
        ci = 100 * unresolved["bias"][statistic]["relative_ci"]
        parts.append(f"{'cheaper: ' if parts else ''}{unresolved['label']} "
                     f"({unresolved['cost']['wall_s_per_simulated_cell_s']:.2g} s), "
                     f"below the CI of ±{ci:.1f}%")
    return "; ".join(parts) or "none measured"


def _cheapest_table(report):
    lines = ["| scene | statistic | " + " | ".join(f"bias < {100 * t:g}%" for t in THRESHOLDS)
             + " |", "|---|---|" + "---|" * len(THRESHOLDS)]
    for name, scene in report["scenes"].items():
        for statistic in STATISTICS:
            lines.append(f"| {name} | {STATISTIC_LABELS[statistic]} | "
                         + " | ".join(_cheapest_cell(scene, statistic, t) for t in THRESHOLDS)
                         + " |")
    return lines + [""]


def _seeds_table(report):
    widths = [f"{t:g}" for t in THRESHOLDS]
    lines = ["| scene | duration (s) | V/V_H | per-seed s.d. | "
             + " | ".join(f"seeds for ±{100 * t:g}%" for t in THRESHOLDS)
             + " | wall s per cell-s |", "|---|---|---|---|" + "---|" * (len(THRESHOLDS) + 1)]
    for name, scene in report["scenes"].items():
        for row in scene["duration_study"]:
            spread = row["velocity_ratio"]
            lines.append(f"| {name} | {row['duration_s']:g} | {spread['mean']:.4g} | "
                         f"{spread['seed_sd']:.3g} | "
                         + " | ".join(str(spread["seeds_for_relative_ci"][w]) for w in widths)
                         + f" | {row['cost']['wall_s_per_simulated_cell_s']:.3g} |")
    boundary = report.get("boundary")
    if boundary and "seeds" in boundary:
        seeds = boundary["seeds"]
        lines += ["", f"Boundary position (ICAM-1 at V/V_H = 0.02, {boundary['icam_per_um2']:g} "
                  f"/µm² at selectin 10): local slope d log(V/V_H)/d log(ICAM-1) = "
                  f"{seeds['local_slope']:.2f}, per-seed s.d. of log10(V/V_H) "
                  f"{seeds['log10_velocity_ratio_seed_sd']:.3f}; seeds for a 95% CI of "
                  + ", ".join(f"±{100 * float(w):g}%: {n}"
                              for w, n in seeds["seeds_for_relative_ci"].items())
                  + f" ({report['duration_s']:g} s runs; ±"
                  f"{100 * seeds['ci_at_reference_seeds_relative']:.0f}% at the reference's "
                  f"{report['seeds']} seeds)."]
    return lines + [""]


def _summary_lines(report):
    lines = []
    for name, scene in report["scenes"].items():
        difference = scene.get("precision_difference")
        if difference:
            pairing = "paired" if "pairs" in next(iter(difference.values())) else "unpaired"
            lines.append(f"- {name}: float32 − float64 at the reference dt ({pairing}, % of "
                         "float64): " + ", ".join(
                             f"{STATISTIC_LABELS[s]} {100 * d['relative_difference']:+.2f} ± "
                             f"{100 * d['relative_ci']:.2f}" for s, d in difference.items()))
    for name, row in report["implicit_versus_explicit"].items():
        lines.append(f"- {name} ({report['explicit_duration_s']:g}-s runs): largest dt with "
                     f"|bias of V/V_H| + CI ≤ 2%: explicit {row['largest_explicit_dt_s']}, "
                     f"implicit {row['largest_implicit_dt_s']} s (ratio {row['ratio'] or 0:.0f});"
                     f" invalid (gap guard or non-finite) at dt {row['invalid_dt_s'] or 'none'}")
    defaults = report["defaults"]
    lines.append("- cheapest float32 exact setting with every statistic's bias under 2% on every "
                 f"scene, its whole 95% CI within ±2%: "
                 f"{_setting_text(defaults['chosen_confirmed'])}; by the point estimate alone: "
                 f"{_setting_text(defaults['chosen_point'])}")
    return lines + [""]


def _setting_text(setting):
    if setting is None:
        return "none measured"
    capacity = f"capacity {setting['capacity']}" if setting["capacity"] else "automatic capacity"
    return f"{setting['integrator']}, dt {setting['dt_s']:g} s, {capacity}"


def write_tables(report, out):
    machine = report["machine"]
    lines = [f"Measured {machine['date_utc']} UTC on {machine['cpu_count']} CPU cores "
             f"(load average {', '.join(f'{v:.1f}' for v in machine['load_average'])} at the "
             f"end), jax {machine['jax']}; {report['seeds']} seeds × "
             f"{report['duration_s']:g} s per setting, explicit comparison over "
             f"{report['explicit_duration_s']:g} s; full run {report['wall_s'] / 60:.0f} min.",
             "", "### Cheapest setting per bias level", ""]
    lines += _cheapest_table(report)
    lines += ["### Every setting", ""]
    for name, scene in report["scenes"].items():
        lines += _points_table(name, scene)
    lines += ["### Statistical error: seeds for a CI width", ""]
    lines += _seeds_table(report)
    lines += ["### Implicit against explicit, and the defaults", ""]
    lines += _summary_lines(report)
    (out / "tables.md").write_text("\n".join(lines))


FLOAT_KEYS = {"ci", "difference", "relative_difference", "unpaired_ci", "relative_bias",
              "relative_ci", "mean", "seed_sd"}


def restored(value, key=None):
    """A report read from JSON, with the None that stood for NaN back as NaN."""
    if isinstance(value, dict):
        return {k: restored(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [restored(v) for v in value]
    return math.nan if value is None and key in FLOAT_KEYS else value


if __name__ == "__main__":
    directory = Path(sys.argv[1] if len(sys.argv) > 1 else "jaxad-output/accuracy_cost")
    loaded = restored(json.loads((directory / "accuracy_cost.json").read_text()))
    loaded["defaults"] = choose_defaults(loaded["scenes"])
    loaded["implicit_versus_explicit"] = implicit_versus_explicit(loaded["scenes"])
    (directory / "accuracy_cost.json").write_text(json.dumps(finite(loaded), indent=1))
    write_figures(loaded, directory)
    write_tables(loaded, directory)
