# Every target creates .venv from pyproject.toml when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
JOBS   ?= 2
ARGS   ?=
AUDIT_METHODS ?= neum,clf-dm,tau-seds,cdsp,seds,fdm-ds,icnn-ds,nilc-ds,linear

.PHONY: venv browser test lint table1 figures sweep ranking matrix bench audit robot run-example clean-venv

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

venv: $(STAMP)

# the HTML report's test runs in headless Chromium (Debian's packages; installed when missing)
browser:
	@{ command -v chromium && command -v chromedriver; } >/dev/null || \
		(apt-get update -qq && apt-get install -y -qq chromium chromium-driver)

test: $(STAMP) browser
	$(PY) -m ruff check .
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check .

# Table I (paper protocol): tables/table1.csv, tables/table1.tex, figures/table1_reproductions.*
table1: $(STAMP)
	$(PY) -m dsbench study table1 -j $(JOBS) $(ARGS)

# Figs. 10-12 (and their tables): E1/E2 bars, energy contours, reproductions; then the PA's own
# Figs. 9 (all 30 shapes), 13 (position constraint), 14 (fields, every learner), 19 (7-D joints),
# 15 (one-shot against full learning); the accuracy-convergence trade-off of every learner
figures: $(STAMP)
	@status=0; for s in fig10 table1 fig9 fig13 fig14 fig19 fig15 tradeoff; do \
		$(PY) -m dsbench study $$s -j $(JOBS) $(ARGS) || status=$$?; \
	done; exit $$status

# every learner on every LASA shape and synthetic set, with a summary and a ranking
sweep: $(STAMP)
	$(PY) -m dsbench study sweep -j $(JOBS) $(ARGS)

# every learner on every case, in-sample (5 seeds) and held out (every leave-one-demo-out fold):
# rank tests, CD diagrams and bootstrap intervals (docs/ranking.md; thousands of jobs)
ranking: $(STAMP)
	$(PY) -m dsbench study ranking -j $(JOBS) $(ARGS)

# the full matrix: the ranking's jobs plus the full-size audit of seed 0 in-sample, stage by stage
# (resumable: every finished job is cached); per-stage times in tables/matrix_stages.csv
matrix: $(STAMP)
	$(PY) -m dsbench study matrix -j $(JOBS) $(ARGS)

# performance figures for docs/performance.md (benchmark scripts, never timed tests)
bench: $(STAMP)
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/control_step.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/neum_control_step.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/neum_solvers.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/scaling.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/profile_slowest.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/fit_time.py
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/audit_cost.py
	$(PY) benchmarks/runner_speed.py table1

# stability and off-demo audit of every learner on the six Table I cases
audit: $(STAMP)
	$(PY) -m dsbench audit --methods $(AUDIT_METHODS) \
		--cases BendedLine,DoubleBendedLine,JShape_2,Leaf_1,Leaf_2,Snake -j $(JOBS) $(ARGS)

# Sec. VI in simulation: the study robot, every learner closing the loop on the simulated iiwa
# (docs/robot.md): tables/robot.csv, tables/robot_runs.csv, figures/robot_assembly.*, figures/robot_scan.*
robot: $(STAMP)
	$(PY) -m dsbench study robot -j $(JOBS) $(ARGS)

run-example: $(STAMP)
	$(PY) -m dsbench run --methods linear,quadratic --cases Snake

clean-venv:
	rm -rf $(VENV)
