# One virtual environment per clone (.venv), created on first use.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# The pinned CPU build of torch (on this lab's disk; downloaded elsewhere).
# Override e.g. `make TORCH_SPEC="torch==2.13.0 --index-url ..."` or TORCH_SPEC= to keep yours.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed

.PHONY: install demo test docs bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/pip install -q $(TORCH_SPEC)
	$(BIN)/pip install -q -e ".[dev,docs]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/avid-rl

test: $(STAMP)
	$(BIN)/ruff check avid_rl tests benchmarks launch
	$(BIN)/lint-imports
	$(BIN)/mkdocs build --strict --site-dir $$(mktemp -d)  # no --quiet: it hides the warnings strict counts
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest

# the documentation site, API reference from the docstrings included, into site/
docs: $(STAMP)
	$(BIN)/mkdocs build --strict

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) outputs multirun site .pytest_cache
