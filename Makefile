# Two commands set up a fresh machine: `make reproduce` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= results

.PHONY: install install-rl test test-slow reproduce lint bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)

# The optional reinforcement-learning extra (stable-baselines3 and a CPU torch) for
# examples/train_ppo.py; `make test` neither needs nor installs it.
install-rl: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,rl]'

# The default suite (a few minutes on 2 cores, one pytest worker per core); the many-seed
# statistical checks are marked slow and run by `make test-slow` (CI runs both).
test: $(STAMP)
	$(PY) -m pytest -m "not slow" -n auto --durations=12

test-slow: $(STAMP)
	$(PY) -m pytest -m slow -n auto

reproduce: $(STAMP)
	$(VENV)/bin/leftturn reproduce --out $(OUT)

# The stack's cost as ratios measured in one run, appended to benchmarks/history.csv.
bench: $(STAMP)
	$(VENV)/bin/leftturn bench --history benchmarks/history.csv

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
