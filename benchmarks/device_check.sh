#!/usr/bin/env bash
# The prepared check of jaxad on a lent accelerator (docs/guide/gpu.md), under 5 minutes on a
# GPU: the environment, a test subset, throughput against batch size, E2 --quick with its wall
# time, and adaptive E2 at reduced seeds. Each step has a time limit, and a step that fails or
# runs out of time is recorded and the next one runs.
#
#     bash benchmarks/device_check.sh                  # on the device, from the repository root
#     OUT=/some/folder bash benchmarks/device_check.sh # results there (the device tool's $OUT)
#     DEVICE_CHECK_TINY=1 JAX_PLATFORMS=cpu bash benchmarks/device_check.sh   # every step cut
#                                                      # to seconds: the test of this script
#
# Results go under $OUT if it is set, else jaxad-output/device_check: summary.json (each step's
# exit status and wall seconds, the devices), environment.json, and per step its log and
# output (tests.log, throughput.json, e2_quick/, e2_adaptive/ with its figure, dataset and
# store).
set -u
cd "$(dirname "$0")/.."
OUT="${OUT:-jaxad-output/device_check}"
mkdir -p "$OUT"
PYTHON="${PYTHON:-python}"
export JAX_COMPILATION_CACHE_DIR="${JAX_COMPILATION_CACHE_DIR:-$OUT/compilation-cache}"

if [ "${DEVICE_CHECK_TINY:-0}" = "1" ]; then
  TESTS=(tests/test_adaptive.py -k "looks or sequential_test")
  BATCHES="8,16"; THROUGHPUT_S=0.002
  E2_QUICK=(--quick --duration 0.01)
  E2_ADAPTIVE=(--quick --adaptive --seeds 2 --duration 0.01)
  LIMIT_TESTS=120; LIMIT_THROUGHPUT=120; LIMIT_E2=240; LIMIT_ADAPTIVE=300
else
  TESTS=(tests/test_adaptive.py tests/test_determinism.py tests/test_sweep_cases.py)
  BATCHES="256,1024,4096,16384"; THROUGHPUT_S=0.05
  E2_QUICK=(--quick)
  E2_ADAPTIVE=(--adaptive --seeds 2 --duration 0.5)
  LIMIT_TESTS=50; LIMIT_THROUGHPUT=40; LIMIT_E2=60; LIMIT_ADAPTIVE=90  # 4.5 min at most
fi

STEPS=()
# step NAME LIMIT_S COMMAND...: run COMMAND with a time limit, log to $OUT/NAME.log, record its
# exit status (124: out of time) and wall seconds
step() {
  local name="$1" limit="$2"; shift 2
  local started ended status
  started=$(date +%s.%N)
  timeout --signal=INT --kill-after=10 "$limit" "$@" > "$OUT/$name.log" 2>&1
  status=$?
  ended=$(date +%s.%N)
  STEPS+=("{\"step\": \"$name\", \"exit_status\": $status, \"limit_s\": $limit, \"wall_s\": $(
    "$PYTHON" -c "print(round($ended - $started, 2))")}")
  echo "[device_check] $name: exit $status after $(
    "$PYTHON" -c "print(round($ended - $started, 1))") s (log $OUT/$name.log)"
}

step environment 30 "$PYTHON" -c "
import json, jax, jaxlib, platform
json.dump({'devices': [str(d) for d in jax.devices()], 'backend': jax.default_backend(),
           'jax': jax.__version__, 'jaxlib': jaxlib.__version__,
           'platform': platform.platform()}, open('$OUT/environment.json', 'w'), indent=1)
print(open('$OUT/environment.json').read())"
step tests "$LIMIT_TESTS" "$PYTHON" -m pytest -q -p no:cacheprovider "${TESTS[@]}"
step throughput "$LIMIT_THROUGHPUT" bash -c \
  "'$PYTHON' benchmarks/sweep.py --inner --batches $BATCHES --duration $THROUGHPUT_S \
   > '$OUT/throughput.json'"
step e2_quick "$LIMIT_E2" "$PYTHON" experiments/e2_state_diagram.py "${E2_QUICK[@]}" \
  --out "$OUT/e2_quick"
step e2_adaptive "$LIMIT_ADAPTIVE" "$PYTHON" experiments/e2_state_diagram.py \
  "${E2_ADAPTIVE[@]}" --out "$OUT/e2_adaptive"

"$PYTHON" - "$OUT" "${STEPS[@]}" <<'EOF'
import json, sys
from pathlib import Path

out, steps = Path(sys.argv[1]), [json.loads(s) for s in sys.argv[2:]]
summary = {"steps": steps}
environment = out / "environment.json"
if environment.exists():
    summary["environment"] = json.loads(environment.read_text())
throughput = out / "throughput.json"
if throughput.exists() and throughput.read_text().strip():
    summary["throughput"] = json.loads(throughput.read_text().strip().splitlines()[-1])
adaptive = out / "e2_adaptive" / "e2_state_diagram_adaptive.nc"
if adaptive.exists():
    import numpy as np
    import xarray as xr

    with xr.open_dataset(adaptive, engine="scipy") as data:
        summary["e2_adaptive"] = {key: np.asarray(data.attrs[key]).item() for key in (
            "rounds", "complete", "cells_run", "simulated_cell_seconds", "grid_cell_seconds")}
(out / "summary.json").write_text(json.dumps(summary, indent=1))
print(json.dumps(summary, indent=1))
EOF
