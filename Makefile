# The Makefile is the interface: every target is a thin call of the `patrol` CLI.
# `make run` and `make test` install what they need into .venv first.
PY       ?= python3.11
VENV     ?= .venv
BIN      := $(VENV)/bin
PATROL   := $(BIN)/patrol
SCENARIO ?= synthetic
ALGO     ?= greedy
SEEDS    ?= 0
RUNS_DIR ?= runs
STAMP    := $(VENV)/.installed

.PHONY: setup run test test-slow smoke lint deadcode type format bench nets sim ingest risk explore \
	forecast forecast-train nets-report nets-download clean train evaluate sweep report browser

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(PATROL) demo run --scenario $(SCENARIO) --runs-dir $(RUNS_DIR) --seed $(firstword $(SEEDS))

test: $(STAMP) browser
	$(BIN)/python -m pytest -m "not slow" -q

test-slow: $(STAMP) browser
	$(BIN)/python -m pytest -m slow -q

# The report pages' browser tests drive Debian's chromium (docs/report.md): installed here
# where missing and this user is root; otherwise those tests skip and say why.
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
		&& apt-get update -q && apt-get install -y -q chromium; } \
		|| echo "chromium not installed: the browser tests will skip (apt-get install chromium as root)"

# Every experiment folder under RUNS_DIR/experiments/ on one offline page (docs/report.md).
report: $(STAMP)
	$(PATROL) experiments report --runs-dir $(RUNS_DIR)

smoke: $(STAMP)
	$(BIN)/python -m pytest -m "realdata and not slow" -q

lint: $(STAMP) deadcode
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Dead code (vulture); tools/vulture_whitelist.py names what it cannot see being used, and why.
PACKAGES := patrol_io patrol_sim agents forecasting experiments sumo_nets
deadcode: $(STAMP)
	$(BIN)/vulture $(PACKAGES) tools/vulture_whitelist.py --min-confidence 60

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

type: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(PATROL) bench run --runs-dir $(RUNS_DIR)

# Raw crime files -> incidents.parquet (docs/incidents.md). CITY=dc|seattle, INPUT=files or dirs.
CITY  ?= dc
INPUT ?= $(or $(PATROL_DATA_DIR),../shared/data)/$(CITY)/crime
ingest: $(STAMP)
	$(PATROL) data ingest --city $(CITY) --input $(INPUT) --out $(RUNS_DIR)/data/$(CITY)/incidents.parquet

nets: $(STAMP)
	$(PATROL) nets build --scenario $(SCENARIO)

# Baseline policies (ALGO=random|greedy|idleness|fixed-loop) through seeded shifts.
EPISODES ?= 5
sim: $(STAMP)
	$(PATROL) sim run --scenario $(SCENARIO) --policy $(ALGO) --episodes $(EPISODES) --seed $(firstword $(SEEDS)) --runs-dir $(RUNS_DIR)

# Patrol agents (docs/agents.md): ALGO=dqn|ddqn|ppo|a2c; SHIFTS= the budget in shifts.
SHIFTS ?= 100
train: $(STAMP)
	$(PATROL) agents train --algo $(ALGO) --scenario $(SCENARIO) --seed $(firstword $(SEEDS)) --shifts $(SHIFTS) --runs-dir $(RUNS_DIR)

# Heuristics and checkpoints on one paired set of held-out shifts (POLICY= names or run folders).
POLICY ?= risk-tour idleness greedy fixed-loop random
WORKERS ?= 1
EVAL_EPISODES ?= 20
evaluate: $(STAMP)
	$(PATROL) agents evaluate --policy $(POLICY) --scenario $(SCENARIO) --episodes $(EVAL_EPISODES) --seed $(firstword $(SEEDS)) --workers $(WORKERS) --runs-dir $(RUNS_DIR)

# The whole result table (docs/agents.md, "Sweeps"): ALGOS x SEEDS training runs of SHIFTS shifts,
# each evaluated with the heuristics on one set of EVAL_EPISODES held-out shifts, then the table.
# SEEDS= the number of seeds here; JOBS= units at a time; RAY=local (a local Ray instance) or an address.
ALGOS ?= dqn ddqn ppo a2c
JOBS  ?= 1
RAY   ?=
sweep: SEEDS = 5
sweep: $(STAMP)
	$(PATROL) agents sweep --scenario $(SCENARIO) --algo $(ALGOS) --seeds $(SEEDS) --shifts $(SHIFTS) --episodes $(EVAL_EPISODES) --jobs $(JOBS) --runs-dir $(RUNS_DIR) $(if $(filter local,$(RAY)),--ray,$(if $(RAY),--ray $(RAY)))

