"""The fidelity scorecard: every statement of the source about its two-receptor state diagram at
G = 100 1/s, as a check with a value, its uncertainty and pass or fail.

The statements (densities as (selectin, ICAM-1) per µm², integrin k_f0 1000 1/s unless said;
docs/design/model.md, "Fidelity scorecard", gives each with the reading chosen here):

- Fig. 2's sample points: (1, 0) no adhesion at V/V_H 0.60, (10, 0) rolling at 0.04 (its
  state, and its mean within 2×, two checks), (10, 4) firm adhesion at 0.003.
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
                                   [--over TOML] [--pause-thresholds V [V ...]]

`--over` is a TOML fragment of model keys laid over the default scene (for example
`[slip_on_rate]\\ndiffusivity_um2_per_s = 0.005`), to score another model. The points run as
one sweep (a case each, `[sweep] cases`) into the resumable store `OUT/store`. Writes
`fidelity.json` and `fidelity.md` (the table docs/design/model.md carries) into `--out`
(default `jaxad-output/fidelity`). `--pause-thresholds` scores the pause checks (S8) alone at
each threshold (µm/s) on one axis of the same runs, for the definition's sensitivity (window:
`--over '[analysis]\\npause_window_s = 0.1'`); it writes `pause_sensitivity.json` and `.md`.
`--quick` (2 seeds × 0.3 s) checks the pipeline in CI; its values are not converged.
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import tomllib

from jaxad import sweep
from jaxad.analysis import FIRM_ADHESION_RATIO, NO_ADHESION_RATIO, classify, mean_pause_s
from jaxad.step import error_flags

READING_TOLERANCE = 0.05
"""Paused shares read off the source's figure are matched to ±0.05 (its curves' line width and
the spread of its few runs)."""
CLIFF_RATIO = 3.0
BOUNDARY_SPREAD = 2.0
"""S6's "relatively insensitive": the firm boundary's largest over smallest ICAM-1 density over
k_f0,int 10, 100, 1000 1/s at most 2."""
SELECTIN_TO_ICAM = (10**0.5, 10**1.5)
"""S7's "about an order of magnitude": the ratio within half a decade of 10."""
MARGIN_ERRORS = 2.0
"""A state check's miss is read this many standard errors towards its nearer bound."""
STATE_WEIGHT = {key: 100.0 for key in ("fig2_no_adhesion", "fig2_rolling", "fig2_firm", "s1",
                                       "s2", "s3", "s4", "s5")}
"""The published states weigh 100× in the search's loss: a state comes before a mean or a shape
(the rolling point's mean within 2×, `fig2_rolling_mean`, weighs 1)."""
BOOTSTRAP_SAMPLES = 400
BUCKETS = 3
"""Capacity buckets of the scorecard's sweep: dense and sparse points compile apart."""
SHORTEST_BUCKETED_S = 1.0
"""Runs shorter than this (the `--quick` checks) share one capacity bucket: their steps cost
less than the extra buckets' compiles."""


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
"""S6: ICAM-1 densities (1/µm²) per integrin on rate (1/s), at each of `ON_RATE_SELECTIN`."""
ON_RATE_SELECTIN = (10.0, 30.0)
"""S6's selectin densities (1/µm²): where selectin alone rolls fast (10) and slowly (30)."""


PAUSE_CHECKS = ("s8a", "s8b", "s8c", "s8d", "s8e", "s8f")
PAUSE_POINTS = ([Point(10.0, i) for i in SELECTIN_TEN]
                + [Point(s, i) for i in (1.0, 3.0) for s in (1.0, 30.0, 60.0)])
"""Every point the pause checks read."""


def points():
    """Every point the checks read, each once (in a fixed order: the committed scorecard
    stores hash their cases in it)."""
    chosen = [Point(s, 0.0) for s in SELECTIN_ALONE]
    chosen += [Point(0.0, i) for i in ICAM_ALONE]
    chosen += PAUSE_POINTS
    chosen += [Point(30.0, 3.0, 200.0), Point(0.0, 10.0, 10.0)]
    chosen += [Point(s, i, k) for s in ON_RATE_SELECTIN for k, column in ON_RATE_COLUMN.items()
               for i in column]
    unique = []
    for point in chosen:
        if point not in unique:
            unique.append(point)
    return unique


