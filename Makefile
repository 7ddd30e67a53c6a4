# vmfcontact: the two commands. Both set up a fresh machine first (scripts/setup.sh is idempotent).
PY := .venv/bin/python

.PHONY: setup demo test selfcheck clean

setup:
	bash scripts/setup.sh

## demo: set up, then run the main job on a small CPU default: generate a small dataset, train a small
## PointNeXt with the Bayesian loss, evaluate it (in-distribution and OOD), print the metrics, clear 4 bins
demo: setup
	$(PY) -m vmfcontact.selfcheck
	$(PY) train.py experiment=demo

## test: set up, then check the format and lint (ruff) and run the whole test suite
test: setup
	$(PY) -m ruff format --check .
	$(PY) -m ruff check .
	$(PY) -m pytest

selfcheck: setup
	$(PY) -m vmfcontact.selfcheck

clean:
	rm -rf .venv outputs multirun .pytest_cache
