# Everything sets itself up: `make test` and `make demo` work on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
export NUMBA_THREADING_LAYER ?= omp

.PHONY: venv test demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# two pytest-xdist workers, a test module each at a time (the suite alone keeps about one
# core busy: 17:43 serial, 8:02 so on this 2-core machine)
test: venv
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

demo: venv
	$(BIN)/adem run examples/quick.toml --out runs/quick --force

bench: venv
	$(BIN)/python benchmarks/bench_throughput.py

clean:
	rm -rf $(VENV) runs .pytest_cache
	find . -name __pycache__ -prune -exec rm -rf {} +