def sweep_text(seeds, duration, over="", axes="", chosen=None):
    """The scorecard as one sweep: the default model with `over` (TOML: model keys laid over
    it) and a case per point of `chosen` (default `points()`); `axes` (lines of `[sweep]`)
    adds axes, such as model constants, over which every case is repeated
    (`experiments/model_search.py`)."""
    cases = ",\n".join(
        f"  {{name = \"{p.label}\", species.selectin.wall_density_per_um2 = {p.selectin}, "
        f"species.integrin.wall_density_per_um2 = {p.icam}, species.integrin.kf0_per_s = "
        f"{p.kf0}}}" for p in (chosen or points()))
    document = {"scene": {"duration_s": duration},
                "species": {"selectin": {}, "integrin": {}}}
    _merge(document, tomllib.loads(over))
    buckets = BUCKETS if duration >= SHORTEST_BUCKETED_S else 1
    return (_toml(document) + f"\n[sweep]\nseeds = {seeds}\ncapacity_buckets = {buckets}\n"
            f"{axes}\ncases = [\n{cases}\n]\n")


def _merge(base, extra):
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value


def _toml(document, prefix=""):
    """A nested dict of numbers, strings and lists as TOML tables."""
    scalars = [f"{key} = {json.dumps(value)}" for key, value in document.items()
               if not isinstance(value, dict)]
    text = (f"[{prefix}]\n" if prefix and (scalars or not document) else "") + "".join(
        line + "\n" for line in scalars)
    for key, value in document.items():
        if isinstance(value, dict):
            text += _toml(value, f"{prefix}.{key}" if prefix else key)
    return text


def run_scorecard(seeds, duration, store, over="", axes="", chosen=None, progress=True):
    """Run the scorecard's sweep into the resumable `store` (rerunning resumes); returns the
    dataset (`jaxad.sweep.assemble`, dimensions [axes,] case, seed)."""
    return sweep.run(sweep.parse_sweep(sweep_text(seeds, duration, over, axes, chosen)), store,
                     progress=progress)


def statistics(dataset):
    """Per-seed statistics of every point from a scorecard dataset with no axes but `case`
    (select the other axes first): {point: dict of (seeds,) arrays}."""
    pauses = mean_pause_s(dataset)
    ratio, paused = dataset["velocity_ratio"], dataset["paused_fraction"]
    valid = ((error_flags(dataset["flags"]) == 0) & (dataset["overflow"] == 0)
             & np.isfinite(ratio))
    stats = {}
    for case in range(dataset.sizes["case"]):
        at = {"case": case}
        point = Point(*(float(dataset[name][case]) for name in (
            "selectin_wall_density_per_um2", "integrin_wall_density_per_um2",
            "integrin_kf0_per_s")))
        with np.errstate(invalid="ignore", divide="ignore"):
            moving = (ratio[at] / (1.0 - paused[at])).values
        stats[point] = {"velocity_ratio": ratio[at].values,
                               "paused_fraction": paused[at].values,
                               "mean_pause_s": pauses[at].values,
                               "moving_velocity_ratio": moving, "valid": valid[at].values}
    return stats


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
    """68% bootstrap interval of `function(seed indices)` over resampled seeds (None when
    `seeds` is None: no bands asked for)."""
    if seeds is None:
        return None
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


STATE_RANGES = {"no_adhesion": (NO_ADHESION_RATIO, np.inf),
                "rolling": (FIRM_ADHESION_RATIO, NO_ADHESION_RATIO),
                "firm_adhesion": (0.0, FIRM_ADHESION_RATIO)}


