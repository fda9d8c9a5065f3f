# geofire: `make demo` runs the bundled example, `make test` runs the test suite.
# Both create .venv on first use and are quick on later calls (the install is stamped).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.geofire-installed
DEMO_DATA ?= data/demo
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu

.PHONY: demo test install lint bench clean-outputs

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# the CPU build of torch, installed first so no dependency pulls the CUDA build (a local wheel
	# cache that holds it is used as well)
	$(PY) -m pip install -q torch==2.13.0 --index-url $(TORCH_INDEX) || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/geofire synth demo --out $(DEMO_DATA)
	$(VENV)/bin/geofire run workflows/demo.yaml

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check geofire tests benchmarks
	$(VENV)/bin/mypy geofire

bench: $(STAMP)
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) benchmarks/run.py --quick

clean-outputs:
	rm -rf outputs/*/
