# Two entry points for a fresh machine with Python 3.11 and make: `make run` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
DEPS := $(VENV)/.deps
STAMP := $(VENV)/.installed
MODULES := $(VENV)/.modules
# The compiled core's sources: editing one rebuilds the core (incrementally, in build/) on the next make.
CORE_SOURCES := CMakeLists.txt $(wildcard cmake/*.cmake) $(shell find app -name '*.cpp' -o -name '*.hpp' -o -name '*.h')

.PHONY: run scenario test lint bench capsules clean FORCE

$(DEPS): requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -r requirements-nodeps.lock
	touch $(DEPS)

# The editable install maps every Python module to its file: a module added, moved or removed reinstalls (seconds).
$(MODULES): FORCE
	@mkdir -p $(VENV); find app -name '*.py' | sort > $@.new; cmp -s $@.new $@ || mv $@.new $@; rm -f $@.new

# Needs a C++17 compiler (g++ or clang++); a failed build stops here, naming what is missing.
$(STAMP): $(DEPS) pyproject.toml $(CORE_SOURCES) $(MODULES)
	$(BIN)/python -m pip install --quiet --no-build-isolation --no-deps -e .
	touch $(STAMP)

# The browser app on the default robot: open the address it prints.
run: $(STAMP)
	$(BIN)/orbit-teleop serve

# A scenario headless: make scenario SCENARIO=scenarios/g1_pitch_90.toml
SCENARIO ?= scenarios/g1_yaw_90.toml
scenario: $(STAMP)
	$(BIN)/orbit-teleop run $(SCENARIO) --out runs/$(basename $(notdir $(SCENARIO)))

# ruff, the layer contract (pyproject.toml [tool.importlinter]), then the suite.
test: $(STAMP)
	$(BIN)/ruff check app tests examples
	$(BIN)/lint-imports --no-cache
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/orbit-teleop bench
	$(BIN)/orbit-teleop bench --loop
	$(BIN)/orbit-teleop bench --dynamics
	$(BIN)/orbit-teleop bench --sweep
	$(BIN)/orbit-teleop bench --mpc

# Refit the capsule model of a robot: make capsules ROBOT=g1 (review the diff, then commit it).
ROBOT ?= g1
capsules: $(STAMP)
	$(BIN)/orbit-teleop capsules $(ROBOT)

clean:
	rm -rf $(VENV) build runs .pytest_cache
