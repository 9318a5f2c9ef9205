# The README's two commands: `make demo` and `make test` (plus `make bench`).
# Each creates .venv with python3 -m venv if it is missing and installs requirements.txt
# (the only place dependencies are pinned) and the package itself (editable). A stamp file
# keeps a re-run from reinstalling while requirements.txt / setup.py / setup.cfg are unchanged.

PYTHON ?= python3
VENV ?= .venv
STAMP := $(VENV)/.dlmioc_ros-install.stamp
PYTEST_ARGS ?=
DEMO_ARGS ?=

.PHONY: demo test bench experiments venv clean

# The main job: planner nodes + tuner replaying bags/sample, then one live plan request.
demo: $(STAMP)
	$(VENV)/bin/dlmioc_session $(DEMO_ARGS)

# Lint and format check first (ruff.toml), then the type check of the ROS-free core (mypy.ini),
# then pytest; pytest's exit code is make's: failures, errors and "no tests collected" (5) all fail.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/plan_speed.py
	$(VENV)/bin/python benchmarks/planner_throughput.py
	$(VENV)/bin/python benchmarks/tuning_throughput.py

# All five paper experiments at their default sizes (~25-30 min on 2 cores); see docs/EXPERIMENTS.md.
experiments: $(STAMP)
	$(VENV)/bin/python -m experiments.fig2_ml_vs_dlm
	$(VENV)/bin/python -m experiments.va_motion_shaping
	$(VENV)/bin/python -m experiments.vbc_sketches_elbow
	$(VENV)/bin/python -m experiments.vd_optimizer_settings
	$(VENV)/bin/python -m experiments.ve_reach_grasp

venv: $(STAMP)

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): requirements.txt setup.py setup.cfg | $(VENV)/bin/python
	$(VENV)/bin/python -m pip install -r requirements.txt
	$(VENV)/bin/python -m pip install -e .
	touch $@

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache .mypy_cache
