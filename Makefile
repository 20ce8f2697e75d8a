PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test explore bench docs clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -e .
	touch $@

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -e ".[test]"
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/python -m lpre_sym.demo --out out

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q

# the property tests on fresh random cases (make test draws them from a fixed seed)
explore: $(VENV)/.installed-test
	LPRE_SYM_EXPLORE=1 $(BIN)/python -m pytest -q -p no:cacheprovider tests/test_properties.py

# the benchmarks' peers too (JiTCDDE for bench_dde, Dask for bench_sweep's memory rows): the bench extra
$(VENV)/.installed-bench: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -e ".[test,bench]"
	touch $@ $(VENV)/.installed $(VENV)/.installed-test

bench: $(VENV)/.installed-bench
	$(BIN)/python -m benchmarks

# the documentation site, warnings as errors (tests/test_docs.py builds the same pages in `make test`)
$(VENV)/.installed-docs: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -e ".[docs]"
	touch $@ $(VENV)/.installed

docs: $(VENV)/.installed-docs
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) out build *.egg-info docs/_build .mypy_cache
