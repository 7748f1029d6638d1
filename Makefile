# granflow: `make all` runs the whole chain on data-samples/ and configs/; `make test` the suite.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# the chain needs granflow and its dependencies only; the suite, ruff and the benchmarks
# the dev extras too (a third of the install: silx, scikit-image, ffmpeg, ...)
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# make all runs the chain's independent stages side by side, this many at a time
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
# the install leaves bytecode to the first import (--no-compile, below); with this set
# every one of the chain's 40-odd processes and the suite's workers compiled the ~850
# modules it imports again, 3 CPU-s a process (the environment some shells carry)
unexport PYTHONDONTWRITEBYTECODE

.PHONY: all chain paper install test lint bench clean FORCE

# the measured series of make all, mu_rel:H:d_wall:truth of each recording (the truth is
# the band-model profile in runs/TRUTH/simulate.h5 the recording is rendered from)
SERIES := 0.45:20:2:truth 0.45:35:2:truth 0.45:50:2:truth 0.45:65:2:truth \
	0.45:80:2:truth 0.35:80:1:truth-materials 0.6:80:3:truth-materials \
	0.95:20:5:truth-bulk 0.95:35:5:truth-bulk 0.95:50:5:truth-bulk 0.95:65:5:truth-bulk \
	0.95:80:5:truth-bulk
PHASE_CONFIG ?= configs/phase-quick.toml
QUICK_BENCHES := pareto piv_stability fit_stability classic_cell

# every result depends on the code that made it: a change of granflow reruns the chain
# (band-model points come back from the result cache where the model did not change)
CODE := $(STAMP) $(shell find granflow -name '*.py')
GRANFLOW = $(TIMED) $(BIN)/granflow
# the chain's stages keep their results in the result cache and read them back when their
# config, inputs and granflow's code are unchanged (granflow.stage_cache): a second make
# all, from a fresh clone too, computes only what changed
KEEP := --set run.stage_cache=true

# `make all TIMES=runs/times.log`: each command of the chain appends its target, start time
# (s since the epoch), wall, user and system seconds to that file (benchmarks/make_times.py
# reads it); empty: commands run as they are
TIMES ?=
TIMED = $(if $(TIMES),/usr/bin/time -a -o $(abspath $(TIMES)) -f "$@ $$(date +%s.%N) %e %U %S %C")

field = $(word $(2),$(subst :, ,$(1)))
name = mu$(call field,$(1),1)_H$(call field,$(1),2)
SERIES_PIV := $(foreach s,$(SERIES),runs/piv/$(call name,$(s))/piv.h5)
SERIES_SPECS := $(foreach s,$(SERIES),runs/piv/$(call name,$(s))/piv.h5@H=$(call \
	field,$(s),2),d_wall=$(call field,$(s),3))
FIGURES := runs/phase/phase.h5 runs/piv-synth/piv.h5 runs/piv-sample/piv.h5 \
	runs/simulate/simulate.h5 runs/dynamics/dynamics.h5 \
	$(foreach b,$(QUICK_BENCHES),runs/bench-quick/$(b).json)

all: $(STAMP)
	$(MAKE) --no-print-directory -j$(JOBS) chain

chain: runs/report/index.html

# under -j, make starts whatever its walk of the graph reaches first, and walks on past a
# target whose inputs are still being made: the stages off the critical path (the truths,
# the 12 recordings, fit, phase) would take the cores while the recordings wait. In the
# chain they wait for fit (order only: they do not depend on its result); a target made
# on its own does not
OFF_PATH := runs/synth/frames.h5 runs/piv-sample/piv.h5 runs/simulate/simulate.h5 \
	runs/dynamics/dynamics.h5 $(foreach b,$(QUICK_BENCHES),runs/bench-quick/$(b).json)
ifeq ($(MAKECMDGOALS),chain)
$(OFF_PATH): | runs/fit/fit.h5
endif

runs/report/index.html: $(FIGURES)
	$(GRANFLOW) report runs -o runs/report

runs/synth/frames.h5: configs/synth-default.toml $(CODE)
	$(GRANFLOW) synth -c $< $(KEEP) -o runs/synth

runs/piv-synth/piv.h5: runs/synth/frames.h5
	$(GRANFLOW) piv $< $(KEEP) -o runs/piv-synth

runs/piv-sample/piv.h5: data-samples/cell-sample.mkv configs/sample-recording.toml $(CODE)
	$(GRANFLOW) piv $< -c configs/sample-recording.toml $(KEEP) -o runs/piv-sample

# the band-model runs, run directory:config: the series' truths and the sweep
SIMULATIONS := truth:truth-series truth-materials:truth-materials truth-bulk:truth-bulk \
	simulate:simulate-sweep