# The study's experiments (docs/experiments.md): experiments/configs/<name>.yaml into
# RUNS_DIR/experiments/<name>/; BUDGET=quick|medium|paper; JOBS and RAY as for sweep. A rerun finishes
# what a stopped one left. paper-quick: every experiment at the quick budget (synthetic city).
BUDGET      ?= quick
EXPERIMENTS := dqn-vs-ddqn ddqn-vs-ppo baselines cross-city noise fairness forecast-to-patrol transfer-targets agents-ablations
RAY_FLAG     = $(if $(filter local,$(RAY)),--ray,$(if $(RAY),--ray $(RAY)))
.PHONY: experiments-list paper-quick paper real-cities $(EXPERIMENTS)
$(EXPERIMENTS): $(STAMP)
	$(PATROL) experiments run $@ --budget $(BUDGET) --jobs $(JOBS) --runs-dir $(RUNS_DIR) $(RAY_FLAG)

experiments-list: $(STAMP)
	$(PATROL) experiments list --budget $(BUDGET) --runs-dir $(RUNS_DIR)

build/scenarios/synthetic/scenario.yaml: $(STAMP)
	$(PATROL) nets build --scenario synthetic

paper-quick: build/scenarios/synthetic/scenario.yaml
	for e in $(EXPERIMENTS); do $(PATROL) experiments run $$e --budget quick --jobs 2 --runs-dir $(RUNS_DIR) $(RAY_FLAG) || exit 1; done
	$(PATROL) experiments report --runs-dir $(RUNS_DIR)

# The two real cities from the shared data to what the medium and paper budgets run on:
# network, incidents (RUNS_DIR/data/<city>/), risk fitted on the years before the scenario's
# window, and the EVENING shift's traffic recording for replay (docs/experiments.md).
DATA ?= $(or $(PATROL_DATA_DIR),../shared/data)
real-cities: $(STAMP)
	$(PATROL) nets build --scenario seattle-downtown
	$(PATROL) data ingest --city seattle --input $(DATA)/seattle/crime --out $(RUNS_DIR)/data/seattle/incidents.parquet
	$(PATROL) data risk --scenario-dir build/scenarios/seattle-downtown --incidents $(RUNS_DIR)/data/seattle/incidents.parquet --fit-start 2018-01-01 --fit-end 2020-12-31
	$(PATROL) nets traffic --scenario seattle-downtown --shift EVENING
	$(PATROL) nets build --scenario dc-downtown
	$(PATROL) data ingest --city dc --input $(DATA)/dc/crime --out $(RUNS_DIR)/data/dc/incidents.parquet
	$(PATROL) data risk --scenario-dir build/scenarios/dc-downtown --incidents $(RUNS_DIR)/data/dc/incidents.parquet --fit-start 2024-01-01 --fit-end 2024-09-30
	$(PATROL) nets traffic --scenario dc-downtown --shift EVENING

paper: $(STAMP)
	for e in $(EXPERIMENTS); do $(PATROL) experiments run $$e --budget paper --jobs $(JOBS) --runs-dir $(RUNS_DIR) $(RAY_FLAG) || exit 1; done

# Incidents -> risk tables of a built scenario (docs/risk.md); FIT_* are inclusive local dates.
INCIDENTS ?= $(RUNS_DIR)/data/$(CITY)/incidents.parquet
FIT_START ?= 2024-01-01
FIT_END   ?= 2024-09-30
risk: $(STAMP)
	$(PATROL) data risk --scenario-dir build/scenarios/$(SCENARIO) --incidents $(INCIDENTS) --fit-start $(FIT_START) --fit-end $(FIT_END)

explore: $(STAMP)
	$(PATROL) data explore --city $(CITY) --out $(RUNS_DIR)/explore/$(CITY)

# Forecasting (docs/forecasting.md): ST-GCN training and the leaderboard of every model, on
# INCIDENTS (the parquet of `make ingest`, or raw files) with the split TRAIN_START / TEST_START / TEST_END.
ifeq ($(CITY),seattle)
TRAIN_START ?= 2012-01-01
TEST_START  ?= 2021-01-01
TEST_END    ?= 2022-01-01
else
TRAIN_START ?= 2024-01-01
TEST_START  ?= 2024-10-01
TEST_END    ?= 2025-01-01
endif
SPLIT := --fit-start $(TRAIN_START) --test-start $(TEST_START) --test-end $(TEST_END)
forecast: $(STAMP)
	$(PATROL) forecast evaluate --city $(CITY) --incidents $(INCIDENTS) $(SPLIT) --runs-dir $(RUNS_DIR) --seed $(firstword $(SEEDS))

forecast-train: $(STAMP)
	$(PATROL) forecast train --city $(CITY) --incidents $(INCIDENTS) $(SPLIT) --runs-dir $(RUNS_DIR) --seed $(firstword $(SEEDS))

clean:
	rm -rf build $(RUNS_DIR)

# Real-city networks (docs/networks.md): report + PNG of a built scenario; OSM download.
nets-report: $(STAMP)
	$(PATROL) nets report --scenario $(SCENARIO) --runs-dir $(RUNS_DIR)

nets-download: $(STAMP)
	$(PATROL) nets download --bbox=$(BBOX) --out $(OUT)
