# Two commands matter: `make demo` and `make test`. Every target sets the workspace up first
# (tools/bootstrap.sh: .venv, pinned dependencies, colcon build; a no-op when nothing changed).
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
ENV := source tools/env.sh

.PHONY: setup test lint demo clean

setup:
	@tools/bootstrap.sh

# Lint first: a lint error fails in seconds, not after the ten minutes of tests.
test: setup
	@$(ENV) && ruff check .
	@$(ENV) && python -m pytest

lint: setup
	@$(ENV) && ruff check .

# One simulated closed-loop episode of the whole graph (bridge, camera_ingest, estimator,
# planner), judged on ground truth; pictures go to demo_*.png. Options: DEMO_ARGS="--seed 3".
demo: setup
	@$(ENV) && push_demo $(DEMO_ARGS)

clean:
	rm -rf build install log
