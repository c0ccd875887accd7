# LGR: every target bootstraps .venv itself on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
PACKAGES := libs/lgr-common libs/lgr-cli services/simulator services/perception services/mapper services/ranker services/navigator
PYPROJECTS := $(addsuffix /pyproject.toml,$(PACKAGES)) requirements-dev.txt
STAMP := $(VENV)/.installed
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1

.PHONY: venv demo test bench clean

venv: $(STAMP)

# torch is pinned and installed first: the CPU build of 2.13.0 lies on this machine's disk; any
# other version pulls a multi-GB CUDA build.
$(STAMP): $(PYPROJECTS) Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q "torch==2.13.0"
	$(PIP) install -q $(addprefix -e ,$(PACKAGES)) -r requirements-dev.txt
	$(PIP) install -q -e "services/mapper[bench]" -e "services/navigator[bench]" -e "libs/lgr-cli[rerun]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) .pytest_cache
