# runecal: `make demo` sets up and runs the built-in example; `make test` sets up and runs the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?= -q

.PHONY: setup demo test bench clean

$(VENV)/.installed: pyproject.toml setup.py $(wildcard runecal/_native/*.c runecal/_native/*.h) scripts/setup_venv.sh scripts/find_python.sh
	@bash scripts/setup_venv.sh $(VENV)

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/runecal demo -o demo_out

test: setup
	$(PY) -m pytest $(PYTEST_ARGS)

bench: setup
	@for b in scripts/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) demo_out .pytest_cache
