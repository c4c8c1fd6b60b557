"""The three G = 100 1/s scenes of `accuracy_cost.py` with 4× its seeds: the default dt (JSON).

Runs the `rolling` (selectin 10 /µm²), `boundary` (10, ICAM-1 1.2) and `firm` (10, 4)
reference scenes with the implicit integrator in float32 at dt 1e-6 (the paired reference),
1e-5, 2e-5, 3e-5 and 5e-5 s, 128 seeds × 1 s, and prints per dt the per-seed paired bias (% of
the reference, with its 95% CI) of mean V/V_H, paused fraction, mean bonds and mean bond
lifetime, whether each is under 2% with its CI (`jaxad.analysis.bias_verdict`), and the wall
seconds per simulated cell-second. `cheapest_qualifying_dt_s` is the largest dt at which every
statistic of every scene qualifies. About 15 minutes on the 2-core machine when quiet.

Written because `accuracy_cost.py`'s 32 seeds left the rolling scene's paused fraction at
2e-5 s unresolved (+0.73 ± 1.83%), which had held the default at 1e-5 s; the default dt rule
(`jaxad.scene.DEFAULT_DT_S`) is taken from this run (docs/results/accuracy.md, "Defaults").

Options narrow or lengthen the run: `--time-steps` (the later dt, s; the 1e-6-s reference is
always run first), `--scenes` (of `rolling boundary firm`) and `--duration` (s per run; longer
runs narrow the paused fraction's CI, which counts 33-ms windows, and leave more of the capture
transient behind).

    python benchmarks/accuracy_low_shear.py [--seeds 128] [--duration 1] [--out FILE]
        [--time-steps 1e-5 2e-5 3e-5 5e-5] [--scenes rolling boundary firm]
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import accuracy_cost  # noqa: E402
from accuracy_report import reference_summary  # noqa: E402

TIME_STEPS_S = (1e-6, 1e-5, 2e-5, 3e-5, 5e-5)
SCENES = ("rolling", "boundary", "firm")
THRESHOLD = 0.02


def scene_report(runner, scene, time_steps_s=TIME_STEPS_S, duration_s=1.0):
    """Per dt: bias and CI (%) of each statistic against the first dt's run (the 1e-6-s
    reference), and the cost; runs of `duration_s` seconds."""
    records = {dt: runner.run(scene, accuracy_cost.Setting(dt_s=dt), duration_s)
               for dt in time_steps_s}
    return {"description": scene.description,
            "reference": reference_summary(records[time_steps_s[0]]),
            "by_dt_s": accuracy_cost.bias_by_dt(records, threshold=THRESHOLD)}


def _positive(text):
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return value


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=128)
    parser.add_argument("--duration", type=_positive, default=1.0, help="s per run")
    parser.add_argument("--time-steps", type=_positive, nargs="+", default=TIME_STEPS_S[1:],
                        help="dt (s) to compare with the 1e-6-s reference")
    parser.add_argument("--scenes", nargs="+", choices=SCENES, default=SCENES)
    parser.add_argument("--out", help="also write the JSON to this file")
    arguments = parser.parse_args(argv)
    time_steps = (TIME_STEPS_S[0], *sorted(arguments.time_steps))
    runner = accuracy_cost.Runner(arguments.seeds,
                                  lambda message: print(message, file=sys.stderr))
    scenes = {scene.name: scene_report(runner, scene, time_steps, arguments.duration)
              for scene in accuracy_cost.reference_scenes(1.2) if scene.name in arguments.scenes}
    passing = [dt for dt in time_steps[1:]
               if all(verdict == "yes" for scene in scenes.values()
                      for verdict in scene["by_dt_s"][f"{dt:g}"]["qualifies"].values())]
    accuracy_cost.print_json({"reference_dt_s": time_steps[0], "seeds": arguments.seeds,
                              "duration_s": arguments.duration, "threshold": THRESHOLD,
                              "cheapest_qualifying_dt_s": max(passing, default=None),
                              "scenes": scenes}, arguments.out)

if __name__ == "__main__":
    main()
