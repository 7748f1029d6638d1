# granflow: `make all` runs the whole chain on data-samples/ and configs/; `make test` the suite.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all paper install test lint bench clean

# the measured series of make all, mu_rel:H:d_wall:truth of each recording (the truth is
# the band-model profile in runs/TRUTH/simulate.h5 the recording is rendered from); the
# recordings are rendered and measured two at a time (synth runs on one core)
SERIES := 0.45:20:2:truth 0.45:35:2:truth 0.45:50:2:truth 0.45:65:2:truth \
	0.45:80:2:truth 0.35:80:1:truth-materials 0.6:80:3:truth-materials \
	0.95:20:5:truth-bulk 0.95:35:5:truth-bulk 0.95:50:5:truth-bulk 0.95:65:5:truth-bulk \
	0.95:80:5:truth-bulk
PHASE_CONFIG ?= configs/phase-quick.toml

all: $(STAMP)
	$(BIN)/granflow synth -c configs/synth-default.toml -o runs/synth
	$(BIN)/granflow piv runs/synth/frames.h5 -o runs/piv-synth
	$(BIN)/granflow piv data-samples/cell-sample.mkv -c configs/sample-recording.toml \
		-o runs/piv-sample
	$(BIN)/granflow simulate -c configs/truth-series.toml -o runs/truth
	$(BIN)/granflow simulate -c configs/truth-materials.toml -o runs/truth-materials
	$(BIN)/granflow simulate -c configs/truth-bulk.toml -o runs/truth-bulk
	printf '%s\n' $(SERIES) | xargs -P 2 -I SPEC bash -c 'set -e; \
		IFS=: read mu h dw truth <<< SPEC; name=mu$${mu}_H$${h}; \
		$(BIN)/granflow synth -c configs/series-scene.toml -q --set model.mu_rel=$$mu \
			--set cell.fill_height=$$h --set synth.profile=runs/$$truth/simulate.h5 \
			-o runs/scenes/$$name; \
		$(BIN)/granflow piv runs/scenes/$$name/frames.h5 -q -o runs/piv/$$name'
	set -e; specs=""; for s in $(SERIES); do \
		IFS=: read mu h dw truth <<< "$$s"; \
		specs="$$specs runs/piv/mu$${mu}_H$${h}/piv.h5@H=$$h,d_wall=$$dw"; \
	done; $(BIN)/granflow fit $$specs -o runs/fit
	$(BIN)/granflow simulate -c configs/simulate-sweep.toml -o runs/simulate
	$(BIN)/granflow phase-diagram -c $(PHASE_CONFIG) --fit runs/fit/fit.h5 -o runs/phase
	$(BIN)/granflow dynamics -c configs/dynamics-quick.toml -o runs/dynamics
	for b in pareto piv_stability fit_stability; do \
		$(BIN)/python benchmarks/$$b.py --quick --out runs/bench-quick || exit 1; done
	$(BIN)/granflow report runs -o runs/report

# the same chain with the phase diagram at the paper's resolution, and the benchmarks' charts
paper: $(STAMP)
	$(MAKE) all PHASE_CONFIG=configs/paper.toml
	$(MAKE) bench
	$(BIN)/granflow report runs -o runs/report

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
	$(BIN)/python benchmarks/piv_recordings.py
	$(BIN)/python benchmarks/fit_stability.py
	$(BIN)/python benchmarks/bench_phase.py
	$(BIN)/python benchmarks/bench_scaling.py
	$(BIN)/python benchmarks/mu_rel_coverage.py
	$(BIN)/python benchmarks/pareto.py
	$(BIN)/python benchmarks/bench_dynamics.py
	$(BIN)/python benchmarks/dynamics_recording.py
	$(BIN)/python benchmarks/calibration_corpus.py

clean:
	rm -rf runs benchmarks/results
