# The two commands a new user needs: `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
FMU_DIR ?= fmus/build

# Winter's gait tables are never committed (README.md, "Gait data"): every target finds them
# along SIMWIRE_DATA_PATH, which is DATA (when it holds them) followed by the folders the user
# exported, so an exported path is honoured everywhere and never overwritten.
DATA      ?= ../shared/data/winter
GAIT_FILE := winter_knee_prosthesis_inputs.csv
USER_DATA_PATH := $(SIMWIRE_DATA_PATH)
DATA_PATH := $(if $(wildcard $(DATA)/$(GAIT_FILE)),$(abspath $(DATA)))
export SIMWIRE_DATA_PATH := $(DATA_PATH)$(if $(and $(DATA_PATH),$(USER_DATA_PATH)),:)$(USER_DATA_PATH)
HAVE_GAIT := $(firstword $(wildcard $(addsuffix /$(GAIT_FILE),$(subst :, ,$(SIMWIRE_DATA_PATH)))))
# the one line printed for whatever needs the data when it is absent ($(1): what is skipped)
no_gait = echo "skipping $(1): needs Winter's gait data ($(GAIT_FILE)), found neither in DATA=$(DATA) nor along SIMWIRE_DATA_PATH=$(or $(USER_DATA_PATH),(unset)); README.md, Gait data, says where to get it"

FMUS := $(FMU_DIR)/motor.fmu $(FMU_DIR)/exo_m1.fmu $(FMU_DIR)/exo_m2.fmu $(FMU_DIR)/exo_m3.fmu \
        $(if $(HAVE_GAIT),$(FMU_DIR)/knee_pd.fmu)
FMU_DEPS := $(VENV)/.installed-run $(wildcard fmus/*.py fmus/templates/*)
EXPORT   := $(VENV)/bin/simwire export-fmu

.PHONY: run test reproduce bench bench-workbench fmus clean browser

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed-run: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q -e '.[all]'
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q -e '.[all,test]'
	touch $@ $(VENV)/.installed-run

run: $(VENV)/.installed-run
	$(VENV)/bin/simwire run diagrams/motor_pid.yaml -o out/motor_pid --plot

# Debian's chromium and its driver for the browser tests of the workbench; where they cannot
# be installed (not root, no apt) those tests skip with a line naming the command
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver) \
	    >/dev/null 2>&1 ; } || \
	  echo "the browser tests will skip: apt-get install chromium chromium-driver installs what they need"

# SIMWIRE_TEST_FMUS: the FMUs just built, so that the tests do not export them again
test: $(VENV)/.installed-test fmus browser
	SIMWIRE_TEST_FMUS="$(abspath $(FMU_DIR))" MPLBACKEND=Agg $(PY) -m pytest -q

# Full-length reproductions of the three papers: reports under out/reproduce/
reproduce: $(VENV)/.installed-test
	@$(if $(HAVE_GAIT),:,$(call no_gait,the knee reproduction))
	$(if $(HAVE_GAIT),MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_knee -o out/reproduce/knee,@:)
	MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_bldc -o out/reproduce/bldc
	MPLBACKEND=Agg $(PY) -m benchmarks.reproduce_exo -o out/reproduce/exo

bench: $(VENV)/.installed-run
	$(PY) -m benchmarks.master

bench-workbench: $(VENV)/.installed-test browser
	$(PY) -m benchmarks.workbench

# FMUs exported from the shipped diagrams, used by diagrams/*_fmu.yaml; knee_pd.fmu reads
# Winter's data when exported, so without the data it is left out (one line says so)
fmus: $(VENV)/.installed-run $(FMUS)
	@$(if $(HAVE_GAIT),:,$(call no_gait,$(FMU_DIR)/knee_pd.fmu))

$(FMU_DIR)/motor.fmu: diagrams/motor_pid.yaml $(FMU_DEPS)
	@mkdir -p $(@D)
	$(EXPORT) diagrams/motor_pid.yaml --block motor --backend c -o $@

$(FMU_DIR)/knee_pd.fmu: diagrams/knee_pd.yaml $(FMU_DEPS)
	@mkdir -p $(@D)
	$(EXPORT) diagrams/knee_pd.yaml --block pd --backend c -o $@

$(FMU_DIR)/exo_m%.fmu: diagrams/exo_pid.yaml $(FMU_DEPS)
	@mkdir -p $(@D)
	$(EXPORT) diagrams/exo_pid.yaml --block m$* --backend c --set time.solver=rk4 --set time.step=0.005 -o $@

clean:
	rm -rf out .pytest_cache
