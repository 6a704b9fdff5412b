# hasd-jax: every entry point. `make train` and `make test` install what they need first.
PY      ?= python3
VENV    ?= .venv
BIN      = $(VENV)/bin
ENV     ?= nav2d
METHOD  ?= hasd
PRESET  ?= quick
SEEDS   ?= 1
ALPHAS  ?=
STEPS   ?=
OUT     ?= runs
NAME    ?=
TEACHER ?=
RUN     ?=
NAME_EXP ?=
SCALE   ?= quick
comma := ,

TRAIN_ARGS = --env $(ENV) --method $(METHOD) --preset $(PRESET) --seeds $(SEEDS) --out $(OUT) \
	$(if $(ALPHAS),--alphas $(ALPHAS)) $(if $(STEPS),--steps $(STEPS)) $(if $(NAME),--name $(NAME)) \
	$(if $(TEACHER),--teacher $(TEACHER))

.PHONY: install install-test train eval test bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python  ## the package and its runtime dependencies into .venv
	$(BIN)/pip install -q -e .

install-test: $(BIN)/python  ## + test dependencies
	$(BIN)/pip install -q -e ".[test]"

train: install  ## make train ENV=nav2d METHOD=hasd PRESET=quick SEEDS=1 ALPHAS=0.2 STEPS= OUT=runs
	$(BIN)/python -m hasd_jax train $(TRAIN_ARGS)

eval: install  ## make eval RUN=runs/nav2d/hasd/<name>
	@test -n "$(RUN)" || (echo "error: give RUN=<run directory>" >&2; exit 2)
	$(BIN)/python -m hasd_jax eval --run $(RUN)

test: install-test  ## CPU smoke and correctness tests
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

bench: install  ## throughput of the full step vs a bare TQC loop (run it on a GPU)
	$(BIN)/python -m experiments.bench --runs 1,5,25 --steps 2000 --out results/bench/nav2d_$(shell date +%Y%m%d).json

clean:
	rm -rf runs .pytest_cache
