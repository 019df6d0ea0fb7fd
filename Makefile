# Set-up, run and test. `make run` and `make test` do all the set-up on a fresh machine.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.goc-setup
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: setup run test lint typecheck clean sample-bags

setup: $(STAMP)

# Editable installs: re-run when a pyproject changes (entry points live in the metadata).
$(STAMP): pyproject.toml constraints.txt Makefile $(wildcard plugins/*/pyproject.toml) tools/install-vulkan-driver.sh tools/install-chromium.sh
	bash tools/install-vulkan-driver.sh
	bash tools/install-chromium.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev,experiments,klt]' -e 'plugins/goc_solvers[all]' -e plugins/goc_kinematic -e plugins/goc_rekep -e plugins/goc_maniskill -e plugins/goc_bag -e plugins/goc_ros2 -e plugins/goc_rerun
	@touch $(STAMP)
	@echo "set-up done: $(VENV)/bin/goc"

run: setup
	$(VENV)/bin/goc run env=maniskill video=true

lint: setup
	$(VENV)/bin/ruff check .

typecheck: setup   # mypy over the core, hydra_plugins and every plugin ([tool.mypy])
	$(VENV)/bin/mypy

test: setup lint typecheck
	$(VENV)/bin/pytest -q

sample-bags: setup   # the ROS 2 bags under tests/data/ (tools/make_sample_bags.sh)
	bash tools/make_sample_bags.sh

clean:
	rm -rf $(VENV) outputs
