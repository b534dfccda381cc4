# Everything installs from this repo's own files into .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
ENGINE_STAMP := $(VENV)/.engine-stamp
STAMP := $(VENV)/.installed-stamp
ARGS ?=
# MuJoCo renders headless through Mesa's software EGL.
export MUJOCO_GL ?= egl

.PHONY: install install-engine run signals search bench bench-robot test test-slow lint check-install format clean

# The engine alone (what `make run` needs): jax, numpy, pandas, matplotlib, hydra, ...
$(ENGINE_STAMP): pyproject.toml
	@echo "==> installing the engine into $(VENV) (jax, numpy, pandas, matplotlib, hydra; once)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	touch $(ENGINE_STAMP)

# Everything: the robot side (MuJoCo, OpenCV), the launchers, the search, the test tools
$(STAMP): $(ENGINE_STAMP)
	@echo "==> installing the dev extra into $(VENV) (MuJoCo, OpenCV, Optuna, pytest, ruff, mypy; once)"
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install-engine: $(ENGINE_STAMP)

install: $(STAMP)

run: install-engine  ## the default Fig. 5 job: 3 methods x 500 seeds x 2000 steps
	$(BIN)/jaxcur-fig5 $(ARGS)

signals: install  ## every signal of SPEC §5 side by side: 8 methods x 500 seeds x 2000 steps
	$(BIN)/jaxcur-fig5 --config-name signals $(ARGS)

search: install  ## Optuna search over alpha, gamma and mu for curiosity: 20 trials (configs/search.yaml)
	$(BIN)/jaxcur-fig5 --config-name search -m $(ARGS)

bench: install  ## throughput of the engine, printed as a table and a JSON line
	$(BIN)/jaxcur-bench $(ARGS)

bench-robot: install  ## host compute per frame and per interaction, and the sim's wall time per interaction: the ideal arm, the Katana, the SO-101
	$(BIN)/jaxcur-perception-eval
	$(BIN)/jaxcur-play interactions=50 video=false progress=false
	$(BIN)/jaxcur-play robot.arm=katana interactions=20 video=false progress=false
	$(BIN)/jaxcur-play robot.arm=so101 interactions=20 video=false progress=false

# pytest-xdist: one worker per core, each test file on one worker (its module fixtures run once)
XDIST ?= -n auto --dist loadfile

test: install  ## the fast suite (heavy cases are marked slow)
	$(BIN)/python -m pytest -q $(XDIST) $(ARGS)

test-slow: install  ## only the heavy cases
	$(BIN)/python -m pytest -q $(XDIST) -m slow $(ARGS)

lint: install  ## ruff (lint + format), the layers' import contract, mypy (settings in pyproject.toml)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports
	$(BIN)/mypy

# `pip install .` (the engine alone: no robot extra) into a fresh venv, then the main job
# from another directory: the configs ship inside the package and the console scripts work.
CHECK_DIR ?= /tmp/jaxcur-install-check
check-install:
	rm -rf $(CHECK_DIR) && mkdir -p $(CHECK_DIR)/elsewhere
	$(PYTHON) -m venv $(CHECK_DIR)/venv
	$(CHECK_DIR)/venv/bin/python -m pip install --quiet --upgrade pip
	rm -rf build && $(CHECK_DIR)/venv/bin/python -m pip install --quiet . && rm -rf build
	! $(CHECK_DIR)/venv/bin/python -c "import mujoco" 2>/dev/null  # the engine has no MuJoCo
	cd $(CHECK_DIR)/elsewhere && ../venv/bin/jaxcur-fig5 seeds=10 steps=50 progress=false \
		hydra.run.dir=$(CHECK_DIR)/elsewhere/run
	test -f $(CHECK_DIR)/elsewhere/run/DONE.json
	rm -rf $(CHECK_DIR)

format: install
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
