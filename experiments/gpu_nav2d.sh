#!/usr/bin/env bash
# One GPU call: install carried wheels, benchmark, then paper-preset Nav2D runs of LSD and HaSD side
# by side for as many steps as TRAIN_SECONDS allows (at least the 150K the feedback schedule needs).
# Usage on the device machine: TRAIN_SECONDS=300 SEEDS=1 bash experiments/gpu_nav2d.sh
set -uo pipefail
OUT=${OUT:-out}; mkdir -p "$OUT"
python -m pip install -q --no-deps --no-index .whl/*.whl 2>&1 | grep -v "Running pip as" | tail -3
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1 PYTHONWARNINGS=ignore
nvidia-smi -L
python -c "import jax, flax, optax, orbax.checkpoint, brax, mujoco; print('jax', jax.__version__, jax.devices())"
[ -n "${SKIP_BENCH:-}" ] || python -m experiments.bench --runs ${BENCH_RUNS:-1,5,25} --steps ${BENCH_STEPS:-1000} --out "$OUT/bench_nav2d.json" 2>&1 | grep -v -i warp
if [ -z "${STEPS:-}" ]; then STEPS=$(python - <<PY
import json; rows=json.load(open("$OUT/bench_nav2d.json")); sps=rows[0]["env_steps_per_s_per_run"]
s=int(sps*0.4*${TRAIN_SECONDS:-300}/25000)*25000
print(max(150000, min(1000000, s)))
PY
); fi
echo "paper runs with STEPS=$STEPS"
for M in lsd hasd; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.4 timeout ${TRAIN_TIMEOUT:-480} python -m hasd_jax train --preset paper --method $M --seeds ${SEEDS:-1} \
    --steps $STEPS --out "$OUT/runs" --name paper --no-progress > "$OUT/train_$M.log" 2>&1 &
done
wait
for M in lsd hasd; do  # a run cut by the timeout is evaluated from its last checkpoint
  G="$OUT/runs/nav2d/$M/paper"
  ls "$G"/*/eval/metrics.json >/dev/null 2>&1 || python -m hasd_jax eval --run "$G" >> "$OUT/train_$M.log" 2>&1
done
tail -n 5 "$OUT"/train_*.log
# bring back only small files: configs, metrics, plots (no checkpoints, no rollouts)
(cd "$OUT" && find runs -name '*.json' -o -name '*.jsonl' -o -name '*.png' | grep -v checkpoints | tar czf results.tgz -T -)
rm -rf "$OUT/runs"
ls -la "$OUT"