class Outcome:
    """A check's result: whether it passed, its measured values (`_entry`s), and its miss, a
    distance ≥ 0 from passing (0 when it passes) in units of a factor e of a velocity or of
    `READING_TOLERANCE` of a paused share, which the model search sums in squares."""

    def __init__(self, miss, entries, passed=None):
        self.miss = float(miss) if np.isfinite(miss) else 10.0
        self.entries = entries
        self.passed = self.miss == 0.0 if passed is None else bool(passed)


def _log_outside(x, low, high):
    """How far x lies outside [low, high], in natural-log units (0 inside)."""
    if not np.isfinite(x) or x <= 0:
        return np.inf if low > 0 else 0.0
    below = np.log(low / x) if low > 0 else 0.0
    above = np.log(x / high) if np.isfinite(high) else 0.0
    return max(0.0, below, above)


def _ratio_check(stats, point, low, high):
    """V/V_H at `point` in [low, high] (the state ranges of `STATE_RANGES` are half-open; a
    boundary value counts for the more adherent state, as `jaxad.analysis.classify`). The check
    passes on the seed mean; its miss is measured `MARGIN_ERRORS` standard errors towards the
    nearer bound, so that the search prefers a state held with margin."""
    ratio, error = value(stats, point)
    error = error if np.isfinite(error) else 0.0
    passed = _log_outside(ratio, low, high) == 0.0 and not (ratio == low and low > 0)
    pessimistic = max(_log_outside(ratio - MARGIN_ERRORS * error, low, high),
                      _log_outside(ratio + MARGIN_ERRORS * error, low, high))
    return Outcome(pessimistic, [_entry(f"V/V_H at {point.label}", ratio, error)],
                   passed=passed)


def _state_check(stats, point, state):
    return _ratio_check(stats, point, *STATE_RANGES[state])


def _all(outcomes):
    return Outcome(float(np.sqrt(sum(o.miss**2 for o in outcomes))),
                   [e for o in outcomes for e in o.entries],
                   passed=all(o.passed for o in outcomes))


def _paused_near(stats, point, target):
    paused, error = value(stats, point, "paused_fraction")
    miss = max(0.0, abs(paused - target) - READING_TOLERANCE) / READING_TOLERANCE
    return Outcome(miss, [_entry(f"paused at {point.label} (source {target:g})", paused,
                                 error)])


def _paused_above(stats, point, threshold):
    paused, error = value(stats, point, "paused_fraction")
    return Outcome(max(0.0, threshold - paused) / READING_TOLERANCE,
                   [_entry(f"paused at {point.label} (> {threshold:g})", paused, error)])


def _increasing(values):
    """Log-distance of a sequence from strictly increasing (0 if it is)."""
    return float(np.sqrt(sum(max(0.0, np.log(a / b)) ** 2 if a > 0 and b > 0 else 0.0
                             for a, b in zip(values[:-1], values[1:], strict=True))))


def _columns():
    alone_selectin = [(s, Point(s, 0.0)) for s in SELECTIN_ALONE]
    alone_icam = [(i, Point(0.0, i)) for i in ICAM_ALONE]
    on_rate = {(s, k): [(i, Point(s, i, k)) for i in column] for s in ON_RATE_SELECTIN
               for k, column in ON_RATE_COLUMN.items()}
    return alone_selectin, alone_icam, on_rate


