# granflow: `make all` runs the whole chain on data-samples/ and configs/; `make test` the suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all install test lint bench clean

all: $(STAMP)
	$(BIN)/granflow synth -c configs/synth-default.toml -o runs/synth
	$(BIN)/granflow piv runs/synth/frames.h5 -o runs/piv-synth
	$(BIN)/granflow piv data-samples/cell-sample.mkv -c configs/sample-recording.toml \
		-o runs/piv-sample
	$(BIN)/granflow simulate -c configs/simulate-sweep.toml -o runs/simulate

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python benchmarks/bench_band.py
	$(BIN)/python benchmarks/bench_piv.py
	$(BIN)/python benchmarks/piv_stability.py
	$(BIN)/python benchmarks/fit_stability.py
	$(BIN)/python benchmarks/bench_phase.py

clean:
	rm -rf runs benchmarks/results