define simulation
runs/$(call field,$(1),1)/simulate.h5: configs/$(call field,$(1),2).toml $(CODE)
	$$(GRANFLOW) simulate -c configs/$(call field,$(1),2).toml $(KEEP) -o runs/$(call field,$(1),1)
endef
$(foreach s,$(SIMULATIONS),$(eval $(call simulation,$(s))))

# one recording of the series: rendered from its truth, then measured
define recording
runs/piv/$(call name,$(1))/piv.h5: runs/$(call field,$(1),4)/simulate.h5 \
		configs/series-scene.toml $(CODE)
	$$(GRANFLOW) synth -c configs/series-scene.toml -q $(KEEP) \
		--set model.mu_rel=$(call field,$(1),1) --set cell.fill_height=$(call field,$(1),2) \
		--set synth.profile=runs/$(call field,$(1),4)/simulate.h5 \
		-o runs/scenes/$(call name,$(1))
	$$(GRANFLOW) piv runs/scenes/$(call name,$(1))/frames.h5 -q $(KEEP) -o runs/piv/$(call name,$(1))
endef
$(foreach s,$(SERIES),$(eval $(call recording,$(s))))

runs/fit/fit.h5: $(SERIES_PIV)
	$(GRANFLOW) fit $(SERIES_SPECS) $(KEEP) -o runs/fit

# which config the phase diagram was made with (make paper swaps it), rewritten only
# when it changes
runs/.phase-config: FORCE
	@mkdir -p runs; [[ "$$(cat $@ 2>/dev/null)" == '$(PHASE_CONFIG)' ]] || \
		echo '$(PHASE_CONFIG)' > $@

runs/phase/phase.h5: $(PHASE_CONFIG) runs/.phase-config runs/fit/fit.h5
	$(GRANFLOW) phase-diagram -c $< --fit runs/fit/fit.h5 $(KEEP) -o runs/phase

runs/dynamics/dynamics.h5: configs/dynamics-quick.toml $(CODE)
	$(GRANFLOW) dynamics -c $< $(KEEP) -o runs/dynamics

# measured once per machine and code: read back from the stage cache the next time
runs/bench-quick/%.json: benchmarks/%.py $(wildcard benchmarks/*.py) $(CODE)
	$(TIMED) $(BIN)/python benchmarks/quick.py $* --out runs/bench-quick

# the same chain with the phase diagram at the paper's resolution, and the benchmarks' charts
# (copied into runs/bench, where the report takes them from)
paper: $(STAMP)
	$(MAKE) all PHASE_CONFIG=configs/paper.toml
	$(MAKE) bench
	rm -rf runs/bench && cp -r benchmarks/results runs/bench
	$(GRANFLOW) report runs -o runs/report

# --no-compile: Python compiles a module when it is first imported, and only the modules
# the chain imports, instead of every module of every package at install time
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e .
	touch $(STAMP)

$(DEV_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet --no-compile -e '.[dev]'
	touch $(DEV_STAMP)

install: $(DEV_STAMP)

test: $(DEV_STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n $(JOBS) --dist worksteal

lint: $(DEV_STAMP)
	$(BIN)/ruff check .

bench: $(DEV_STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python benchmarks/bench_band.py
	$(BIN)/python benchmarks/band_breakdown.py
	$(BIN)/python benchmarks/bench_cache.py
	$(BIN)/python benchmarks/bench_piv.py
	$(BIN)/python benchmarks/piv_breakdown.py
	$(BIN)/python benchmarks/bench_synth.py
	$(BIN)/python benchmarks/piv_stability.py
	$(BIN)/python benchmarks/piv_recordings.py
	$(BIN)/python benchmarks/fit_stability.py
	$(BIN)/python benchmarks/bench_phase.py
	$(BIN)/python benchmarks/bench_scaling.py
	$(BIN)/python benchmarks/mu_rel_coverage.py
	$(BIN)/python benchmarks/recording_coverage.py
	$(BIN)/python benchmarks/pareto.py
	$(BIN)/python benchmarks/table_focus.py
	$(BIN)/python benchmarks/bench_dynamics.py
	$(BIN)/python benchmarks/classic_cell.py
	$(BIN)/python benchmarks/classic_mu_rel.py
	$(BIN)/python benchmarks/dynamics_recording.py
	$(BIN)/python benchmarks/route_memory.py
	$(BIN)/python benchmarks/calibration_corpus.py
	CORPUS_CALIBRATION=1 $(BIN)/python benchmarks/calibration_corpus.py
	$(BIN)/python benchmarks/tilt_flow.py
	$(BIN)/python benchmarks/piv_floor.py
	$(BIN)/python benchmarks/one_wall_calibration.py

clean:
	rm -rf runs benchmarks/results
