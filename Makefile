# Two commands on a fresh machine:  `make run` (install + demo)   `make test` (install + all tests)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup run run-cli test test-fast bench clean

$(STAMP): pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh --test
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,sam-test]'
	touch $(STAMP)

setup: $(STAMP)

# The main job on embedded defaults: the operator console with the demo scene library, the
# simulated vehicle, Click mode and replay (plus any model whose key is set). Open the printed URL.
run: $(STAMP)
	$(VENV)/bin/aermani-place serve --demo

# The CLI on a generated sample task (what `make run` did before the console).
run-cli: $(STAMP)
	$(VENV)/bin/aermani-place sample-task build/sample --edited-example
	$(VENV)/bin/aermani-place place build/sample --edited build/sample/edited_example.png --out build/sample/plan.json

# All tests: independent groups side by side (scripts/test.sh), one summary line at the end.
test: $(STAMP)
	PY=$(PY) bash scripts/test.sh

# A fast subset (no flights, no browser, no PX4): the pipeline and the console API.
test-fast: $(STAMP)
	PY=$(PY) bash scripts/test.sh --fast

bench: $(STAMP)
	$(PY) scripts/bench_pipeline.py

clean:
	rm -rf build $(VENV)
