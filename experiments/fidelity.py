"""The fidelity scorecard: every statement of the source about its two-receptor state diagram at
G = 100 1/s, as a check with a value, its uncertainty and pass or fail.

The statements (densities as (selectin, ICAM-1) per µm², integrin k_f0 1000 1/s unless said;
docs/design/model.md, "Fidelity scorecard", gives each with the reading chosen here):

- Fig. 2's sample points: (1, 0) no adhesion at V/V_H 0.60, (10, 0) rolling at 0.04 (within
  2×), (10, 4) firm adhesion at 0.003.
- S1 selectin 30 alone rolls. S2 above selectin 60 adhesion is firm (80 and 100 alone are).
- S3 ICAM-1 3 alone rolls. S4 (30, 3) is firm whenever k_f0,int > 100 1/s (200 and 1000).
- S5 above ICAM-1 4 adhesion is firm (5 and 6 alone are).
- S6 the ICAM-1 density of the firm boundary hardly moves with k_f0,int over 10–1000 1/s
  (at selectin 30: largest / smallest ≤ 2, and no lower at 10 than at 1000), and at k_f0,int
  10 1/s integrin alone does not arrest the cell ((0, 10) is not firm).
- S7 selectin needs about ten times the density of ICAM-1 for firm adhesion (the ratio of the
  two single-species firm boundaries within half a decade of 10).
- S8 pauses, as the share of 33-ms windows whose mean velocity is below 1 µm/s (the scene's
  `[analysis]` defaults), read off the source's figure to ±0.05:
  a. at selectin 10 the paused share rises with ICAM-1 up to 3, where it is 0.97, and stays
     there above 3;
  b. at ICAM-1 1 it is 0.60 at selectin 1, 0.80 at 10 and 0.85 at 60;
  c. at ICAM-1 3 it is above 0.95 at selectin 1, 10, 30 and 60;
  d. more ICAM-1 makes arrests (pauses) last longer: the mean pause grows from ICAM-1 1 to 3
     to 5 at selectin 10;
  e. at high ICAM-1 the motion is saltatory, arrests separated by flow near V_H: at (10, 5)
     the mean velocity of the windows that are not paused is above 0.5 V_H;
  f. more selectin does not lengthen arrests but slows the cell between them: at ICAM-1 1 the
     mean pause at selectin 60 is at most 1.5× that at 1, and the moving windows are slower.
- No cliff: V/V_H of selectin alone falls by at most 3× from 10 to 30 and from 30 to 60.
- Valid: no cell set an error flag or kept an overflow.

Each point runs `--seeds` seeds × `--duration` s (default 8 × 10 s). Values are seed means;
uncertainties are standard errors, and boundaries have 68% bootstrap bands over seeds (the
seeds are shared by all points, so they are resampled jointly). A check passes when its
criterion holds for the seed mean; the JSON keeps every value for a stricter reading.

    python experiments/fidelity.py [--quick] [--seeds 8] [--duration 10] [--out DIR]
                                   [--over TOML]

`--over` is a TOML fragment of model keys laid over the default scene (for example
`[slip_on_rate]\\ndiffusivity_um2_per_s = 0.005`), to score another model. Writes
`fidelity.json` and `fidelity.md` (the table docs/design/model.md carries) into `--out` (default
`jaxad-output/fidelity`). `--quick` (2 seeds × 0.3 s) checks the pipeline in CI; its values
are not converged.
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tomllib

from jaxad.analysis import FIRM_ADHESION_RATIO, NO_ADHESION_RATIO, classify
from jaxad.scene import parse_scene
from jaxad.simulate import simulate
from jaxad.sweep import bond_need

READING_TOLERANCE = 0.05
"""Paused shares read off the source's figure are matched to ±0.05 (its curves' line width and
the spread of its few runs)."""
CLIFF_RATIO = 3.0
BOUNDARY_SPREAD = 2.0
"""S6's "relatively insensitive": the firm boundary's largest over smallest ICAM-1 density over
k_f0,int 10, 100, 1000 1/s at most 2."""
SELECTIN_TO_ICAM = (10**0.5, 10**1.5)
"""S7's "about an order of magnitude": the ratio within half a decade of 10."""
BOOTSTRAP_SAMPLES = 400
BUCKETS = 3


