"""What accuracy costs: bias against a converged reference and wall time, per setting and scene.

For four reference scenes (calibrated model; densities in /µm²: selectin-only rolling (10, 0);
two-receptor near the firm/rolling boundary (10, b), b found by a short probe where
V/V_H ≈ 0.02; firm adhesion (10, 4); selectin 100 at a wall shear rate of 1000 1/s, which
rolls) it runs, on the same seeds:

- the reference: implicit, the smallest dt (1e-6 s), `seeds` cells × `duration` s, in float64
  and in float32;
- implicit float32 over dt 2e-6 … 1e-4 s; float64 at 1e-5 s; smoothed kinetics at two
  temperatures (1e-5 s); a fixed capacity of 128 slots instead of the automatic size;
- explicit Euler at 1e-7 and 1e-6 s, over a short `explicit_duration` (it needs 1e7 steps per
  simulated second), against the reference over the same short duration, together with the
  implicit steps over that duration;
- implicit 1e-5 s (the default until 2026-12-15) over several durations, for the statistical
  error.

Error. Each setting's bias in mean V/V_H, paused fraction, mean bonds (all species) and mean
bond lifetime (pooled over species) is the mean over seeds of the per-seed paired difference
(setting − reference of the same precision): the same seed draws the same formation uniforms
at every dt (they are keyed by seed and event number, `jaxad.simulate`), so the pairs share
their noise and the difference has far less variance than either mean. Its 95% CI is
Student's t over the pairs; `unpaired_ci` gives what two independent means would have given.
A float32 run pairs with the float32 reference. Both precisions draw a seed's events from the
same float32 uniforms, so the precision's own effect (float32 − float64 at the reference dt,
`precision_difference`) is paired per seed too (runs before 2026-12-15 drew different uniforms
per precision and reported it unpaired, with Welch's CI). Relative figures
are over the reference mean. A setting in which any cell set the gap guard
(`jaxad.step.FLAG_GAP_GUARD`, beyond the integrator's stability) or went non-finite is
reported as invalid, not as a point.

Cost. Wall seconds per simulated cell-second and cell-steps per second of a second call
(a one-chunk call compiles first; overflow reruns are counted), each next to the roofline probe
(`step_roofline.roofline`: the same batch, capacity × species slots) run right after it in
this process, and their ratio.

Writes `accuracy_cost.json` (the printed object), `pareto.png`, `bias_vs_dt.png`,
`statistical_error.png` and `tables.md` (the docs tables) to `--out`.

    python benchmarks/accuracy_cost.py [--quick] [--out DIR] [--seeds 32] [--duration 1.0]
"""

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402
from accuracy_report import (  # noqa: E402
    STATISTICS,
    THRESHOLDS,
    choose_defaults,
    finite,
    implicit_versus_explicit,
    reference_summary,
    restored,
    write_figures,
    write_tables,
)
from step_roofline import roofline  # noqa: E402

from jaxad.analysis import (  # noqa: E402
    bias_verdict,
    paired_bias,
    seeds_for_relative_ci,
    t_half_width,
)
from jaxad.scene import parse_scene  # noqa: E402
from jaxad.simulate import simulate, sized_static  # noqa: E402
from jaxad.step import FLAG_GAP_GUARD, FLAG_NONFINITE  # noqa: E402

CHUNK_STEPS = 500
"""Steps per compiled chunk for every run here: it divides every run's steps, so that runs of
one static config over different durations share one compiled program."""

BOUNDARY_LEVEL = 0.02
"""V/V_H of the firm/rolling boundary (jaxad.analysis: below 0.02 V_H a cell is firmly
adherent)."""