def _definitions(stats, seeds):
    """(id, statement, thunk returning an `Outcome`) for every check."""
    P = Point
    alone_selectin, alone_icam, on_rate = _columns()
    return [
        ("fig2_no_adhesion", "(1, 0) no adhesion (source V/V_H 0.60)",
         lambda: _state_check(stats, P(1, 0), "no_adhesion")),
        ("fig2_rolling", "(10, 0) rolling (source V/V_H 0.04)",
         lambda: _state_check(stats, P(10, 0), "rolling")),
        ("fig2_rolling_mean", "(10, 0) within 2× of the source's 0.04",
         lambda: _ratio_check(stats, P(10, 0), 0.02, 0.08)),
        ("fig2_firm", "(10, 4) firm adhesion (source 0.003)",
         lambda: _state_check(stats, P(10, 4), "firm_adhesion")),
        ("s1", "selectin 30 alone rolls", lambda: _state_check(stats, P(30, 0), "rolling")),
        ("s2", "above selectin 60 adhesion is firm: 80 and 100 alone",
         lambda: _all([_state_check(stats, P(s, 0), "firm_adhesion") for s in (80, 100)])),
        ("s3", "ICAM-1 3 alone rolls", lambda: _state_check(stats, P(0, 3), "rolling")),
        ("s4", "(30, 3) firm whenever k_f0,int > 100 1/s: at 200 and 1000",
         lambda: _all([_state_check(stats, P(30, 3, k), "firm_adhesion")
                       for k in (200.0, 1000.0)])),
        ("s5", "above ICAM-1 4 adhesion is firm: 5 and 6 alone",
         lambda: _all([_state_check(stats, P(0, i), "firm_adhesion") for i in (5, 6)])),
        ("s6", "the firm boundary's ICAM-1 hardly moves with k_f0,int 10–1000 (at selectin 10 "
         "and 30), and at k_f0,int 10 integrin alone does not arrest",
         lambda: _s6(stats, on_rate, seeds)),
        ("s7", "selectin needs about 10× the density of ICAM-1 for firm adhesion",
         lambda: _s7(stats, alone_selectin, alone_icam, seeds)),
        ("s8a", "selectin 10: paused rises with ICAM-1 to 0.97 at 3 and stays there",
         lambda: _s8a(stats)),
        ("s8b", "ICAM-1 1: paused 0.60, 0.80, 0.85 at selectin 1, 10, 60",
         lambda: _all([_paused_near(stats, P(s, 1), t)
                       for s, t in ((1, 0.6), (10, 0.8), (60, 0.85))])),
        ("s8c", "ICAM-1 3: paused above 0.95 at selectin 1, 10, 30, 60",
         lambda: _all([_paused_above(stats, P(s, 3), 0.95) for s in (1, 10, 30, 60)])),
        ("s8d", "more ICAM-1, longer pauses (selectin 10, ICAM-1 1, 3, 5)",
         lambda: _s8d(stats)),
        ("s8e", "saltatory at high ICAM-1: moving windows at (10, 5) above 0.5 V_H",
         lambda: _s8e(stats)),
        ("s8f", "more selectin: pauses no longer (≤ 1.5×), the cell slower between them "
         "(ICAM-1 1, selectin 1 against 60)", lambda: _s8f(stats)),
        ("no_cliff", f"selectin alone falls at most {CLIFF_RATIO:g}× from 10 to 30 and 30 to 60",
         lambda: _no_cliff(stats)),
        ("valid", "no cell set an error flag or kept an overflow", lambda: _valid(stats)),
    ]


def check_results(stats, seeds, bands=True):
    """Every check whose points `stats` holds: id → {statement, passed, miss, values}. A
    check's verdict and miss read the seed means; `bands=False` leaves out the boundaries'
    bootstrap bands over `seeds` (the search scores many combinations and resamples)."""
    checks = {}
    for key, statement, outcome in _definitions(stats, seeds if bands else None):
        try:
            found = outcome()
        except KeyError:  # a point this run did not simulate (a part of the scorecard)
            continue
        checks[key] = {"statement": statement, "passed": found.passed, "miss": found.miss,
                       "values": found.entries}
    return checks


def loss(checks):
    """The model search's loss: the sum of the checks' weighted squared misses
    (`STATE_WEIGHT` for the published states, 1 for the others)."""
    return float(sum(STATE_WEIGHT.get(key, 1.0) * check["miss"] ** 2
                     for key, check in checks.items()))


def _valid(stats):
    valid = np.concatenate([np.asarray(v["valid"]) for v in stats.values()])
    return Outcome(float((~valid).sum()), [_entry("cells flagged or overflowed",
                                                  int((~valid).sum()))])


