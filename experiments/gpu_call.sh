#!/usr/bin/env bash
# One GPU call of the device tool: install the carried wheels, then run the stages named in STAGES
# (space separated), each under its own timeout so the call ends inside its 10 minutes and brings
# back only small files (JSON, JSONL, CSV, PNG; no checkpoints, no rollouts) as $OUT/results.tgz.
#
#   STAGES="bench"                         make bench's full list -> $OUT/bench.json
#   STAGES="train"  JOBS="env:method:preset:steps:seeds[:alphas] ..."  training processes (concurrent;
#                   SEQUENTIAL=1: one at a time, wall-clock per job in $OUT/timing.tsv)
#   STAGES="exp"    EXPS="name:scale ..."  experiments (experiments.nav2d), concurrently
set -uo pipefail
OUT=${OUT:-out}; mkdir -p "$OUT"
python -m pip install -q --no-deps --no-index .whl/*.whl 2>&1 | grep -v "Running pip as" | tail -3
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1 PYTHONWARNINGS=ignore
nvidia-smi -L
python -c "import jax, flax, optax, orbax.checkpoint, brax, mujoco; print('jax', jax.__version__, jax.devices())" 2>&1 | grep -v -i warp
START=$(date +%s)
left() { echo $(( ${BUDGET:-560} - ($(date +%s) - START) )); }

for STAGE in ${STAGES:-bench}; do
  case $STAGE in
  bench)
    timeout ${BENCH_TIMEOUT:-300} python -m experiments.bench --runs ${BENCH_RUNS:-1,5,25,125} --steps ${BENCH_STEPS:-1500} \
      ${BENCH_ARGS:-} --out "$OUT/bench.json" 2>&1 | grep -v -i warp ;;
  train)
    # JOBS="env:method:preset:steps:seeds[:alphas]" (alphas comma separated); TRAIN_ARGS go to every job.
    # SEQUENTIAL=1 runs the jobs one after another (for timings: nothing else on the GPU) and records
    # each job's wall-clock (train + eval) in $OUT/timing.tsv.
    N=$(echo ${JOBS} | wc -w); [ -n "${SEQUENTIAL:-}" ] && N=1; FRAC=$(python -c "print(round(0.9/$N, 3))")
    for J in ${JOBS}; do
      IFS=: read -r E M P S SEEDS ALPHAS <<< "$J"
      LOG="$OUT/train_${E}_${M}_${P}.log"
      if [ -n "${SEQUENTIAL:-}" ]; then
        T0=$(date +%s.%N)
        XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - 40 )) python -m hasd_jax train --env $E --method $M \
          --preset $P --steps $S --seeds ${SEEDS:-1} ${ALPHAS:+--alphas $ALPHAS} --out "$OUT/runs" --name $P --no-progress \
          ${TRAIN_ARGS:-} > "$LOG" 2>&1
        echo -e "$E\t$M\t$P\t$S\t${SEEDS:-1}\t${ALPHAS:-}\t$(python -c "import time; print(round(time.time() - $T0, 1))")" >> "$OUT/timing.tsv"
      else
        XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - ${EVAL_RESERVE:-40} )) python -m hasd_jax train --env $E \
          --method $M --preset $P --steps $S --seeds ${SEEDS:-1} ${ALPHAS:+--alphas $ALPHAS} --out "$OUT/runs" --name $P \
          --no-progress ${TRAIN_ARGS:-} > "$LOG" 2>&1 &
      fi
    done
    wait
    for J in ${JOBS}; do  # a run cut by its timeout is evaluated from its last checkpoint
      IFS=: read -r E M P S SEEDS ALPHAS <<< "$J"
      G="$OUT/runs/$E/$M/$P"
      ls "$G"/*/eval/metrics.json >/dev/null 2>&1 || timeout $(( $(left) - 5 )) python -m hasd_jax eval --run "$G" \
        >> "$OUT/train_${E}_${M}_${P}.log" 2>&1
      tail -n 4 "$OUT/train_${E}_${M}_${P}.log"
    done ;;
  exp)
    N=$(echo ${EXPS} | wc -w); FRAC=$(python -c "print(round(0.9/$N, 3))")
    for X in ${EXPS}; do
      IFS=: read -r NAME SCALE SEEDS <<< "$X"
      XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - 10 )) python -m experiments.nav2d $NAME --scale $SCALE \
        ${SEEDS:+--seeds $SEEDS} --runs "$OUT/runs" --results "$OUT/runs/results/$NAME" > "$OUT/exp_$NAME.log" 2>&1 &
    done
    wait
    tail -n 3 "$OUT"/exp_*.log ;;
  esac
done
(cd "$OUT" && find runs -name '*.json' -o -name '*.jsonl' -o -name '*.png' -o -name '*.csv' -o -name '*.txt' -o -name '*.tsv' 2>/dev/null \
  | grep -v checkpoints | tar czf results.tgz -T - 2>/dev/null)
rm -rf "$OUT/runs"
ls -la "$OUT"