REFERENCE = dict(integrator="implicit", dt_s=1e-6)
"""The reference setting, run in float32 and float64: a run pairs with the one of its own
precision, and the two references pair with each other (`precision_difference`)."""
IMPLICIT_DTS = (1e-5, 2e-5, 5e-5, 1e-4)
"""float32 implicit time steps (s) besides the reference's."""
EXPLICIT_DTS = (1e-7, 1e-6)
SMOOTHING_TEMPERATURES = (0.1, 0.03)
FIXED_CAPACITY = 128
SECONDARY_SCENES = ("rolling", "firm")
"""Scenes on which precision (float64 at 1e-5 s), smoothed kinetics and a fixed capacity are
varied too: each setting costs a compilation (tens of seconds here), and on the others the
time step and integrator matter most."""
FLOAT64_SEED_SHARE = 0.5
"""float64 runs use this share of the seeds (their first ones): their figures are the precision
term and the float64 reference, which costs as much as every float32 setting together."""


@dataclasses.dataclass(frozen=True)
class Setting:
    """One numerical setting: integrator, dt (s), precision, kinetics, capacity (None: auto)."""

    integrator: str = "implicit"
    dt_s: float = 1e-5
    precision: str = "float32"
    kinetics: str = "exact"
    smoothing_temperature: float = 0.1
    capacity: int | None = None

    @property
    def label(self):
        parts = [self.integrator, f"dt {self.dt_s:g}", self.precision]
        if self.kinetics == "smoothed":
            parts.append(f"smoothed T {self.smoothing_temperature:g}")
        if self.capacity:
            parts.append(f"capacity {self.capacity}")
        return ", ".join(parts)

    @property
    def family(self):
        if self.kinetics == "smoothed":
            return "smoothed"
        if self.capacity:
            return "fixed capacity"
        return f"{self.integrator} {self.precision}"


@dataclasses.dataclass(frozen=True)
class ReferenceScene:
    """A reference scene: densities (/µm²), wall shear rate (1/s) and a description."""

    name: str
    selectin: float
    integrin: float
    shear_rate_per_s: float
    description: str

    def toml(self, setting, duration_s):
        species = f"[species.selectin]\nwall_density_per_um2 = {self.selectin}\n"
        if self.integrin:
            species += f"[species.integrin]\nwall_density_per_um2 = {self.integrin}\n"
        return (f"[scene]\nduration_s = {duration_s}\ndt_s = {setting.dt_s}\n"
                f"integrator = \"{setting.integrator}\"\nprecision = \"{setting.precision}\"\n"
                f"kinetics = \"{setting.kinetics}\"\n"
                f"smoothing_temperature = {setting.smoothing_temperature}\n"
                f"chunk_steps = {CHUNK_STEPS}\n"
                f"[flow]\nshear_rate_per_s = {self.shear_rate_per_s}\n{species}")


def reference_scenes(boundary_icam):
    return [
        ReferenceScene("rolling", 10.0, 0.0, 100.0, "selectin-only rolling (10, 0), G 100 1/s"),
        ReferenceScene("boundary", 10.0, boundary_icam, 100.0,
                       f"two-receptor near the firm/rolling boundary (10, {boundary_icam:g}), "
                       "G 100 1/s"),
        ReferenceScene("firm", 10.0, 4.0, 100.0, "firm adhesion (10, 4), G 100 1/s"),
        ReferenceScene("high_shear", 100.0, 0.0, 1000.0,
                       "selectin 100 /µm², G 1000 1/s (rolls)"),
    ]


class Runner:
    """Runs settings of a scene on fixed seeds, timing each next to the roofline probe."""

    def __init__(self, seeds, log):
        self.cells = seeds
        self.probes = {}
        self.log = log

    def _probe(self, cells, slots):
        if (cells, slots) not in self.probes:
            self.probes[cells, slots] = roofline(cells, slots, 2000)
        return max(self.probes[cells, slots]() for _ in range(2))

    def run(self, reference_scene, setting, duration_s):
        """Per-seed statistics, validity and cost of one setting over `duration_s`
        (float64 runs on half the seeds: `FLOAT64_SEED_SHARE`)."""
        scene = parse_scene(reference_scene.toml(setting, duration_s))
        share = FLOAT64_SEED_SHARE if setting.precision == "float64" else 1.0
        seeds = np.arange(max(2, round(share * self.cells)))
        fixed = setting.capacity is not None
        if fixed:
            static = sized_static(scene, scene.parameters())
            scene = scene.with_static(capacity=setting.capacity,
                                      chunk_steps=static.chunk_steps,
                                      max_formations_per_step=static.max_formations_per_step,
                                      events_per_chunk=static.events_per_chunk)
        warm = scene.replace(duration_s=min(duration_s, CHUNK_STEPS * setting.dt_s))
        compile_started = time.perf_counter()
        simulate(warm, seeds=seeds, fixed_sizes=fixed)
        compile_s = time.perf_counter() - compile_started
        result = simulate(scene, seeds=seeds, fixed_sizes=fixed)
        species = len(scene.static.species_names)
        slots = int(result.capacity.max()) * species
        probe = self._probe(len(seeds), slots)
        cell_steps = len(seeds) * scene.total_steps / result.wall_time_s
        record = dict(
            setting=dataclasses.asdict(setting), label=setting.label, family=setting.family,
            duration_s=duration_s, seeds=len(seeds), statistics=per_seed(result),
            invalid_cells=int(np.sum(~result.valid)),
            gap_guard_cells=int(np.sum(result.flags & FLAG_GAP_GUARD != 0)),
            nonfinite_cells=int(np.sum(result.flags & FLAG_NONFINITE != 0)),
            reruns=int(result.capacity_growths.max()), capacity=int(result.capacity.max()),
            cost=dict(wall_s=result.wall_time_s, first_chunk_call_s=compile_s,
                      wall_s_per_simulated_cell_s=result.wall_time_s
                      / (len(seeds) * duration_s),
                      cell_steps_per_s=cell_steps, roofline_slots=slots,
                      roofline_cell_steps_per_s=probe, fraction_of_roofline=cell_steps / probe),
        )
        self.log(f"{reference_scene.name}: {setting.label}, {duration_s:g} s: "
                 f"V/V_H {np.nanmean(record['statistics']['velocity_ratio']):.4f}, "
                 f"invalid {record['invalid_cells']}, "
                 f"{record['cost']['wall_s_per_simulated_cell_s']:.3g} wall s/cell-s, "
                 f"roofline {record['cost']['fraction_of_roofline']:.3f}, "
                 f"first call {compile_s:.1f} s")
        return record


def per_seed(result):
    """The four statistics per seed (NaN where a cell is invalid or no bond broke)."""
    names = list(result.mean_bonds)
    breakages = sum(result.breakages[name] for name in names)
    lifetime_sum = sum(np.where(result.breakages[name] > 0,
                                result.mean_lifetime_s[name] * result.breakages[name], 0.0)
                       for name in names)
    with np.errstate(invalid="ignore", divide="ignore"):
        lifetime = np.where(result.valid & (breakages > 0), lifetime_sum / breakages, np.nan)
    values = dict(velocity_ratio=result.velocity_ratio, paused_fraction=result.paused_fraction,
                  mean_bonds=sum(result.mean_bonds[name] for name in names),
                  mean_lifetime_s=lifetime)
    return {key: [float(v) for v in np.asarray(value, np.float64)]
            for key, value in values.items()}


def summarise(references, record):
    """A run's bias for each statistic against the reference of its precision in
    `references` (precision → record), or None where a cell was invalid."""
    if record["invalid_cells"]:
        return None
    reference = references[record["setting"]["precision"]]
    return {name: paired_bias(record["statistics"][name], reference["statistics"][name])
            for name in STATISTICS}


