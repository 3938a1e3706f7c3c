# Quick start: `make demo` (the paper's experiments, with plots) and `make test`.
# Both create .venv when it is missing and install the package into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test test-fast notebook lint check-install bench sysdeps franka-sim clean \
        reference docs

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -m drake_imp.apps.warm
	touch $(STAMP)

# franka-sim (an FR3 emulator with the robot's reflexes) pins numpy 1.26 and mujoco < 3.3:
# a venv of its own, for tests/test_franka.py (tools/run_franka_sim.py runs in it).
FSIM := .venv-franka-sim
$(FSIM)/.installed-stamp:
	test -x $(FSIM)/bin/python || $(PYTHON) -m venv $(FSIM)
	$(FSIM)/bin/python -m pip install --quiet 'franka-sim==1.1.7'
	touch $@

franka-sim: $(FSIM)/.installed-stamp

# graphviz (diagram.svg) and chromium (the 3-D replay test) come from Debian's packages;
# installed when missing and apt-get is usable, else the features report what is missing.
sysdeps:
	@bash tools/install_sysdeps.sh

demo: $(STAMP) sysdeps
	$(BIN)/drake-imp run scenarios/paper_fig2_3.yaml
	$(BIN)/drake-imp run scenarios/paper_fig4.yaml
	@echo "results in results/paper_fig2_3/ and results/paper_fig4/"

# The tests that measure time or need the machine to itself (marked serial: real time,
# latency) alone, then the rest on both cores (pytest-xdist, a worker per core); each part
# lists its slowest 10 tests.
test: $(STAMP) sysdeps $(FSIM)/.installed-stamp
	$(BIN)/python -m pytest -q -ra -m serial --durations=10
	$(BIN)/python -m pytest -q -ra -n 2 --dist worksteal -m "not serial" --durations=10

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist worksteal -m "not slow and not serial" --durations=10

# The tutorial in Jupyter (not a dependency: .venv/bin/pip install notebook).
notebook: $(STAMP)
	@test -x $(BIN)/jupyter-notebook || { echo "Jupyter is not installed in .venv (it is not a dependency): .venv/bin/pip install notebook, then make notebook"; exit 2; }
	$(BIN)/jupyter-notebook notebooks/tutorial.ipynb

# The generated reference: the package's JSON Schemas (drake_imp/schemas/) and the key and
# command-line references (docs/reference/), from the pydantic models and the CLI's parser.
reference: $(STAMP)
	$(BIN)/python tools/generate_reference.py

# The docs site into site/ (mkdocs, strict: a broken link or a missing page fails).
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict --site-dir site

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
