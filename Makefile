# Set-up and the three jobs. Each target creates .venv when it is missing and installs what
# it needs; torch is pinned to the CPU build that lies on the project's machines, installed
# before the package so that stable-baselines3 does not pull a multi-GB CUDA build.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
TORCH  := torch==2.13.0
PIP    := $(BIN)/python -m pip --disable-pip-version-check -q

# What `make install` puts in .venv: everything the README uses but the benchmark's peers.
EXTRAS := render,train,test
# What `make test` adds: the optional fronts (RLlib, TorchRL, BenchMARL) and the video recorder,
# so that their tests run (ESCORT_ENV_REQUIRE_EXTRAS=1 makes a missing one a failure, not a skip).
TEST_EXTRAS := $(EXTRAS),video,harness

.PHONY: install demo test lint format bench fuzz clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.torch: | $(BIN)/python
	$(PIP) install "$(TORCH)"
	touch $@

# torch is named again so that no extra's requirement (torchvision, via BenchMARL) moves it
$(VENV)/.installed-%: pyproject.toml $(VENV)/.torch
	$(PIP) install -e ".[$*]" "$(TORCH)"
	touch $@

install: $(VENV)/.installed-$(EXTRAS)
	@echo "installed into $(VENV); activate it with:  . $(VENV)/bin/activate  (then: escort-env --help)"

demo: install
	$(BIN)/escort-env demo

# Style first (ruff, settings in pyproject.toml), then the suite on every core (pytest-xdist),
# one BLAS thread per worker.
test: lint $(VENV)/.installed-$(TEST_EXTRAS)
	ESCORT_ENV_REQUIRE_EXTRAS=1 OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MPLBACKEND=Agg \
		$(BIN)/python -m pytest -q -n auto

lint: install
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

format: install
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# 10⁶ steps of random and extreme configurations, drawn scenario files and reward weights, and
# actions, one process per core (tests/adversarial.py; ~35 min on 2 cores)
fuzz: install
	$(BIN)/python -m tests.adversarial --steps 1000000

bench: $(VENV)/.installed-bench
	$(BIN)/escort-env bench --json benchmarks/results/bench.json

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
