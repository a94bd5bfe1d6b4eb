# Two commands do everything on a fresh clone:
#   make demo   create .venv, install, play the demo games on the shipped models
#   make test   create .venv if needed, install with the dev extras, lint, type-check, check the
#               import layers (import-linter), build the docs with warnings as errors, run the suite
#   make docs   build the documentation site into docs/_build/html
#   make install-benchmarl   add BenchMARL to .venv, keeping its PyTorch
#   make test-rl-latest      the TorchRL tests on the newest TorchRL (a second venv, .venv-rl),
#                            and a check that BenchMARL on top of it keeps PyTorch
#
# PyTorch is installed first and pinned here so pip does not pull a multi-GB CUDA build on a
# CPU machine; on a GPU machine, override it: make test TORCH_VERSION=2.14.1

PYTHON ?= python3
TORCH_VERSION ?= 2.13.0
VENV := .venv
BIN := $(VENV)/bin
DEMO_OUT ?= demo-out
# extra options of sphinx-build; make test passes -W (warnings are errors)
SPHINXOPTS ?=

.PHONY: demo test lint docs install install-dev install-docs install-benchmarl test-rl-latest clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.torch-$(TORCH_VERSION): | $(BIN)/python
	$(BIN)/pip install --quiet torch==$(TORCH_VERSION)
	touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.torch-$(TORCH_VERSION)
	$(BIN)/pip install --quiet -e .
	touch $@

# torch is named again so that no extra (torchvision, via BenchMARL) can move it off TORCH_VERSION
$(VENV)/.installed-dev: pyproject.toml $(VENV)/.torch-$(TORCH_VERSION)
	$(BIN)/pip install --quiet -e ".[dev]" torch==$(TORCH_VERSION)
	touch $@ $(VENV)/.installed $(VENV)/.installed-docs

$(VENV)/.installed-docs: pyproject.toml $(VENV)/.torch-$(TORCH_VERSION)
	$(BIN)/pip install --quiet -e ".[docs]" torch==$(TORCH_VERSION)
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed

# BenchMARL pulls torchvision, whose newest release wants a newer torch (and CUDA with it):
# naming torch keeps the installed one and picks the torchvision built for it
install-benchmarl: $(VENV)/.installed
	$(BIN)/pip install --quiet -e ".[benchmarl]" torch==$(TORCH_VERSION)

install-dev: $(VENV)/.installed-dev

install-docs: $(VENV)/.installed-docs

demo: install
	$(BIN)/perimeter-defense demo --out $(DEMO_OUT)

lint: install-dev
	$(BIN)/ruff check src tests scripts
	$(BIN)/ruff format --check src tests scripts
	$(BIN)/mypy src
	$(BIN)/lint-imports

docs: install-docs
	$(BIN)/python -m sphinx -b html -q $(SPHINXOPTS) docs docs/_build/html

# one worker per core; a test file stays on one worker (its module fixtures are built once)
test: lint
	$(MAKE) docs SPHINXOPTS="-W --keep-going"
	$(BIN)/python -m pytest -q -n auto --dist loadfile --durations=15

VENV_RL := .venv-rl
$(VENV_RL)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV_RL)
	$(VENV_RL)/bin/pip install --quiet --upgrade pip
	$(VENV_RL)/bin/pip install --quiet torch==$(TORCH_VERSION)
	$(VENV_RL)/bin/pip install --quiet -e ".[rl]" pytest hypothesis torch==$(TORCH_VERSION)
	touch $@

test-rl-latest: $(VENV_RL)/.installed
	$(VENV_RL)/bin/python -c "import torchrl; print('torchrl', torchrl.__version__)"
	$(VENV_RL)/bin/python -m pytest -q -p no:cacheprovider tests/test_env_torchrl.py
	$(VENV_RL)/bin/python scripts/check_install_plan.py benchmarl torch==$(TORCH_VERSION)

clean:
	rm -rf $(VENV) $(VENV_RL) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache docs/_build