def bias_by_dt(records, statistics=STATISTICS, threshold=0.02):
    """The biases of runs at several dt against the first, the paired reference: `records` is
    {dt (s): `Runner.run` record}, in order. Per later dt (keyed "%g"): bias and 95% CI in % of
    the reference mean, whether each statistic qualifies under `threshold` (`bias_verdict`),
    and the wall seconds per simulated cell-second. A run with an invalid cell has no biases."""
    reference, *others = records
    report = {}
    for dt in others:
        record = records[dt]
        biases = ({} if record["invalid_cells"] else
                  {name: paired_bias(record["statistics"][name],
                                     records[reference]["statistics"][name])
                   for name in statistics})
        report[f"{dt:g}"] = {
            "bias_percent": {name: 100 * b["relative_bias"] for name, b in biases.items()},
            "ci_percent": {name: 100 * b["relative_ci"] for name, b in biases.items()},
            "qualifies": {name: bias_verdict(biases.get(name), threshold) for name in statistics},
            "wall_s_per_simulated_cell_s": record["cost"]["wall_s_per_simulated_cell_s"],
        }
    return report


def print_json(value, out=None):
    """Print `value` as indented JSON, and write it to the file `out` too when given."""
    text = json.dumps(value, indent=1)
    print(text)
    if out:
        Path(out).write_text(text + "\n")


def find_boundary(runner, duration_s, icam_values, log):
    """ICAM-1 density (/µm²) where the seed-mean V/V_H crosses `BOUNDARY_LEVEL`, by log-log
    interpolation over a short probe line at (10, icam_values), implicit 1e-5 s float32; also
    the local slope d log(V/V_H) / d log(ICAM-1) and the probe's per-point figures."""
    points = []
    for icam in icam_values:
        probe_scene = ReferenceScene("boundary_probe", 10.0, icam, 100.0, "probe")
        record = runner.run(probe_scene, Setting(), duration_s)
        ratio = np.asarray(record["statistics"]["velocity_ratio"])
        points.append(dict(icam_per_um2=icam, mean_velocity_ratio=float(np.nanmean(ratio)),
                           log10_seed_sd=float(np.nanstd(np.log10(ratio), ddof=1))))
    logs = np.log10([p["mean_velocity_ratio"] for p in points])
    positions = np.log10(icam_values)
    slopes = np.diff(logs) / np.diff(positions)
    below = np.nonzero(logs < math.log10(BOUNDARY_LEVEL))[0]
    index = int(np.clip((below[0] if len(below) else len(logs) - 1) - 1, 0, len(slopes) - 1))
    crossing = positions[index] + (math.log10(BOUNDARY_LEVEL) - logs[index]) / slopes[index]
    value = float(f"{10 ** crossing:.2g}")
    log(f"boundary probe: V/V_H = {BOUNDARY_LEVEL} at ICAM-1 ≈ {value} /µm²")
    return dict(points=points, icam_per_um2=value, local_slope=float(slopes[index]),
                duration_s=duration_s, seeds=runner.cells)


def boundary_seeds(boundary, reference, relative_widths=(0.05, 0.1, 0.2)):
    """Seeds for a 95% CI of the boundary's ICAM-1 position of ±w (relative), propagating the
    per-seed spread of log10(V/V_H) at the boundary through the local slope:
    σ_position = σ_log(V/V_H) / (|slope| √N) in log10(ICAM-1)."""
    ratio = np.asarray(reference["statistics"]["velocity_ratio"], np.float64)
    log_sd = float(np.nanstd(np.log10(ratio[ratio > 0]), ddof=1))
    slope = abs(boundary["local_slope"])
    return dict(log10_velocity_ratio_seed_sd=log_sd, local_slope=boundary["local_slope"],
                seeds_for_relative_ci={
                    f"{w:g}": max(2, math.ceil((1.96 * log_sd / (slope * math.log10(1 + w)))
                                               ** 2)) for w in relative_widths},
                ci_at_reference_seeds_relative=float(
                    10 ** (1.96 * log_sd / (slope * math.sqrt(len(ratio)))) - 1))


