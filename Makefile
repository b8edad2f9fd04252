# make demo: set up .venv if needed, then sort the default table's blocks on the simulated arm.
# make test: set up .venv if needed, then run the test suite.
VENV  := .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test lint format setup clean

setup: $(STAMP)

# Reinstall when the project's dependencies change.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/picker sim render --scene sim/default.toml --seed 1 --overlay --out out/demo_frame.png
	$(VENV)/bin/picker run --sim --seed 1 --figures out/figures --rerun-save out/demo.rrd

test: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider

lint: $(STAMP)
	$(VENV)/bin/ruff check picker tests
	$(VENV)/bin/ruff format --check picker tests
	$(VENV)/bin/mypy picker
	$(VENV)/bin/lint-imports

format: $(STAMP)
	$(VENV)/bin/ruff format picker tests

clean:
	rm -rf out .pytest_cache