@dataclasses.dataclass(frozen=True)
class Point:
    """One scorecard point: wall densities (1/µm²) and the integrin on rate (1/s)."""

    selectin: float
    icam: float
    kf0: float = 1000.0

    @property
    def label(self):
        rate = "" if self.kf0 == 1000.0 else f", kf0 {self.kf0:g}"
        return f"({self.selectin:g}, {self.icam:g}{rate})"


SELECTIN_ALONE = (1.0, 10.0, 30.0, 45.0, 60.0, 80.0, 100.0)
ICAM_ALONE = (2.0, 3.0, 4.0, 5.0, 6.0)
SELECTIN_TEN = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
ON_RATE_COLUMN = {1000.0: (1.0, 2.0, 3.0, 4.0, 6.0, 10.0),
                  100.0: (1.0, 2.0, 3.0, 4.0, 6.0, 10.0, 20.0),
                  10.0: (1.0, 2.0, 3.0, 4.0, 6.0, 10.0, 20.0)}
"""S6: ICAM-1 densities (1/µm²) at selectin 30 per integrin on rate (1/s)."""


def points():
    """Every point the checks read, each once."""
    chosen = [Point(s, 0.0) for s in SELECTIN_ALONE]
    chosen += [Point(0.0, i) for i in ICAM_ALONE]
    chosen += [Point(10.0, i) for i in SELECTIN_TEN]
    chosen += [Point(s, i) for i in (1.0, 3.0) for s in (1.0, 30.0, 60.0)]
    chosen += [Point(30.0, 3.0, 200.0), Point(0.0, 10.0, 10.0)]
    chosen += [Point(30.0, i, k) for k, column in ON_RATE_COLUMN.items() for i in column]
    unique = []
    for point in chosen:
        if point not in unique:
            unique.append(point)
    return unique


def scene_text(point, duration, over=""):
    """The scene of one point: the default model with `over` (TOML) laid over it."""
    document = {"scene": {"duration_s": duration},
                "species": {"selectin": {"wall_density_per_um2": point.selectin},
                            "integrin": {"wall_density_per_um2": point.icam,
                                         "kf0_per_s": point.kf0}}}
    _merge(document, tomllib.loads(over))
    return document


def _merge(base, extra):
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value


