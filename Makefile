# hasd-jax: every entry point. `make train` and `make test` install what they need first (once: a stamp in
# .venv/ is remade only when pyproject.toml changes).
PY      ?= python3
VENV    ?= .venv
CUDA_VENV ?= .venv-cuda
BIN      = $(VENV)/bin
ENV     ?= nav2d
METHOD  ?= hasd
PRESET  ?= quick
SEEDS   ?= 1
ALPHAS  ?=
BUDGETS ?=
STEPS   ?=
OUT     ?= runs
NAME    ?=
TEACHER ?=
DEVICES ?=
RUN     ?=
SCALE   ?= quick
PORT    ?=
ANNOTATOR ?=
LABELS  ?=
MODEL   ?=
EPOCHS  ?=
ROBOTS  ?=
METHODS ?=
STORED  ?=
LOGGER  ?=
SWEEP   ?=
RESUME  ?=
FORMAT  ?=
PICK    ?=
SKILLS  ?=
STAMP    = $(VENV)/.installed
comma := ,

TRAIN_ARGS = --env $(ENV) --method $(METHOD) --preset $(PRESET) --seeds $(SEEDS) --out $(OUT) \
	$(if $(ALPHAS),--alphas $(ALPHAS)) $(if $(BUDGETS),--budgets $(BUDGETS)) $(if $(STEPS),--steps $(STEPS)) \
	$(if $(NAME),--name $(NAME)) \
	$(if $(TEACHER),--teacher $(TEACHER)) $(if $(DEVICES),--devices $(DEVICES)) $(if $(LOGGER),--logger $(LOGGER)) \
	$(if $(SWEEP),--sweep $(SWEEP))

.PHONY: install install-test install-tensorboard browser train eval alpha render tensorboard test bench bench-brax-sac bench-sharding bench-rooms profile install-cuda-aot gpu-kernels experiment report label reward-model clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(STAMP)  ## the package and its runtime dependencies into .venv

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e .
	touch $@

install-test: $(STAMP)-test browser  ## + test dependencies

$(STAMP)-test: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e ".[test]"
	touch $(STAMP) $@

install-tensorboard: $(STAMP)-tensorboard  ## + TensorBoard (the tensorboard extra)

$(STAMP)-tensorboard: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e ".[tensorboard]"
	touch $(STAMP) $@

browser:  ## Debian's chromium for the labeling page's browser test (Playwright drives it; nothing is downloaded)
	@command -v chromium >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

train: install  ## make train ENV=nav2d METHOD=hasd PRESET=quick SEEDS=1 ALPHAS=0.2 BUDGETS= STEPS= OUT=runs DEVICES= (-1: all GPUs) SWEEP="sac.critic_lr=1e-3,3e-4"; RESUME=<group> continues one
	$(if $(RESUME),$(BIN)/python -m hasd_jax train --resume $(RESUME) $(if $(DEVICES),--devices $(DEVICES)) $(if $(LOGGER),--logger $(LOGGER)),$(BIN)/python -m hasd_jax train $(TRAIN_ARGS))

eval: install  ## make eval RUN=runs/nav2d/hasd/<name>
	@test -n "$(RUN)" || (echo "error: give RUN=<run directory>" >&2; exit 2)
	$(BIN)/python -m hasd_jax eval --run $(RUN)

alpha: install  ## make alpha RUN=runs/nav2d/ahasd/<name> [ALPHAS=0,0.05,...,1 PICK="max coverage s.t. hazard_rate <= 0.01"|knee]
	@test -n "$(RUN)" || (echo "error: give RUN=<alpha-HaSD run directory>" >&2; exit 2)
	$(BIN)/python -m hasd_jax alpha --run $(RUN) $(if $(ALPHAS),--alphas $(ALPHAS)) $(if $(PICK),--pick "$(PICK)")

render: install  ## make render RUN=<group> [SKILLS=4] [FORMAT=png|mp4|gif]: a room's MuJoCo frames per skill -> <run>/plots/frames.png, or skill videos (rooms, Nav2D) -> <run>/plots/skills.<fmt>
	@test -n "$(RUN)" || (echo "error: give RUN=<run directory>" >&2; exit 2)
	$(if $(filter mp4 gif,$(FORMAT)),$(BIN)/pip install -q -e ".[video]")
	$(BIN)/python -m hasd_jax render --run $(RUN) $(if $(SKILLS),--skills $(SKILLS)) $(if $(FORMAT),--format $(FORMAT))

tensorboard: install-tensorboard  ## make tensorboard RUN=runs/nav2d/hasd/<name> [PORT=6006]: TensorBoard on localhost over the group's tb/ folders
	@test -n "$(RUN)" || (echo "error: give RUN=<run directory>" >&2; exit 2)
	@test -d "$(RUN)" || (echo "error: no run directory at $(RUN)" >&2; exit 2)
	$(BIN)/tensorboard --logdir $(RUN) --host localhost $(if $(PORT),--port $(PORT))

