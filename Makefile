# Quick start: `make demo` (the paper's experiments, with plots) and `make test`.
# Both create .venv when it is missing and install the package into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test test-fast lint check-install bench sysdeps clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# graphviz (diagram.svg) and chromium (the 3-D replay test) come from Debian's packages;
# installed when missing and apt-get is usable, else the features report what is missing.
sysdeps:
	@bash tools/install_sysdeps.sh

demo: $(STAMP) sysdeps
	$(BIN)/drake-imp run scenarios/paper_fig2_3.yaml
	$(BIN)/drake-imp run scenarios/paper_fig4.yaml
	@echo "results in results/paper_fig2_3/ and results/paper_fig4/"

test: $(STAMP) sysdeps
	$(BIN)/python -m pytest -q -ra

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check drake_imp tests examples benchmarks tools

# pip install . (not editable) into a fresh venv, run a scenario from another folder.
check-install:
	PYTHON=$(PYTHON) bash tools/check_install.sh

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_closed_loop.py
	$(BIN)/python benchmarks/anatomy.py
	$(BIN)/python benchmarks/anatomy.py --implementation fused
	$(BIN)/python benchmarks/bench_sweep.py
	$(BIN)/python benchmarks/bench_live.py
	$(BIN)/python benchmarks/bench_robot_io.py
	$(BIN)/python benchmarks/bench_collision.py
	$(BIN)/python benchmarks/bench_end_to_end.py

clean:
	rm -rf results .pytest_cache
