# Two commands on a fresh machine:  `make run` (install + demo)   `make test` (install + all tests)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup run test bench clean

$(STAMP): pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh --test
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,sam-test]'
	touch $(STAMP)

setup: $(STAMP)

# The main job on embedded defaults: a generated sample task, placed through the marker path.
run: $(STAMP)
	$(VENV)/bin/aermani-place sample-task build/sample --edited-example
	$(VENV)/bin/aermani-place place build/sample --edited build/sample/edited_example.png --out build/sample/plan.json

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) scripts/bench_pipeline.py

clean:
	rm -rf build $(VENV)
