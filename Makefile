SHELL := /bin/bash

VENV := .venv
PY := $(VENV)/bin/python

# Test/run environment: numba cache and ROS logs inside the repo, DDS on loopback only,
# and numba's OpenMP layer (workqueue aborts when parallel kernels run on several threads).
RUN_ENV := NUMBA_CACHE_DIR=$(CURDIR)/.numba_cache \
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
	ROS_LOG_DIR=$(CURDIR)/.ros_log \
	NUMBA_THREADING_LAYER=omp \
	OPENBLAS_NUM_THREADS=1

# The main job: the field-scale seawall (config/seawall_overflow_twin.yaml) driven offline by the
# Kamaishi 2011 tsunami record (bags/kamaishi_2011), for the 30 s of the record in which the sea
# rises over the 6 m crest (1465-1495 s after the earthquake; peak 8.95 m at 1535 s), recorded
# as MCAP and Rerun. DEMO_WINDOW= runs the whole 3.2-hour record (not timed; far longer).
DEMO_WINDOW ?= --bag-start 1465 --duration 30

# The main job through the ROS 2 node: isph-twin node (seawall twin, realtime pacing,
# ROS_DOMAIN_ID 61 on localhost) fed by isph-twin replay of bags/kamaishi_2011 from 1465 s for
# 20 s of bag time; leaves out/main_job/{summary.json, mcap/, run.rrd, checkpoints/, *.log}.
MAIN_JOB_WINDOW ?= --start 1465 --duration 20

# The main job's window as a storm ensemble on a local Dask cluster (README, "Storm
# ensembles"): 3 bag starts x 3 level factors -> out/ensemble_kamaishi/{ensemble.json,
# kamaishi_band.png, kamaishi-NNN/}; run again to finish a cut-short ensemble.
ENSEMBLE_SPEC ?= config/ensemble_kamaishi.yaml
ENSEMBLE_OUT ?= out/ensemble_kamaishi

.PHONY: setup test demo demo-dam-break bench lint main-job ensemble

setup:
	bash scripts/setup_venv.sh

test: setup
	$(RUN_ENV) $(PY) -m pytest -q test

# isph-twin run exits 3 when the run completed but its state checks broke ("degraded", printed
# and in summary.json): the demos still count as run; any other failure stops make.
demo: setup
	$(RUN_ENV) $(VENV)/bin/isph-twin run seawall_overflow \
		--config config/seawall_overflow_twin.yaml --bag bags/kamaishi_2011 $(DEMO_WINDOW) \
		--mcap out/kamaishi/mcap --rerun out/kamaishi/run.rrd --out out/kamaishi \
		|| [ $$? -eq 3 ]

demo-dam-break: setup
	$(RUN_ENV) $(VENV)/bin/isph-twin run dam_break --out out/dam_break || [ $$? -eq 3 ]

main-job: setup
	$(RUN_ENV) $(PY) scripts/main_job.py --out out/main_job $(MAIN_JOB_WINDOW)

ensemble: setup
	$(RUN_ENV) $(VENV)/bin/isph-twin ensemble $(ENSEMBLE_SPEC) --out $(ENSEMBLE_OUT)

bench: setup
	$(RUN_ENV) $(VENV)/bin/isph-twin bench --json

lint: setup
	$(VENV)/bin/flake8 isph_twin test setup.py
	$(VENV)/bin/lint-imports --config .importlinter
