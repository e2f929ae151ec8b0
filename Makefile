# Two entry points for a fresh machine with Python 3.11 and make: `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run scenario test lint bench capsules clean

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# The browser app on the default robot: open the address it prints.
run: $(STAMP)
	$(BIN)/orbit-teleop serve

# A scenario headless: make scenario SCENARIO=scenarios/g1_pitch_90.toml
SCENARIO ?= scenarios/g1_yaw_90.toml
scenario: $(STAMP)
	$(BIN)/orbit-teleop run $(SCENARIO) --out runs/$(basename $(notdir $(SCENARIO)))

test: $(STAMP)
	$(BIN)/ruff check app tests
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/orbit-teleop bench
	$(BIN)/orbit-teleop bench --loop
	$(BIN)/orbit-teleop bench --dynamics

# Refit the capsule model of a robot: make capsules ROBOT=g1 (review the diff, then commit it).
ROBOT ?= g1
capsules: $(STAMP)
	$(BIN)/orbit-teleop capsules $(ROBOT)

clean:
	rm -rf $(VENV) runs .pytest_cache
