# The two entry points of the project: `make demo` and `make test`.
# Each creates the virtual environment and installs the project on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test reproduce bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/orthosis demo

# The browser tests run in a pytest process of their own: Playwright's sync API keeps an
# event loop on the main thread, which later asyncio.run() calls would trip over.
test: $(STAMP)
	bash .ci/install-system-packages.sh
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy control_core sessions server orthosis benchmarks
	$(VENV)/bin/pytest -m "not browser" --ignore=tests/browser
	$(VENV)/bin/pytest -m browser tests/browser

reproduce: $(STAMP)
	$(VENV)/bin/orthosis reproduce --out out/reproduce

bench: $(STAMP)
	for b in benchmarks/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
