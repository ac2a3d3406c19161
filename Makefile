# colman: `make install` sets everything up, `make test` runs the fast suite.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.colman-installed
export OMP_NUM_THREADS ?= 1
export HF_HUB_OFFLINE ?= 1

.PHONY: install test test-slow test-kernels demo bench lint clean gpu-check gpu-wheels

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

# The tests that compare floats of a model, a loss or a rollout (pytest -m numerics) under another kernel set than
# this CPU's own, as a machine without its instructions would pick: a float that holds on one CPU only fails here.
# KERNELS: default (no AVX2; oneDNN SSE4.1), avx2 or avx512.
KERNELS ?= default
ONEDNN_ISA_default := SSE41
ONEDNN_ISA_avx2 := AVX2
ONEDNN_ISA_avx512 := AVX512_CORE
test-kernels: install
	ATEN_CPU_CAPABILITY=$(KERNELS) ONEDNN_MAX_CPU_ISA=$(ONEDNN_ISA_$(KERNELS)) $(BIN)/python -m pytest -q -m numerics

test-slow: install
	$(BIN)/python -m pytest -q -m slow

demo: install
	bash scripts/demo.sh

bench: install
	$(BIN)/python bench/run_all.py

# The GPU machine's check (docs/train.md): nothing is installed there (no network), so it takes the Python on PATH
# (this checkout's .venv where there is one) and the wheels `make gpu-wheels` fetched here. GPU_CHECK_ARGS="--device
# cpu" is the dry run.
GPU_WHEELS ?= gpu-wheels
GPU_CHECK_ARGS ?=
HOST_PY = $(if $(wildcard $(BIN)/python),$(BIN)/python,$(PY))
gpu-check:
	PYTHON=$(HOST_PY) bash scripts/gpu_check.sh --wheels $(GPU_WHEELS) $(GPU_CHECK_ARGS)

# The pure-Python wheels (py3-none-any) of scripts/gpu-wheels.txt, pinned, for the GPU machine's Python 3.12.
gpu-wheels:
	rm -rf $(GPU_WHEELS).partial
	$(HOST_PY) -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 --implementation py \
	  --abi none --platform any -d $(GPU_WHEELS).partial -r scripts/gpu-wheels.txt
	@if ls $(GPU_WHEELS).partial | grep -v -- '-none-any\.whl$$'; then echo "gpu-wheels: not pure Python" >&2; exit 1; fi
	rm -rf $(GPU_WHEELS) && mv $(GPU_WHEELS).partial $(GPU_WHEELS)
	@ls $(GPU_WHEELS) && du -sh $(GPU_WHEELS)

# lint-imports checks the layer contracts of pyproject.toml on this tree's src/ (not on whichever colman is installed).
lint: install
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench
	PYTHONPATH=src $(BIN)/lint-imports --no-logo

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache
