# colman: `make install` sets everything up, `make test` runs the fast suite.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.colman-installed
export OMP_NUM_THREADS ?= 1
export HF_HUB_OFFLINE ?= 1

.PHONY: install test test-slow demo bench lint clean

install: $(STAMP)

# Re-run pip only when the package metadata or the pins change: a second `make install` is instant.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	$(BIN)/python -c "import colman, torch, torchvision, open_clip; print('colman', colman.__version__, 'torch', torch.__version__)"
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q

test-slow: install
	$(BIN)/python -m pytest -q -m slow

demo: install
	bash scripts/demo.sh

bench: install
	$(BIN)/python bench/run_all.py

# lint-imports checks the layer contracts of pyproject.toml on this tree's src/ (not on whichever colman is installed).
lint: install
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench
	PYTHONPATH=src $(BIN)/lint-imports --no-logo

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache
