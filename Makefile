# agno developer entry points. Everything runs inside ./.venv, which `make venv` builds from nothing.
SHELL := /bin/bash

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PKGS := agno_msgs_free_pkg agno_estimator agno_controller agno_sim_node
# Re-install only when the pins or the packaging metadata change (keeps `make venv` a no-op otherwise).
STAMP := $(VENV)/.agno-installed
PKG_META := $(foreach p,$(PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/pyproject.toml)

# rclpy may start in any target below: keep DDS discovery on this machine unless told otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND ?= Agg

.PHONY: venv test demo sim bench sweep study lint

venv: $(STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)

# --no-build-isolation: build the editable wheels with the pinned setuptools already in the venv
# (fast, offline, deterministic). COLCON_IGNORE keeps colcon from crawling the venv.
$(STAMP): requirements.txt $(PKG_META) | $(PY)
	$(PY) -m pip install -r requirements.txt
	$(PY) -m pip install --no-build-isolation $(foreach p,$(PKGS),-e ./$(p))
	touch $(VENV)/COLCON_IGNORE
	touch $@

test: venv
	$(PY) -m pytest -q test

# The main job: the ROS 2 node suite on paper70 (noisy, lockstep), scored from the topics.
demo: venv
	$(VENV)/bin/agno-launch --scenario paper70 --estimators agno,agno_tuned,ekf --out out/demo

# The same closed loop offline (no ROS): metrics, logs and figures.
sim: venv
	$(VENV)/bin/agno-sim --scenario paper70 --noise --out out/sim

# Benchmarks are test/bench/bench_*.py; the tuning sweep (minutes) has its own target.
bench: venv
	@shopt -s nullglob; scripts=(test/bench/bench_*.py); \
	if [ $${#scripts[@]} -eq 0 ]; then echo "no bench scripts in test/bench/"; fi; \
	for s in "$${scripts[@]}"; do echo "== $$s"; $(PY) "$$s" || exit $$?; done

sweep: venv
	$(PY) test/bench/sweep_estimators.py

# The published robustness study (1000 seeded closed loops with model mismatch; README "Robustness study").
study: venv
	$(VENV)/bin/agno-batch --study robustness --workers 2 --out out/robustness

lint: venv
	$(VENV)/bin/ruff check .
