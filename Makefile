# The two commands a new user needs: `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DATA   ?= ../shared/data/winter
# Winter's gait data is never committed: tests find it through SIMWIRE_DATA_PATH.
DATA_PATH := $(if $(wildcard $(DATA)/README.md),$(abspath $(DATA)),)
FMUS := fmus/build/motor.fmu fmus/build/knee_pd.fmu fmus/build/exo_m1.fmu fmus/build/exo_m2.fmu fmus/build/exo_m3.fmu

.PHONY: run test reproduce bench fmus clean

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

test: $(VENV)/.installed-test fmus
	SIMWIRE_DATA_PATH="$(DATA_PATH)$(if $(SIMWIRE_DATA_PATH),:$(SIMWIRE_DATA_PATH),)" \
	MPLBACKEND=Agg $(PY) -m pytest -q

# Full-length reproductions of the three papers: reports under out/reproduce/
reproduce: $(VENV)/.installed-test
	SIMWIRE_DATA_PATH="$(DATA_PATH)" MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_knee -o out/reproduce/knee
	MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_bldc -o out/reproduce/bldc
	MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_exo -o out/reproduce/exo

bench: $(VENV)/.installed-run
	$(PY) -m benchmarks.master

# FMUs exported from the shipped diagrams, used by diagrams/*_fmu.yaml
fmus: $(VENV)/.installed-run $(FMUS)

$(FMUS) &: $(VENV)/.installed-run diagrams/motor_pid.yaml diagrams/knee_pd.yaml diagrams/exo_pid.yaml $(wildcard fmus/*.py fmus/templates/*)
	@mkdir -p fmus/build
	$(VENV)/bin/simwire export-fmu diagrams/motor_pid.yaml --block motor --backend c -o fmus/build/motor.fmu
	SIMWIRE_DATA_PATH="$(DATA_PATH)" $(VENV)/bin/simwire export-fmu diagrams/knee_pd.yaml --block pd --backend c -o fmus/build/knee_pd.fmu
	for j in 1 2 3; do $(VENV)/bin/simwire export-fmu diagrams/exo_pid.yaml --block m$$j --backend c --set time.solver=rk4 --set time.step=0.005 -o fmus/build/exo_m$$j.fmu || exit 1; done

clean:
	rm -rf out .pytest_cache
