#!/usr/bin/env bash
# One GPU call of the device tool: install the carried wheels, then run the stages named in STAGES
# (space separated), each under its own timeout so the call ends inside its 10 minutes and brings
# back only small files (JSON, JSONL, CSV, PNG; no checkpoints, no rollouts) as $OUT/results.tgz.
#
#   STAGES="bench"  BENCH_ARGS="... | ..."  experiments.bench (make bench's full list by default), once per
#                   '|'-separated argument set, one process each -> $OUT/bench.json, bench_2.json, ...
#   STAGES="rooms"  ROOMS_ARGS="--robots ... | --rooms ..." experiments.bench_rooms (env-steps/s per room x robot),
#                   once per '|'-separated argument set -> $OUT/bench_rooms.json, bench_rooms_2.json, ...
#   STAGES="physics" PHYSICS_ARGS=...       experiments.bench_room_physics (room physics now vs MJX's plain step)
#                   -> $OUT/physics.json
#   STAGES="train"  JOBS="env:method:preset:steps:seeds[:alphas] ..."  training processes (concurrent;
#                   SEQUENTIAL=1: one at a time, wall-clock per job in $OUT/timing.tsv)
#   STAGES="exp"    EXPS="name:scale[:seeds[:steps[:methods]]] ..."  experiments (experiments.nav2d), concurrently
#                   (SEQUENTIAL=1: one after another)
#   STAGES="downstream" DS_ARGS="--scale paper ..." DS_SKILLS="hasd=nav2d_random_start/hasd/paper ..."
#                   experiments.downstream on skill groups under $RUNS -> results/nav2d_downstream/ in results.tgz
set -uo pipefail
OUT=${OUT:-out}; mkdir -p "$OUT"
python -m pip install -q --no-deps --no-index .whl/*.whl 2>&1 | grep -v "Running pip as" | tail -3
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1 PYTHONWARNINGS=ignore
nvidia-smi -L
python -c "import jax, flax, optax, orbax.checkpoint, brax, mujoco; print('jax', jax.__version__, jax.devices())" 2>&1 | grep -v -i warp
START=$(date +%s)
RUNS=${RUNS:-$OUT/runs}; mkdir -p "$RUNS"
# XLA's compile cache lives under runs/ (git-ignored), so a chained call on the warm machine (a resumed run) does
# not compile its programs again.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/runs/jax_cache}
left() { echo $(( ${BUDGET:-560} - ($(date +%s) - START) )); }
capped() { local T=$(left); echo $(( T - 20 < $1 ? T - 20 : $1 )); }  # a stage's timeout: $1, or what the budget leaves
# per_set SETS TIMEOUT NAME MODULE [ARGS...]: `python -m MODULE ARGS <set>` once per '|'-separated set of SETS (one
# empty set if none), each under its capped timeout, -> $OUT/NAME.json, NAME_2.json, ...; stops when the budget is spent.
# A set's leading VAR=value words are that process's environment, e.g. "JAX_DEFAULT_PRNG_IMPL=unsafe_rbg --only paper".
per_set() {
  local SETS_ARG=$1 TO=$2 NAME=$3; shift 3
  local I=0 A T W SUFFIX SETS; IFS='|' read -ra SETS <<< "${SETS_ARG:- }"
  for A in "${SETS[@]}"; do
    I=$((I + 1)); SUFFIX=$([ $I = 1 ] && echo "" || echo "_$I")
    T=$(capped $TO)
    [ $T -gt 10 ] || break
    local ENVS=() ARGS=()
    for W in $A; do if [[ $W =~ ^[A-Z_][A-Z0-9_]*= ]]; then ENVS+=("$W"); else ARGS+=("$W"); fi; done
    echo "== $NAME$SUFFIX: ${ENVS[*]} ${ARGS[*]}"
    timeout $T env "${ENVS[@]}" python -m "$@" "${ARGS[@]}" --out "$OUT/$NAME$SUFFIX.json" 2>&1 | grep -v -i warp
  done
}

for STAGE in ${STAGES:-bench}; do
  case $STAGE in
  bench)
    per_set "${BENCH_ARGS:-}" ${BENCH_TIMEOUT:-300} bench experiments.bench --runs ${BENCH_RUNS:-1,5,25,125} \
      --steps ${BENCH_STEPS:-1500} ;;
  physics)
    T=$(capped ${PHYSICS_TIMEOUT:-200})
    timeout $T python -m experiments.bench_room_physics ${PHYSICS_ARGS:-} --out "$OUT/physics.json" 2>&1 | grep -v -i warp ;;
  rooms)
    per_set "${ROOMS_ARGS:-}" ${ROOMS_TIMEOUT:-300} bench_rooms experiments.bench_rooms ;;
  train)
    # JOBS="env:method:preset:steps:seeds[:alphas]" (alphas comma separated); TRAIN_ARGS go to every job.
    # SEQUENTIAL=1 runs the jobs one after another (for timings: nothing else on the GPU) and records
    # each job's wall-clock (train + eval) in $OUT/timing.tsv.
    # A group that already has checkpoints under $RUNS is resumed (RUNS=runs/gpu, an ignored folder
    # that a warm machine keeps between calls, so chained calls continue one long run).
    NJOBS=$(echo ${JOBS} | wc -w); N=$NJOBS; [ -n "${SEQUENTIAL:-}" ] && N=1
    FRAC=$(python -c "print(round(0.9/$N, 3))"); EFRAC=$(python -c "print(round(0.9/$NJOBS, 3))")  # evals run side by side
    job() {  # the train command of one job: fresh, or --resume of its group
      IFS=: read -r E M P S SEEDS ALPHAS <<< "$1"
      if [ -d "$RUNS/$E/$M/$P/checkpoints" ]; then echo "--resume $RUNS/$E/$M/$P --no-progress"
      else echo "--env $E --method $M --preset $P --steps $S --seeds ${SEEDS:-1} ${ALPHAS:+--alphas $ALPHAS}" \
        "--out $RUNS --name $P --no-progress ${TRAIN_ARGS:-}"; fi
    }
    declare -A CODE
    for J in ${JOBS}; do
      IFS=: read -r E M P S SEEDS ALPHAS <<< "$J"
      LOG="$OUT/train_${E}_${M}_${P}.log"
      if [ -n "${SEQUENTIAL:-}" ]; then
        T0=$(date +%s.%N)
        XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - 40 )) python -m hasd_jax train $(job "$J") >> "$LOG" 2>&1
        CODE[$J]=$?
        echo -e "$E\t$M\t$P\t$S\t${SEEDS:-1}\t${ALPHAS:-}\t$(python -c "import time; print(round(time.time() - $T0, 1))")" >> "$OUT/timing.tsv"
      else
        XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - ${EVAL_RESERVE:-40} )) python -m hasd_jax train \
          $(job "$J") >> "$LOG" 2>&1 &
        CODE[$J]=pid:$!
      fi
    done
    for J in ${JOBS}; do [[ ${CODE[$J]} == pid:* ]] && { wait ${CODE[$J]#pid:}; CODE[$J]=$?; }; done
    # A run cut by its timeout is evaluated from its last checkpoint; the evals run concurrently, since
    # one after another they outlasted stop 16's reserve (Push-Room's second group got none).
    for J in ${JOBS}; do
      IFS=: read -r E M P S SEEDS ALPHAS <<< "$J"
      [ "${CODE[$J]}" = 0 ] || XLA_PYTHON_CLIENT_MEM_FRACTION=$EFRAC timeout $(( $(left) - 5 )) \
        python -m hasd_jax eval --run "$RUNS/$E/$M/$P" >> "$OUT/train_${E}_${M}_${P}.log" 2>&1 &
    done
    wait
    for J in ${JOBS}; do IFS=: read -r E M P S SEEDS ALPHAS <<< "$J"; tail -n 4 "$OUT/train_${E}_${M}_${P}.log"; done ;;
  downstream)
    # experiments.downstream (nav2d_downstream) with DS_ARGS; DS_SKILLS="method=group ..." takes each method's skills
    # from a group under $RUNS (e.g. trained by the train stage before it) -> $RUNS/results/nav2d_downstream.
    # --unfinished-skills: a train job cut by its timeout still gives a table (stop 23 lost a call to a
    # HaSD group 175 steps short); metrics.csv's skill_steps says where each group stopped.
    T=$(capped ${DS_TIMEOUT:-400}); SK=()
    for S in ${DS_SKILLS:-}; do SK+=(--skills "${S%%=*}=$RUNS/${S#*=}"); done
    timeout $T python -m experiments.downstream nav2d_downstream ${DS_ARGS:-} "${SK[@]}" --unfinished-skills --runs "$RUNS" \
      --results "$RUNS/results/nav2d_downstream" > "$OUT/downstream.log" 2>&1
    tail -n 8 "$OUT/downstream.log" ;;
  exp)
    # EXPS="name:scale[:seeds[:steps[:methods]]] ..." (methods comma separated: nav2d_skill_sets / nav2d_pareto),
    # concurrently, or with SEQUENTIAL=1 one after another (experiments of one scale share groups: a later one
    # reuses what an earlier one trained, and a group cut by the budget is resumed by the next call on a warm
    # machine). Each writes $RUNS/results/<name>[_<methods>]; its groups' eval/*.json come back in results.tgz, from
    # which `--stored-evals` rebuilds the tables here.
    N=$(echo ${EXPS} | wc -w); [ -n "${SEQUENTIAL:-}" ] && N=1; FRAC=$(python -c "print(round(0.9/$N, 3))")
    for X in ${EXPS}; do
      IFS=: read -r NAME SCALE SEEDS STEPS METHODS <<< "$X"
      R="$RUNS/results/$NAME${METHODS:+_${METHODS//,/-}}"
      CMD=(python -m experiments.nav2d $NAME --scale $SCALE ${SEEDS:+--seeds $SEEDS} ${STEPS:+--steps $STEPS}
           ${METHODS:+--methods $METHODS} --runs "$RUNS" --results "$R")
      echo "== ${CMD[*]}"
      run_exp() { XLA_PYTHON_CLIENT_MEM_FRACTION=$FRAC timeout $(( $(left) - 10 )) "${CMD[@]}" >> "$OUT/exp_$NAME.log" 2>&1; }
      if [ -n "${SEQUENTIAL:-}" ]; then
        T0=$(date +%s); run_exp; echo "exit $? after $(( $(date +%s) - T0 )) s"
      else
        run_exp &
      fi
    done
    wait
    tail -n 3 "$OUT"/exp_*.log ;;
  esac
done
(cd "$RUNS" && find . -name '*.json' -o -name '*.jsonl' -o -name '*.png' -o -name '*.csv' -o -name '*.txt' 2>/dev/null \
  | grep -v checkpoints | tar czf "$OUT/results.tgz" -T - 2>/dev/null)
rm -rf "$OUT/runs"  # checkpoints never come back; RUNS outside $OUT stays for the next call
ls -la "$OUT"
