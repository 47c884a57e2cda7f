# crjax: every target sets up .venv in the repo root by itself (make setup).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DATA ?= data
OUT ?= out
CONFIG ?= experiments/configs/cpu/remote_classification.json
RUN ?= out/train/remote_classification

.PHONY: setup lint test demo data train paper eval bench docs clean

$(STAMP): pyproject.toml Makefile
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "crjax needs Python >= 3.11"'
	@# a .venv left without pip (its creation interrupted) is made again
	@$(PY) -m pip --version >/dev/null 2>&1 || $(PYTHON) -m venv --clear $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet --no-compile -e '.[dev]'
	@# byte-compiled once, on every core: where PYTHONDONTWRITEBYTECODE is set, no process
	@# would ever write a .pyc, and each would compile jax, flax, scipy... again (5-6 s a process)
	$(PY) -m compileall -q -j 0 $(VENV)/lib src >/dev/null || echo 'some files did not byte-compile'
	@touch $(STAMP)

setup: $(STAMP)

lint: setup
	$(PY) -m ruff check src tests

# lints first: a lint error fails the target (and CI) before the tests run
test: setup lint
	$(PY) -m pytest -n 2 --reruns 1 --only-rerun "crashed while running" --durations=10 tests

demo: setup
	$(PY) -m crjax demo $(OUT)/demo $(if $(FORCE),--force,)

data: setup
	$(PY) -m crjax data $(DATA) $(ARGS)

# generates (or verifies) the default dataset first, then trains; re-run to resume
train: setup
	$(PY) -m crjax data $(DATA)
	$(PY) -m crjax train --config $(CONFIG) --data $(DATA) $(if $(FORCE),--force,) $(ARGS)

# evaluates the latest checkpoint of $(RUN) on the test split of $(DATA)
eval: setup
	$(PY) -m crjax eval --workdir $(RUN) --data $(DATA) $(ARGS)

# the whole reduced-scale suite (about 2.5 h on 2 cores); re-run to resume
paper: setup
	$(PY) -m crjax paper $(OUT)/paper --scale $(or $(SCALE),cpu) $(ARGS)

bench: setup
	$(PY) -m crjax.bench --out $(OUT)/bench.json

# the documentation site (docs/ and the API reference from the docstrings) in site/;
# any warning is an error
docs: setup
	$(PY) -m mkdocs build --strict

clean:
	rm -rf $(VENV) .cache .pytest_cache site