def _s6(stats, on_rate, seeds):
    """At each selectin density of `ON_RATE_SELECTIN`, the firm boundary's ICAM-1 over the
    integrin on rates: largest / smallest ≤ `BOUNDARY_SPREAD`, and no lower at 10 1/s than at
    1000 1/s; and (0, 10) at k_f0,int 10 not firm."""
    found = {key: firm_boundary(stats, column) for key, column in on_rate.items()}
    bands = {key: _band(lambda s, c=column: firm_boundary(stats, c, s), seeds)
             for key, column in on_rate.items()}
    squares, entries = 0.0, []
    for selectin in ON_RATE_SELECTIN:
        boundaries = {k: b for (s, k), b in found.items() if s == selectin}
        spread = max(boundaries.values()) / min(boundaries.values())
        with np.errstate(divide="ignore"):  # no crossing at k_f0 10 (inf) reads as no lower
            lower_at_slow = max(0.0, np.log(boundaries[1000.0] / boundaries[10.0]))
        squares += max(0.0, np.log(spread / BOUNDARY_SPREAD)) ** 2 + lower_at_slow**2
        entries += [_entry(f"firm boundary, ICAM-1 /µm², selectin {selectin:g}, k_f0,int {k:g}",
                           boundaries[k], band=bands[(selectin, k)]) for k in sorted(boundaries)]
        entries.append(_entry(f"largest / smallest boundary at selectin {selectin:g}", spread))
    alone, error = value(stats, Point(0.0, 10.0, 10.0))
    squares += _log_outside(alone, FIRM_ADHESION_RATIO, np.inf) ** 2
    entries.append(_entry("V/V_H at (0, 10, kf0 10)", alone, error))
    return Outcome(np.sqrt(squares), entries)


def _s7(stats, alone_selectin, alone_icam, seeds):
    def ratio(s=None):
        return firm_boundary(stats, alone_selectin, s) / firm_boundary(stats, alone_icam, s)

    found = ratio()
    return Outcome(_log_outside(found, *SELECTIN_TO_ICAM), [
        _entry("selectin-alone firm boundary, /µm²", firm_boundary(stats, alone_selectin),
               band=_band(lambda s: firm_boundary(stats, alone_selectin, s), seeds)),
        _entry("ICAM-1-alone firm boundary, /µm²", firm_boundary(stats, alone_icam),
               band=_band(lambda s: firm_boundary(stats, alone_icam, s), seeds)),
        _entry("ratio", found, band=_band(ratio, seeds))])


def _s8a(stats):
    column = [Point(10, i) for i in SELECTIN_TEN]
    paused = [value(stats, p, "paused_fraction") for p in column]
    means = [m for m, _ in paused]
    rising = sum(max(0.0, a - b) for a, b in zip(means[:3], means[1:4], strict=True))
    at_three = max(0.0, abs(means[3] - 0.97) - READING_TOLERANCE)
    stays = sum(max(0.0, means[3] - READING_TOLERANCE - m) for m in means[4:])
    return Outcome((rising + at_three + stays) / READING_TOLERANCE, [
        _entry(f"paused at {p.label}", m, e) for p, (m, e) in zip(column, paused, strict=True)])


def _s8d(stats):
    column = [Point(10, i) for i in (1.0, 3.0, 5.0)]
    pauses = [value(stats, p, "mean_pause_s") for p in column]
    return Outcome(_increasing([m for m, _ in pauses]), [
        _entry(f"mean pause (s) at {p.label}", m, e)
        for p, (m, e) in zip(column, pauses, strict=True)])


def _s8e(stats):
    moving, error = value(stats, Point(10, 5), "moving_velocity_ratio")
    return Outcome(_log_outside(moving, 0.5, np.inf),
                   [_entry("V/V_H of moving windows at (10, 5)", moving, error)])


