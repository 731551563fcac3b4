# Two entry points (see README): `make demo` runs the main job, `make test` the tests.
# Both create .venv on first use: Python 3.12 where pyenv has it (faster JAX, no CPU
# deadlock, see docs), else the first python3 >= 3.11 on PATH.
PY ?= $(shell for p in $$HOME/.pyenv/versions/3.12*/bin/python3 python3.12 python3.11 python3; do \
        command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' && { echo $$p; break; }; done)
VENV := .venv
STAMP := $(VENV)/.installed
export PYTHONUNBUFFERED := 1
export JAX_PLATFORMS ?= cpu
export PJRT_NPROC ?= 8

# Tests run on 2 processes (pytest-xdist; `make test XDIST=` runs them in one). Tests that share a trained
# fixture or compiled program carry an xdist_group, so it is built once (tests/conftest.py).
XDIST ?= -n 2 --dist loadgroup

.PHONY: demo test test-fast lint bench clean interop

$(STAMP): pyproject.toml
	@test -n "$(PY)" || { echo "need Python >= 3.11"; exit 1; }
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q -e ".[dev]"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/python -m eval pipeline $(ARGS)

# The full tier (CI, .ci/run): lint, then every test.
test: lint
	$(VENV)/bin/python -m pytest $(XDIST) --durations=15 $(ARGS)

# The fast tier, for every change: lint, then all but the tests marked slow (MJX compiles, training).
test-fast: lint
	$(VENV)/bin/python -m pytest $(XDIST) -m "not slow" --durations=15 $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(VENV)/bin/python -m eval.bench scenes $(ARGS)

# Our robomimic / LeRobot exports of a real thesis set through the peers' own tools, in a venv of their own
# (robomimic 0.3.0, lerobot 0.7.1, CUDA torch from PyPI; 6.5 GB, ~5 min to install): results/interop.json.
interop: $(STAMP)
	@test -f .venv-interop/.installed || { $(PY) -m venv .venv-interop && \
	  .venv-interop/bin/python -m pip install -q "robomimic==0.3.0" "lerobot[dataset]==0.7.1" && \
	  touch .venv-interop/.installed; }
	.venv-interop/bin/python benchmarks/interop.py --project-python $(VENV)/bin/python $(ARGS)

clean:
	rm -rf $(VENV) outputs .pytest_cache
