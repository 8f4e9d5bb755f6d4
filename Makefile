# Two entry points on a fresh machine: `make demo` (the main job on the embedded default) and
# `make test`. Both create .venv with Python 3.12 when it is missing and reuse it afterwards.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.orbit-installed
DEMO_OUT ?= outputs/demo
# The project's thread policy (docs/performance.md): OpenMP's idle threads sleep after 1,000 spins,
# so a job sharing the cores with another is not starved by the other's spinning threads.
export GOMP_SPINCOUNT ?= 1000

# Python 3.12 is required (lerobot 0.6 does not install on 3.11). Look on PATH, then in pyenv.
PYTHON312 := $(shell for p in python3.12 $$HOME/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12; do \
	command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1 && { command -v $$p; break; }; done)

.PHONY: venv test test-fast test-durations demo bench appendix lint clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@if [ -z "$(PYTHON312)" ]; then \
		echo "error: Python 3.12 not found. Install it (e.g. 'pyenv install 3.12' or 'apt-get install python3.12 python3.12-venv') and rerun." >&2; \
		exit 1; fi
	@[ -x $(PY) ] || $(PYTHON312) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	@touch $(STAMP)

# The suite runs on one worker a core (at most 4), each test file on one worker, longest file
# first (tests/durations.json), each worker's torch on an equal share of the cores
# (tests/conftest.py); TEST_WORKERS=0 runs it in one process.
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); echo $$(( n < 4 ? n : 4 )))
PYTEST := $(PY) -m pytest -q -p no:cacheprovider --durations=10 -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

test: $(STAMP)
	$(PYTEST) tests

# The fast tier: every test but those marked slow (they start CLIs or train); a few minutes.
test-fast: $(STAMP)
	$(PYTEST) -m "not slow" tests

# A full run that rewrites tests/durations.json, the order make test hands files to workers in.
test-durations: $(STAMP)
	$(PYTEST) --record-durations tests

demo: $(STAMP)
	$(PY) scripts/demo.py --out $(DEMO_OUT)

bench: $(STAMP)
	$(PY) benchmarks/run.py --out outputs/bench

# The paper's appendix axes (Kepler, Lorenz, circular shift, node permutation, Lennard-Jones).
appendix: $(STAMP)
	$(PY) examples/appendix/run_all.py --out outputs/appendix

lint: $(STAMP)
	$(VENV)/bin/ruff check lerobot_orbit lerobot_policy_orbit tests benchmarks scripts examples

clean:
	rm -rf $(VENV) outputs