def run_points(chosen, seeds, duration, over="", progress=True):
    """Per-seed statistics of every point: {point: dict of (seeds,) arrays}, batched into
    `BUCKETS` compiled runs of similar bond need (vmapped over points × seeds)."""
    scenes = [parse_scene(scene_text(p, duration, over)) for p in chosen]
    stacked = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves),
                                     *[s.parameters() for s in scenes])
    need = bond_need(scenes[0].static, stacked)
    order = np.argsort(need, kind="stable")
    statistics = {}
    for number, members in enumerate(np.array_split(order, min(BUCKETS, len(chosen)))):
        if not len(members):
            continue
        started = time.perf_counter()
        parameters = jax.tree_util.tree_map(
            lambda leaf, rows=members: jnp.repeat(leaf[rows], seeds, 0), stacked)
        result = simulate(scenes[members[0]], parameters=parameters,
                          seeds=np.tile(np.arange(seeds), len(members)))
        for position, index in enumerate(members):
            cells = slice(position * seeds, (position + 1) * seeds)
            statistics[chosen[index]] = _cell_statistics(result, cells)
        if progress:
            print(f"bucket {number + 1}: {len(members)} points in "
                  f"{time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
    return statistics


def _cell_statistics(result, cells):
    paused = result.paused_fraction[cells]
    ratio = result.velocity_ratio[cells]
    with np.errstate(invalid="ignore", divide="ignore"):
        moving = ratio / (1.0 - paused)
    return {"velocity_ratio": ratio, "paused_fraction": paused,
            "mean_pause_s": result.mean_pause_s[cells], "moving_velocity_ratio": moving,
            "valid": result.valid[cells] & (result.flags[cells] == 0)}


# --- reading the statistics -------------------------------------------------------------------


def _mean(values):
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def _error(values):
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    return float(finite.std(ddof=1) / np.sqrt(finite.size)) if finite.size > 1 else float("nan")


def value(stats, point, name="velocity_ratio"):
    """(seed mean, standard error) of statistic `name` at `point`."""
    return _mean(stats[point][name]), _error(stats[point][name])


def firm_boundary(stats, column, seeds=None):
    """The density at which V/V_H of the points `column` ((density, point) pairs in increasing
    density) first falls to `FIRM_ADHESION_RATIO`, log-interpolated; inf if it never does,
    the first density if it starts firm. `seeds` (indices) resamples the seeds."""
    densities = np.array([d for d, _ in column], float)
    ratios = np.array([_mean(stats[p]["velocity_ratio"] if seeds is None
                             else stats[p]["velocity_ratio"][seeds]) for _, p in column])
    below = np.flatnonzero(ratios <= FIRM_ADHESION_RATIO)
    if not below.size:
        return float("inf")
    k = below[0]
    if k == 0:
        return float(densities[0])
    x0, x1 = np.log(densities[k - 1]), np.log(densities[k])
    y0, y1 = np.log(ratios[k - 1]), np.log(ratios[k])
    return float(np.exp(x0 + (np.log(FIRM_ADHESION_RATIO) - y0) * (x1 - x0) / (y1 - y0)))


def _band(function, seeds):
    """68% bootstrap interval of `function(seed indices)` over resampled seeds."""
    rng = np.random.default_rng(0)
    samples = np.array([function(rng.integers(0, seeds, seeds))
                        for _ in range(BOOTSTRAP_SAMPLES)])
    # nearest rank, not interpolation: a resample with no crossing is inf (`firm_boundary`)
    return [float(np.percentile(samples, q, method="nearest")) for q in (16, 84)]


def _entry(label, number, error=None, band=None):
    entry = {"what": label, "value": number}
    if error is not None:
        entry["standard_error"] = error
    if band is not None:
        entry["band_68"] = band
    return entry


def _state_check(stats, point, state, extra=None):
    ratio, error = value(stats, point)
    passed = classify(ratio) == state and (extra is None or extra(ratio))
    return passed, [_entry(f"V/V_H at {point.label}", ratio, error)]


def _all(results):
    return all(passed for passed, _ in results), [e for _, entries in results for e in entries]


def _paused_near(stats, point, target):
    paused, error = value(stats, point, "paused_fraction")
    return abs(paused - target) <= READING_TOLERANCE, [
        _entry(f"paused at {point.label} (source {target:g})", paused, error)]


def _paused_above(stats, point, threshold):
    paused, error = value(stats, point, "paused_fraction")
    return paused > threshold, [_entry(f"paused at {point.label} (> {threshold:g})", paused,
                                       error)]


def _columns():
    alone_selectin = [(s, Point(s, 0.0)) for s in SELECTIN_ALONE]
    alone_icam = [(i, Point(0.0, i)) for i in ICAM_ALONE]
    on_rate = {k: [(i, Point(30.0, i, k)) for i in column] for k, column in
               ON_RATE_COLUMN.items()}
    return alone_selectin, alone_icam, on_rate


def check_results(stats, seeds):
    """Every check: id → {statement, passed, values}."""
    P = Point
    alone_selectin, alone_icam, on_rate = _columns()
    checks = {}

    def add(key, statement, outcome):
        passed, entries = outcome
        checks[key] = {"statement": statement, "passed": bool(passed), "values": entries}

    add("fig2_no_adhesion", "(1, 0) no adhesion (source V/V_H 0.60)",
        _state_check(stats, P(1, 0), "no_adhesion"))
    add("fig2_rolling", "(10, 0) rolling within 2× of the source's 0.04",
        _state_check(stats, P(10, 0), "rolling", lambda r: 0.02 <= r <= 0.08))
    add("fig2_firm", "(10, 4) firm adhesion (source 0.003)",
        _state_check(stats, P(10, 4), "firm_adhesion"))
    add("s1", "selectin 30 alone rolls", _state_check(stats, P(30, 0), "rolling"))
    add("s2", "above selectin 60 adhesion is firm: 80 and 100 alone",
        _all([_state_check(stats, P(s, 0), "firm_adhesion") for s in (80, 100)]))
    add("s3", "ICAM-1 3 alone rolls", _state_check(stats, P(0, 3), "rolling"))
    add("s4", "(30, 3) firm whenever k_f0,int > 100 1/s: at 200 and 1000",
        _all([_state_check(stats, P(30, 3, k), "firm_adhesion") for k in (200.0, 1000.0)]))
    add("s5", "above ICAM-1 4 adhesion is firm: 5 and 6 alone",
        _all([_state_check(stats, P(0, i), "firm_adhesion") for i in (5, 6)]))
    add("s6", "the firm boundary's ICAM-1 hardly moves with k_f0,int 10–1000 (selectin 30), "
        "and at k_f0,int 10 integrin alone does not arrest", _s6(stats, on_rate, seeds))
    add("s7", "selectin needs about 10× the density of ICAM-1 for firm adhesion",
        _s7(stats, alone_selectin, alone_icam, seeds))
    add("s8a", "selectin 10: paused rises with ICAM-1 to 0.97 at 3 and stays there", _s8a(stats))
    add("s8b", "ICAM-1 1: paused 0.60, 0.80, 0.85 at selectin 1, 10, 60",
        _all([_paused_near(stats, P(s, 1), t) for s, t in ((1, 0.6), (10, 0.8), (60, 0.85))]))
    add("s8c", "ICAM-1 3: paused above 0.95 at selectin 1, 10, 30, 60",
        _all([_paused_above(stats, P(s, 3), 0.95) for s in (1, 10, 30, 60)]))
    add("s8d", "more ICAM-1, longer pauses (selectin 10, ICAM-1 1, 3, 5)", _s8d(stats))
    add("s8e", "saltatory at high ICAM-1: moving windows at (10, 5) above 0.5 V_H",
        _s8e(stats))
    add("s8f", "more selectin: pauses no longer (≤ 1.5×), the cell slower between them "
        "(ICAM-1 1, selectin 1 against 60)", _s8f(stats))
    add("no_cliff", f"selectin alone falls at most {CLIFF_RATIO:g}× from 10 to 30 and 30 to 60",
        _no_cliff(stats))
    valid = np.concatenate([np.asarray(s["valid"]) for s in stats.values()])
    add("valid", "no cell set an error flag or kept an overflow",
        (bool(valid.all()), [_entry("cells flagged or overflowed", int((~valid).sum()))]))
    return checks


def _s6(stats, on_rate, seeds):
    found = {k: firm_boundary(stats, column) for k, column in on_rate.items()}
    bands = {k: _band(lambda s, c=column: firm_boundary(stats, c, s), seeds)
             for k, column in on_rate.items()}
    finite = [b for b in found.values() if np.isfinite(b)]
    spread = max(finite) / min(finite) if len(finite) == len(found) else float("inf")
    alone, error = value(stats, Point(0.0, 10.0, 10.0))
    passed = (spread <= BOUNDARY_SPREAD and found[10.0] >= found[1000.0]
              and classify(alone) != "firm_adhesion")
    entries = [_entry(f"firm boundary, ICAM-1 /µm², k_f0,int {k:g}", found[k], band=bands[k])
               for k in sorted(found)]
    entries += [_entry("largest / smallest boundary", spread),
                _entry("V/V_H at (0, 10, kf0 10)", alone, error)]
    return passed, entries


def _s7(stats, alone_selectin, alone_icam, seeds):
    def ratio(s=None):
        return firm_boundary(stats, alone_selectin, s) / firm_boundary(stats, alone_icam, s)

    found = ratio()
    low, high = SELECTIN_TO_ICAM
    return low <= found <= high, [
        _entry("selectin-alone firm boundary, /µm²", firm_boundary(stats, alone_selectin),
               band=_band(lambda s: firm_boundary(stats, alone_selectin, s), seeds)),
        _entry("ICAM-1-alone firm boundary, /µm²", firm_boundary(stats, alone_icam),
               band=_band(lambda s: firm_boundary(stats, alone_icam, s), seeds)),
        _entry("ratio", found, band=_band(ratio, seeds))]


def _s8a(stats):
    column = [Point(10, i) for i in SELECTIN_TEN]
    paused = [value(stats, p, "paused_fraction") for p in column]
    means = [m for m, _ in paused]
    rising = all(b > a for a, b in zip(means[:4], means[1:4], strict=False))
    at_three = abs(means[3] - 0.97) <= READING_TOLERANCE
    stays = all(m >= means[3] - READING_TOLERANCE for m in means[4:])
    return rising and at_three and stays, [
        _entry(f"paused at {p.label}", m, e) for p, (m, e) in zip(column, paused, strict=True)]


def _s8d(stats):
    column = [Point(10, i) for i in (1.0, 3.0, 5.0)]
    pauses = [value(stats, p, "mean_pause_s") for p in column]
    means = [m for m, _ in pauses]
    return means[0] < means[1] < means[2], [
        _entry(f"mean pause (s) at {p.label}", m, e)
        for p, (m, e) in zip(column, pauses, strict=True)]


def _s8e(stats):
    moving, error = value(stats, Point(10, 5), "moving_velocity_ratio")
    return moving > 0.5, [_entry("V/V_H of moving windows at (10, 5)", moving, error)]


def _s8f(stats):
    few, many = Point(1, 1), Point(60, 1)
    pause_few, pause_many = value(stats, few, "mean_pause_s"), value(stats, many, "mean_pause_s")
    move_few = value(stats, few, "moving_velocity_ratio")
    move_many = value(stats, many, "moving_velocity_ratio")
    passed = pause_many[0] <= 1.5 * pause_few[0] and move_many[0] < move_few[0]
    return passed, [_entry("mean pause (s) at (1, 1)", *pause_few),
                    _entry("mean pause (s) at (60, 1)", *pause_many),
                    _entry("V/V_H of moving windows at (1, 1)", *move_few),
                    _entry("V/V_H of moving windows at (60, 1)", *move_many)]


def _no_cliff(stats):
    ratios = [value(stats, Point(s, 0))[0] for s in (10, 30, 60)]
    steps = [ratios[0] / ratios[1], ratios[1] / ratios[2]]
    return max(steps) <= CLIFF_RATIO, [_entry("V/V_H(10, 0) / V/V_H(30, 0)", steps[0]),
                                       _entry("V/V_H(30, 0) / V/V_H(60, 0)", steps[1])]


def point_table(stats):
    """Per point: V/V_H, state, paused, mean pause, JSON-ready."""
    rows = {}
    for point, s in stats.items():
        ratio, error = value(stats, point)
        rows[point.label] = {
            "velocity_ratio": ratio, "velocity_ratio_se": error, "state": classify(ratio),
            "paused_fraction": value(stats, point, "paused_fraction")[0],
            "mean_pause_s": value(stats, point, "mean_pause_s")[0],
            "moving_velocity_ratio": value(stats, point, "moving_velocity_ratio")[0],
            "velocity_ratio_per_seed": [float(v) for v in s["velocity_ratio"]]}
    return rows


def markdown(checks):
    """The scorecard as a Markdown table (check, statement, values, pass)."""
    lines = ["| check | statement | measured | pass |", "|---|---|---|---|"]
    for key, check in checks.items():
        values = "; ".join(_format(entry) for entry in check["values"])
        lines.append(f"| {key} | {check['statement']} | {values} | "
                     f"{'yes' if check['passed'] else '**no**'} |")
    passed = sum(c["passed"] for c in checks.values())
    lines.append(f"\n{passed} of {len(checks)} checks pass.")
    return "\n".join(lines)


def _format(entry):
    number = entry["value"]
    text = f"{entry['what']} {number:.3g}" if isinstance(number, float) else \
        f"{entry['what']} {number}"
    if entry.get("standard_error") is not None and np.isfinite(entry["standard_error"]):
        text += f" ± {entry['standard_error']:.2g}"
    if entry.get("band_68") is not None:
        text += f" [{entry['band_68'][0]:.3g}, {entry['band_68'][1]:.3g}]"
    return text


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="CI: 2 seeds × 0.3 s")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    parser.add_argument("--out", default=str(Path("jaxad-output") / "fidelity"))
    parser.add_argument("--over", default="", help="TOML laid over each point's scene")
    arguments = parser.parse_args(argv)
    if arguments.quick:
        arguments.seeds, arguments.duration = 2, 0.3
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    stats = run_points(points(), arguments.seeds, arguments.duration, arguments.over)
    checks = check_results(stats, arguments.seeds)
    report = {"seeds": arguments.seeds, "duration_s": arguments.duration,
              "over": arguments.over, "wall_time_s": time.perf_counter() - started,
              "thresholds": {"firm": FIRM_ADHESION_RATIO, "no_adhesion": NO_ADHESION_RATIO},
              "checks": checks, "points": point_table(stats)}
    (out / "fidelity.json").write_text(json.dumps(report, indent=1))
    table = markdown(checks)
    (out / "fidelity.md").write_text(table + "\n")
    print(table)
    print(f"wrote {out / 'fidelity.json'} and {out / 'fidelity.md'} "
          f"({report['wall_time_s']:.0f} s)")
    return report


if __name__ == "__main__":
    main()
