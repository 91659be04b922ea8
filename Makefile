# Two entry points: `make rollout` (the main job) and `make test`. Each creates .venv and
# installs the project into it first; re-running skips installation when pyproject.toml
# has not changed.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: rollout test lint notebooks clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,distributed]'
	touch $(STAMP)

rollout: $(STAMP)
	$(PY) -m mp_planner.rollout

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n 2 --dist worksteal --durations=15

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# the notebooks' committed outputs, executed in full (a few minutes)
notebooks: $(STAMP)
	cd notebooks && ../$(VENV)/bin/jupyter-execute --inplace --timeout=1800 \
		compare_planners.ipynb prediction_quality.ipynb

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
