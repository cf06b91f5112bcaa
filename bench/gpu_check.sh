#!/usr/bin/env bash
# The prepared GPU check: under 8 minutes on one NVIDIA GPU, everything it measures as JSON under $OUT.
#
#   OUT=/path/to/out bash bench/gpu_check.sh                 # on a CUDA machine
#   BACKEND=taichi-cpu DEVICE=cpu SMALL=1 bash bench/gpu_check.sh   # its CPU path, small (tests/test_gpu_check.py)
#
# 1. taichi-cuda starts (no silent CPU fallback) and torch sees the device;
# 2. the physics, robot and task tests on that backend (DEXPOUR_TEST_BACKEND; TESTS picks them);
# 3. bench/physics.py --scene robot: 2048 envs with 32 proxies, 1024 envs with PBF at 1 cm;
# 4. bench/train_cost.py: PPO iterations at 1024 envs with torch on the device.
# A step that fails is recorded in $OUT/steps.txt and the next one runs; the exit status is the
# number of failed steps.
set -u
OUT=${OUT:-runs/gpu_check}
BACKEND=${BACKEND:-taichi-cuda}
DEVICE=${DEVICE:-cuda}
PY=${PY:-python}
SMALL=${SMALL:-0}
TESTS=${TESTS:-tests/physics tests/robot/test_dynamics.py tests/robot/test_kinematics.py tests/task/test_env.py tests/task/test_rewards.py}
if [ "$SMALL" = 1 ]; then
  R32="--num-envs 1 --particles 1 --seconds 0.05"; RF="--num-envs 1 --particles 70 --seconds 0.05"
  TC="--num-envs 2 --iterations 1 --configs proxy_32"
else
  R32="--num-envs 2048 --particles 32 --seconds 0.5"; RF="--num-envs 1024 --particles 585 --seconds 0.25"
  TC="--num-envs 1024 --iterations 2"
fi
cd "$(dirname "$0")/.."
mkdir -p "$OUT"
: > "$OUT/steps.txt"
failed=0
step() {  # step NAME CMD...: run, time, record
  local name=$1; shift
  local t0=$SECONDS
  if "$@" > "$OUT/$name.log" 2>&1; then
    echo "$name ok $((SECONDS - t0)) s" | tee -a "$OUT/steps.txt"
  else
    echo "$name FAILED (rc $?) $((SECONDS - t0)) s: see $name.log" | tee -a "$OUT/steps.txt"
    failed=$((failed + 1))
  fi
}
step init $PY -c "
import json, torch
from dexpour_ti import backend
from dexpour_ti.provenance import provenance
backend.init_backend('$BACKEND')
dev = '$DEVICE'
assert dev == 'cpu' or torch.cuda.is_available(), 'torch sees no CUDA device'
json.dump({**provenance('$BACKEND', dev), 'torch_cuda': torch.cuda.is_available()}, open('$OUT/init.json', 'w'))
"
step tests env DEXPOUR_TEST_BACKEND="$BACKEND" $PY -m pytest -q -x $TESTS --junitxml "$OUT/tests.xml"
step bench_r32 $PY bench/physics.py --scene robot --liquid proxy $R32 --backend "$BACKEND" --json "$OUT/bench_r32.json"
step bench_rf $PY bench/physics.py --scene robot --liquid fluid $RF --backend "$BACKEND" --json "$OUT/bench_rf.json"
step train_cost $PY bench/train_cost.py $TC --backend "$BACKEND" --device "$DEVICE" --json "$OUT/train_cost.json"
exit $failed