def _s8f(stats):
    few, many = Point(1, 1), Point(60, 1)
    pause_few, pause_many = value(stats, few, "mean_pause_s"), value(stats, many, "mean_pause_s")
    move_few = value(stats, few, "moving_velocity_ratio")
    move_many = value(stats, many, "moving_velocity_ratio")
    miss = np.hypot(_log_outside(pause_many[0] / pause_few[0], 0.0, 1.5),
                    _increasing([move_many[0], move_few[0]]))
    return Outcome(miss, [_entry("mean pause (s) at (1, 1)", *pause_few),
                          _entry("mean pause (s) at (60, 1)", *pause_many),
                          _entry("V/V_H of moving windows at (1, 1)", *move_few),
                          _entry("V/V_H of moving windows at (60, 1)", *move_many)])


def _no_cliff(stats):
    ratios = [value(stats, Point(s, 0))[0] for s in (10, 30, 60)]
    steps = [ratios[0] / ratios[1], ratios[1] / ratios[2]]
    return Outcome(np.hypot(*[_log_outside(step, 0.0, CLIFF_RATIO) for step in steps]),
                   [_entry("V/V_H(10, 0) / V/V_H(30, 0)", steps[0]),
                    _entry("V/V_H(30, 0) / V/V_H(60, 0)", steps[1])])


THRESHOLD_AXIS = "analysis.pause_threshold_um_per_s"


def pause_sensitivity(seeds, duration, store, thresholds, over=""):
    """The pause checks (`PAUSE_CHECKS`) at each pause threshold (µm/s) of `thresholds`, from
    one sweep whose threshold axis repeats the same cells (the same seeds, so the same
    trajectories). Returns {threshold: checks}."""
    axis = f"{THRESHOLD_AXIS} = {json.dumps([float(t) for t in thresholds])}\n"
    dataset = run_scorecard(seeds, duration, store, over, axis, PAUSE_POINTS)
    dimension = sweep.dimension_name(THRESHOLD_AXIS)
    results = {}
    for index, threshold in enumerate(thresholds):
        checks = check_results(statistics(dataset.isel({dimension: index})), seeds)
        results[float(threshold)] = {key: checks[key] for key in PAUSE_CHECKS}
    return results


def sensitivity_markdown(results):
    """One row per threshold: each pause check's values and verdict."""
    lines = ["| threshold (µm/s) | " + " | ".join(PAUSE_CHECKS) + " |",
             "|---|" + "---|" * len(PAUSE_CHECKS)]
    for threshold, checks in results.items():
        cells = [", ".join(f"{entry['value']:.2f}" for entry in checks[key]["values"])
                 + (" (pass)" if checks[key]["passed"] else " (**fail**)")
                 for key in PAUSE_CHECKS]
        lines.append(f"| {threshold:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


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
    parser.add_argument("--pause-thresholds", type=float, nargs="+", metavar="V",
                        help="score the pause checks alone at each threshold (µm/s)")
    arguments = parser.parse_args(argv)
    if arguments.quick:
        arguments.seeds, arguments.duration = 2, 0.3
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if arguments.pause_thresholds:
        return _sensitivity_main(arguments, out, started)
    dataset = run_scorecard(arguments.seeds, arguments.duration, out / "store", arguments.over)
    stats = statistics(dataset)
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


def _sensitivity_main(arguments, out, started):
    results = pause_sensitivity(arguments.seeds, arguments.duration, out / "store",
                                arguments.pause_thresholds, arguments.over)
    report = {"seeds": arguments.seeds, "duration_s": arguments.duration,
              "over": arguments.over, "wall_time_s": time.perf_counter() - started,
              "checks_by_threshold": {f"{t:g}": checks for t, checks in results.items()}}
    (out / "pause_sensitivity.json").write_text(json.dumps(report, indent=1))
    table = sensitivity_markdown(results)
    (out / "pause_sensitivity.md").write_text(table + "\n")
    print(table)
    print(f"wrote {out / 'pause_sensitivity.json'} ({report['wall_time_s']:.0f} s)")
    return report


if __name__ == "__main__":
    main()