def duration_study(runner, reference_scene, durations, log):
    """Per-seed spread of each statistic at implicit 1e-5 s float32 over several durations:
    the statistical error's dependence on simulated time, and seeds for a CI width."""
    rows = []
    for duration in durations:
        record = runner.run(reference_scene, Setting(), duration)
        row = dict(duration_s=duration, cost=record["cost"])
        for name in STATISTICS:
            values = np.asarray(record["statistics"][name], np.float64)
            mean, sd = float(np.nanmean(values)), float(np.nanstd(values, ddof=1))
            row[name] = dict(mean=mean, seed_sd=sd, relative_ci=t_half_width(values) / abs(mean)
                             if mean else math.nan,
                             seeds_for_relative_ci={f"{w:g}": seeds_for_relative_ci(sd, mean, w)
                                                    for w in THRESHOLDS})
        rows.append(row)
    return rows


def scene_settings(quick, name):
    """(long-run settings, short-run explicit settings) of the sweep over settings for scene
    `name`; precision, kinetics and capacity vary on `SECONDARY_SCENES` only."""
    if quick:
        return [Setting(dt_s=dt) for dt in (1e-5, 1e-4)], []
    long = [Setting(dt_s=dt) for dt in IMPLICIT_DTS]
    if name in SECONDARY_SCENES:
        long.append(Setting(dt_s=1e-5, precision="float64"))
        long += [Setting(kinetics="smoothed", smoothing_temperature=t)
                 for t in SMOOTHING_TEMPERATURES]
        long.append(Setting(capacity=FIXED_CAPACITY))
    short = [Setting(integrator="explicit", dt_s=dt) for dt in EXPLICIT_DTS]
    short += [Setting(dt_s=dt) for dt in IMPLICIT_DTS]
    return long, short


def run_scene(runner, scene, arguments, log):
    """The references, every setting and the duration study of one scene."""
    long_settings, short_settings = scene_settings(arguments.quick, scene.name)
    references = {precision: runner.run(scene, Setting(**REFERENCE, precision=precision),
                                        arguments.duration)
                  for precision in reference_precisions(arguments.quick)}
    points = [dict(record, bias=summarise(references, record), group="long")
              for record in (runner.run(scene, s, arguments.duration) for s in long_settings)]
    short_reference = None
    if short_settings:
        short_reference = runner.run(scene, Setting(**REFERENCE), arguments.explicit_duration)
        points += [dict(record, bias=summarise({"float32": short_reference}, record),
                        group="short")
                   for record in (runner.run(scene, s, arguments.explicit_duration)
                                  for s in short_settings)]
    durations = [arguments.duration * f for f in ((0.5, 1) if arguments.quick
                                                  else (0.25, 0.5, 1))]
    reference = references[max(references)]  # float64 where run
    return dict(description=scene.description, selectin_per_um2=scene.selectin,
                integrin_per_um2=scene.integrin, shear_rate_per_s=scene.shear_rate_per_s,
                reference=reference, reference_summary=reference_summary(reference),
                float32_reference=references["float32"],
                precision_difference=precision_difference(references),
                short_reference=short_reference, points=points,
                duration_study=duration_study(runner, scene, durations, log))


def reference_precisions(quick):
    return ("float32",) if quick else ("float32", "float64")


def precision_difference(references):
    """float32 − float64 at the reference dt per statistic, paired per seed (both precisions
    draw a seed's events from the same float32 uniforms, `jaxad.simulate.EVENT_UNIFORM_DTYPE`,
    over the seeds float64 ran): `paired_bias`'s figures with float64 as the reference; None
    when only float32 ran."""
    if "float64" not in references:
        return None
    difference = {}
    for name in STATISTICS:
        double = references["float64"]["statistics"][name]
        single = references["float32"]["statistics"][name][:len(double)]
        bias = paired_bias(single, double)
        difference[name] = dict(bias, difference=bias["bias"],
                                relative_difference=bias["relative_bias"])
    return difference


def machine():
    return dict(cpu_count=os.cpu_count(), load_average=os.getloadavg(),
                platform=platform.platform(), jax=jax.__version__,
                devices=[str(d) for d in jax.devices()],
                date_utc=time.strftime("%Y-%m-%d %H:%M", time.gmtime()))


