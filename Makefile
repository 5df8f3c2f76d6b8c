# Every target creates or reuses the local virtual environment .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench fuzz clean

run: $(STAMP)  ## the 3-drone paper scenario, full stack (mock autopilots, world, 3 agents)
	$(BIN)/flightsw sim configs/scenarios/paper_v3.toml --out runs/paper_v3

test: $(STAMP)  ## lint, formatting, types and the whole test suite
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

FUZZ_SECONDS ?= 120

fuzz: $(STAMP)  ## every fuzzer: 20000 Hypothesis inputs per target, then atheris (minutes)
	FLIGHTSW_FUZZ_EXAMPLES=20000 $(BIN)/python -m pytest -q -p no:cacheprovider \
		tests/unit/test_fuzz_wire.py tests/unit/test_fuzz_scenario_and_mock.py
	$(BIN)/python -m pip install -q -e '.[fuzz]'
	for target in wire scenario mock; do \
		$(BIN)/python -m tools.fuzz $$target --seconds $(FUZZ_SECONDS) || exit 1; \
	done

bench: $(STAMP)
	$(BIN)/python -m tools.bench_fastsim

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .mypy_cache
