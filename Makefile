# The entry points of the project: `make demo`, `make test`, `make check`.
# Everything is installed from the lock (uv.lock, with the hash of every file) and
# nothing else: uv itself comes from .ci/uv-requirements.txt (pinned, hashed), then
# `uv sync --locked` installs exactly the locked versions, and refuses when uv.lock
# no longer matches pyproject.toml. `make lock` updates the lock (see the README).
VENV ?= .venv
PYTHON ?= python3.11
UV_TOOL := .uv-tool
UV := $(UV_TOOL)/bin/uv
PY := $(VENV)/bin/python
DEMO_STAMP := $(VENV)/.demo-stamp
DEV_STAMP := $(VENV)/.dev-stamp
# Parallel test processes (pytest-xdist); the browser tests run in a pytest process of their own.
TEST_WORKERS ?= 3
BROWSER_WORKERS ?= 2

# One BLAS thread, as the orthosis command sets for itself (orthosis/__init__.py): the
# tests run the server inside pytest, and a fork while OpenBLAS's threads were busy hung.
export OPENBLAS_NUM_THREADS := 1
export UV_PROJECT_ENVIRONMENT := $(VENV)
export UV_PYTHON_DOWNLOADS := never
export UV_PYTHON := $(PYTHON)

.PHONY: demo test check lock third-party reproduce bench clean

$(UV): .ci/uv-requirements.txt
	$(PYTHON) -m venv $(UV_TOOL)
	$(UV_TOOL)/bin/pip install -q --require-hashes -r .ci/uv-requirements.txt
	touch $(UV)

# The demo needs the default install only (no extras); a venv that already has the
# development install keeps it (--inexact).
$(DEMO_STAMP): $(UV) uv.lock pyproject.toml
	$(UV) sync --locked --inexact
	touch $(DEMO_STAMP)

$(DEV_STAMP): $(UV) uv.lock pyproject.toml
	$(UV) sync --locked --extra dev
	touch $(DEV_STAMP) $(DEMO_STAMP)

demo: $(DEMO_STAMP)
	$(VENV)/bin/orthosis demo

# Lint, format and type checks alone, and the list of third-party software against the lock.
check: $(DEV_STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy control_core sessions paper sweeps server orthosis testbed benchmarks
	$(PY) .ci/third_party.py --check docs/third-party.md

# The browser tests run in a pytest process of their own: Playwright's sync API keeps an
# event loop on the main thread, which later asyncio.run() calls would trip over.
# The batch kernel is compiled once before the workers start (each would compile it anew).
test: check
	bash .ci/install-system-packages.sh
	$(PY) -m control_core.batch.compile_kernels
	$(VENV)/bin/pytest -m "not browser" --ignore=tests/browser -n $(TEST_WORKERS) --dist loadfile
	$(VENV)/bin/pytest -m "browser and not alone" tests/browser -n $(BROWSER_WORKERS) --dist loadfile
	$(VENV)/bin/pytest -m "browser and alone" tests/browser -n 0

# Re-resolve every dependency to its newest allowed version, install it and rewrite the
# list of third-party software; commit uv.lock and docs/third-party.md together.
lock: $(UV)
	$(UV) lock --upgrade
	$(UV) sync --locked --extra dev
	touch $(DEV_STAMP) $(DEMO_STAMP)
	$(PY) .ci/third_party.py --write docs/third-party.md

third-party: $(DEV_STAMP)
	$(PY) .ci/third_party.py --write docs/third-party.md

reproduce: $(DEMO_STAMP)
	$(VENV)/bin/orthosis reproduce --out out/reproduce

bench: $(DEV_STAMP)
	for b in benchmarks/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) $(UV_TOOL) out .pytest_cache .mypy_cache .ruff_cache
