# The two commands a new user needs: `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DATA   ?= ../shared/data/winter
# Winter's gait data is never committed: tests find it through SIMWIRE_DATA_PATH.
DATA_PATH := $(if $(wildcard $(DATA)/README.md),$(abspath $(DATA)),)

.PHONY: run test reproduce bench clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed-run: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q -e '.[test]'
	touch $@ $(VENV)/.installed-run

run: $(VENV)/.installed-run
	$(VENV)/bin/simwire run diagrams/motor_pid.yaml -o out/motor_pid --plot

test: $(VENV)/.installed-test
	SIMWIRE_DATA_PATH="$(DATA_PATH)$(if $(SIMWIRE_DATA_PATH),:$(SIMWIRE_DATA_PATH),)" \
	MPLBACKEND=Agg $(PY) -m pytest -q

# Full-length reproductions of the three papers: reports under out/reproduce/
reproduce: $(VENV)/.installed-test
	SIMWIRE_DATA_PATH="$(DATA_PATH)" MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_knee -o out/reproduce/knee

bench: $(VENV)/.installed-run
	$(PY) -m benchmarks.master

clean:
	rm -rf out .pytest_cache
