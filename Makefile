# landsafe: `make` runs the whole pipeline on the small recipe, `make test` the suite.
# Both create .venv and install everything (Mitsuba, drjit and the LLVM library
# drjit needs on the CPU come from PyPI wheels); nothing but Python 3.11+ is needed.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.landsafe-installed
OUT    ?= build
RECIPE ?= small
WORKERS ?= 2
DATASET := $(OUT)/datasets/$(RECIPE)
MODEL   := $(OUT)/models/$(RECIPE).json
RESULTS := $(OUT)/results/$(RECIPE)

.PHONY: all setup dataset train evaluate report preview bench land test test-ml lint clean

all: report
	@$(BIN)/landsafe report $(RESULTS) --print-table

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "landsafe needs Python 3.11 or newer ($(PYTHON) is older)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	@touch $(STAMP)

setup: $(STAMP)

preview: $(STAMP)
	$(BIN)/landsafe terrain preview --seed 1 --out $(OUT)/preview/terrain-seed1.png

dataset: $(STAMP)
	$(BIN)/landsafe dataset build $(RECIPE) --out $(DATASET) --workers $(WORKERS)

train: dataset
	$(BIN)/landsafe train $(DATASET) --out $(MODEL)

evaluate: train
	$(BIN)/landsafe evaluate $(DATASET) --model $(MODEL) --out $(RESULTS)

report: evaluate
	$(BIN)/landsafe report $(RESULTS)

bench: $(STAMP)
	$(BIN)/landsafe bench --out $(OUT)/bench.json

LAND_RECIPE ?= landing
LANDINGS    ?= 1000
CLOSED_LOOP ?= 18
land: $(STAMP)
	$(BIN)/landsafe land $(LAND_RECIPE) --out $(OUT)/landing/$(LAND_RECIPE) \
		--landings $(LANDINGS) --closed-loop $(CLOSED_LOOP) --closed-loop-engine avg veto \
		--workers $(WORKERS)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# PyTorch for the DataLoader tests (tests/ml, skipped by `make test` without torch).
# A plain `torch` from the default index is the CUDA build (~5 GB of nvidia-* wheels);
# 2.13.0 resolves to this machine's CPU wheel (torch-2.13.0+cpu, ~190 MB). Elsewhere pick
# the CPU index, e.g. TORCH=torch TORCH_PIP_ARGS='--index-url https://download.pytorch.org/whl/cpu'.
TORCH ?= torch==2.13.0
TORCH_PIP_ARGS ?=
test-ml: $(STAMP)
	$(BIN)/python -m pip install --quiet '$(TORCH)' $(TORCH_PIP_ARGS)
	$(BIN)/python -m pip install --quiet -e '.[ml]'
	$(BIN)/python -m pytest -q tests/ml

clean:
	rm -rf $(OUT)