def parse_arguments(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="the rolling scene only, 8 seeds × 0.05 s, dt 1e-5 and 1e-4 s")
    parser.add_argument("--out", default="jaxad-output/accuracy_cost")
    parser.add_argument("--seeds", type=int, default=None, help="cells per setting (32)")
    parser.add_argument("--duration", type=float, default=None, help="simulated s (1.0)")
    parser.add_argument("--explicit-duration", type=float, default=0.05,
                        help="simulated s of the explicit comparison")
    parser.add_argument("--scenes", nargs="*", default=None,
                        help="names of the scenes to run (rolling boundary firm high_shear)")
    parser.add_argument("--reuse", default=None,
                        help="a partial.json or accuracy_cost.json of an earlier run (same "
                             "options): its scenes are taken from it instead of rerun")
    arguments = parser.parse_args(argv)
    if arguments.seeds is None:
        arguments.seeds = 8 if arguments.quick else 32
    if arguments.duration is None:
        arguments.duration = 0.05 if arguments.quick else 1.0
    if arguments.quick and arguments.scenes is None:
        arguments.scenes = ["rolling"]
    return arguments


def reused_scenes(path):
    """Scenes of an earlier run's JSON (`--reuse`), with the NaN that JSON holds as null back."""
    if path is None:
        return {}
    loaded = restored(json.loads(Path(path).read_text()))
    return loaded.get("scenes", loaded)


def use_compilation_cache():
    """Keep compiled programs on disk (`JAX_COMPILATION_CACHE_DIR`, else a temporary folder),
    so that a rerun skips compilation; costs here never include it."""
    default = os.path.join(tempfile.gettempdir(), "jaxad-benchmark-compilation-cache")
    jax.config.update("jax_compilation_cache_dir",
                      os.environ.get("JAX_COMPILATION_CACHE_DIR", default))


def main(argv=None):
    arguments = parse_arguments(argv)
    started = time.perf_counter()
    use_compilation_cache()

    def log(message):
        print(f"[{time.perf_counter() - started:6.0f} s] {message}", file=sys.stderr, flush=True)

    runner = Runner(arguments.seeds, log)
    wanted = arguments.scenes or [s.name for s in reference_scenes(1.0)]
    boundary = None
    if "boundary" in wanted:
        boundary = find_boundary(runner, 0.5 * arguments.duration, (0.5, 1.0, 2.0), log)
    icam = boundary["icam_per_um2"] if boundary else 1.0
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    scenes = reused_scenes(arguments.reuse)
    for scene in reference_scenes(icam):
        if scene.name in wanted and scene.name not in scenes:
            scenes[scene.name] = run_scene(runner, scene, arguments, log)
            (out / "partial.json").write_text(json.dumps(finite(dict(scenes=scenes))))
    scenes = {name: scenes[name] for name in wanted if name in scenes}
    if boundary:
        boundary["seeds"] = boundary_seeds(boundary, scenes["boundary"]["reference"])
    report = dict(
        machine=machine(), quick=arguments.quick, seeds=arguments.seeds,
        duration_s=arguments.duration, explicit_duration_s=arguments.explicit_duration,
        chunk_steps=CHUNK_STEPS, reference_setting=REFERENCE, boundary=boundary,
        scenes=scenes, implicit_versus_explicit=implicit_versus_explicit(scenes),
        defaults=choose_defaults(scenes), wall_s=time.perf_counter() - started,
    )
    (out / "accuracy_cost.json").write_text(json.dumps(finite(report), indent=1))
    write_figures(report, out)
    write_tables(report, out)
    print(json.dumps(finite(_printed(report)), indent=1))
    return report


def _printed(report):
    """The report without per-seed lists (those are in accuracy_cost.json)."""
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k != "statistics"}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value
    return strip(report)


if __name__ == "__main__":
    main()
