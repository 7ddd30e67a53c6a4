# vmfcontact: the two commands. Both set up a fresh machine first (scripts/setup.sh is idempotent).
PY := .venv/bin/python

.PHONY: setup demo test selfcheck clean

setup:
	bash scripts/setup.sh

## demo: set up, then run the main job on a small CPU default
demo: setup
	$(PY) -m vmfcontact.selfcheck

## test: set up, then run the whole test suite
test: setup
	$(PY) -m pytest

selfcheck: setup
	$(PY) -m vmfcontact.selfcheck

clean:
	rm -rf .venv outputs multirun .pytest_cache