test: install-test  ## CPU smoke and correctness tests
	CI=$${CI:-1} $(BIN)/python -m pytest -q -n 2 --dist loadfile tests

bench: install  ## bare-TQC ceiling, full step at 1/5/25/125 runs, fast preset, Hazard-Room Point 1/256 envs (GPU)
	$(BIN)/python -m benchmarks.bench --out results/bench/bench_$(shell date +%Y%m%d).json

bench-brax-sac: install  ## brax's own SAC beside our full HaSD step and bare TQC on Nav2D, 1 and 16 envs, UTD 4, batch 256 (GPU)
	$(BIN)/python -m benchmarks.bench_brax_sac --out results/bench/brax_sac_$(shell date +%Y%m%d).json

bench-sharding: install  ## runs/s of the Nav2D alpha grid sharded over 1..all local GPUs (docs/multi_gpu.md)
	$(BIN)/python -m benchmarks.bench_sharding --out results/bench/sharding_nav2d_$(shell date +%Y%m%d).json

bench-rooms: install  ## env-steps/s of every room x robot at 1 and 256 envs (run it on a GPU)
	$(BIN)/python -m benchmarks.bench_rooms --compile-workers 8 --out results/bench/rooms_$(shell date +%Y%m%d).json

profile: install  ## make profile [ENV=nav2d METHOD=hasd PRESET=paper SEEDS=1 (runs)]: device time per scope of the step vs bare TQC (GPU)
	$(BIN)/python -m benchmarks.profile_step --env $(ENV) --method $(METHOD) --preset $(if $(filter command line,$(origin PRESET)),$(PRESET),paper) \
		--runs $(SEEDS) --out results/bench/profile_$(ENV)_$(shell date +%Y%m%d).json

install-cuda-aot: install  ## JAX's CUDA plugin (this JAX's version) in .venv-cuda, about 6 GB: compile for a GPU with none attached
	test -x $(CUDA_VENV)/bin/python || $(PY) -m venv $(CUDA_VENV)
	$(CUDA_VENV)/bin/pip install -q -e . "jax[cuda12]==$$($(BIN)/python -c 'import jax; print(jax.__version__)')"

gpu-kernels: install-cuda-aot  ## make gpu-kernels [ENV=nav2d METHOD=hasd PRESET=paper SEEDS=1]: GPU kernel launches and memory traffic per step vs bare TQC, no GPU needed
	$(CUDA_VENV)/bin/python -m benchmarks.gpu_kernels --env $(ENV) --method $(METHOD) --runs $(SEEDS) \
		--preset $(if $(filter command line,$(origin PRESET)),$(PRESET),paper) --out results/bench/gpu_kernels_$(ENV)_$(shell date +%Y%m%d).json

experiment: install  ## make experiment NAME=nav2d_alpha SCALE=smoke|quick|fast|paper [STEPS=] [SEEDS=] [ROBOTS=] [BUDGETS=] [METHODS=] [STORED=1] -> results/<NAME>/<SCALE>/
	@test -n "$(NAME)" || (echo "error: give NAME=<experiment>" >&2; exit 2)
	$(BIN)/python -m experiments $(NAME) --scale $(SCALE) $(if $(STEPS),--steps $(STEPS)) $(if $(filter command line,$(origin SEEDS)),--seeds $(SEEDS)) \
		$(if $(ROBOTS),--robots $(ROBOTS)) $(if $(BUDGETS),--budgets $(BUDGETS)) $(if $(METHODS),--methods $(METHODS)) \
		$(if $(STORED),--stored-evals)

report: install  ## docs/results.md and docs/performance.md from the committed results/*/*/ (manifest.json, CSV, JSON, figures); rerun after adding a result
	$(BIN)/python -m experiments report

label: install  ## make label RUN=runs/nav2d/hasd/<name>/<run> [PORT=8765 ANNOTATOR=me]
	@test -n "$(RUN)" || (echo "error: give RUN=<run directory>" >&2; exit 2)
	$(BIN)/python -m hasd_jax.labeling serve --run $(RUN) $(if $(PORT),--port $(PORT)) $(if $(ANNOTATOR),--annotator "$(ANNOTATOR)")

reward-model: install  ## make reward-model LABELS=<run>/labeling/labels.sqlite [MODEL=... EPOCHS=10000]
	@test -n "$(LABELS)" || (echo "error: give LABELS=<labels.sqlite|.jsonl|.csv>" >&2; exit 2)
	$(BIN)/python -m hasd_jax.labeling train --labels $(LABELS) --out $(or $(MODEL),$(dir $(LABELS))reward.npz) $(if $(EPOCHS),--epochs $(EPOCHS))

clean:
	rm -rf runs .pytest_cache
