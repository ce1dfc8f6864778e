# aiml — set-up, tests, benchmarks. Every target installs what it needs into .venv first.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install quickstart test browser test-slow lint bench example results planar-auto extensions sim-arm-data sim-arm-study sim-arm-results sim-arm-thesis-results planar-tables sim-arm-tables batch-bench clean

install: $(STAMP)

# torch is pinned to the CPU build that lies on this machine's disk (a bare `torch` pulls GBs of CUDA).
$(STAMP): pyproject.toml plugins/aiml-std/pyproject.toml plugins/aiml-robot/pyproject.toml examples/aiml-example-plugin/pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]' -e plugins/aiml-std -e plugins/aiml-robot -e examples/aiml-example-plugin
	touch $(STAMP)

# The README's first command: install, explore the planar arm, evaluate the newest run.
quickstart: install
	$(BIN)/aiml explore --plant planar-arm --budget 150
	$(BIN)/aiml evaluate --targets grid137

# The README's second command: the default test suite (slow tests excluded). Headless Chromium (Debian's
# `chromium`) renders the report page in one test; without it that test is skipped with a message.
# pytest-xdist runs it on TEST_WORKERS processes with one torch thread each (--dist loadgroup keeps a
# module with an expensive module-scoped fixture on one worker): 434 s instead of 739 s serially on
# this 2-core machine. TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= 2
test: install
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup \
		tests plugins/aiml-std/tests plugins/aiml-robot/tests examples/aiml-example-plugin/tests

# Optional: headless Chromium (Debian's `chromium`) for the one test that renders the report page;
# without it that test is skipped with a message. `make test` never installs system packages.
browser:
	@command -v chromium >/dev/null 2>&1 || apt-get install -y -q chromium \
		|| (apt-get update -q && apt-get install -y -q chromium)

test-slow: install
	$(BIN)/python -m pytest -q -m slow tests plugins/aiml-std/tests

# ruff (lint and format) over everything, mypy --strict over the core (config in pyproject.toml).
lint: install
	$(BIN)/ruff check aiml plugins examples tests bench
	$(BIN)/ruff format --check aiml plugins examples tests bench
	$(BIN)/mypy aiml

# Learner per iteration, 300-point planar run, sim-arm equilibria; then reachable-forward (25^6) on the
# 1200-point sim-arm run of `make sim-arm-results` when it exists.
SIM_ARM_RUN := docs/results/runs/sim-arm-auto-1200-s0.h5
bench: install
	$(BIN)/python bench/run.py --out bench/results.json
	@if [ -f $(SIM_ARM_RUN) ]; then $(BIN)/python bench/reachable_forward.py $(SIM_ARM_RUN); \
	else echo "no $(SIM_ARM_RUN): run 'make sim-arm-results' for the reachable-forward bench"; fi

results: install
	$(BIN)/python bench/planar_results.py --out docs/results

# planar-arm with the automatic defaults, 3 seeds x 600 points, and with 5 mm outcome noise (issue 8; ~40 min).
planar-auto: install
	bash bench/planar_auto.sh

# The thesis's extensions (issue 10): GP classifier vs X_c, hybrid control, co-contraction (~90 min).
extensions: install
	bash bench/extensions.sh

# Regenerate sim-arm's shipped true reachable set (about 26 minutes on 2 cores).
sim-arm-data: install
	$(BIN)/python -m aiml_std.plants.sim_arm.reachable_set --samples 9000 --rounds 3
	$(BIN)/python bench/sim_arm_figures.py --out docs/figures/sim_arm_reachable.png

# The length-scale study of docs/sim-arm.md (300 points per setting).
sim-arm-study: install
	$(BIN)/python bench/sim_arm_lengthscale.py --out docs/results/sim_arm_lengthscale.json

# The thesis's sim-arm experiment over 5 seeds with the automatic defaults (1200 points each; about 80 min
# on 2 cores, resumable: rerun to continue), its summary and the reachable-forward bench (docs/results.md).
sim-arm-results: install
	bash bench/sim_arm_seeds.sh 0 1 2 3 4
	$(BIN)/python bench/reachable_forward.py $(SIM_ARM_RUN)

# The same with the thesis's hand-tuned settings (examples/sim-arm-thesis.toml), and the report of seed 0.
sim-arm-thesis-results: install
	CONFIG=examples/sim-arm-thesis.toml TAG=sim-arm-1200 bash bench/sim_arm_seeds.sh 0 1 2 3 4
	$(BIN)/aiml report docs/results/runs/sim-arm-1200-s0.h5 --out docs/results/sim-arm-1200-report

# The thesis's tables 6.1, 6.2 and the 6.8 ablations as sweeps (issue 11; resumable: rerun to continue).
# planar-arm: 15 variants x 5 seeds x 600 points, about 5 h of one core. sim-arm: x 1200 points, about a day.
planar-tables: install
	$(BIN)/aiml sweep examples/planar-tables.toml
	$(BIN)/python bench/tables.py sweeps/planar-tables --out docs/results/planar-tables.json

sim-arm-tables: install
	$(BIN)/aiml sweep examples/sim-arm-tables.toml
	$(BIN)/python bench/tables.py sweeps/sim-arm-tables --out docs/results/sim-arm-tables.json

# Batch exploration on sim-arm, q = 1, 2, 4, 8 x 3 seeds, one run at a time (about 40 min of one core).
batch-bench: install
	$(BIN)/aiml sweep examples/sim-arm-batch.toml --workers 1
	$(BIN)/python bench/batch_compare.py sweeps/sim-arm-batch --out docs/results/sim-arm-batch

clean:
	rm -rf $(VENV) runs .pytest_cache
