# Two entry points for a fresh machine with Python 3.11+ and make:
#   make run [TASK=grasp] [ARGS="--quick"]   and   make test
# Both install the locked versions (requirements-lock.txt: the project, its dev extra and every
# transitive dependency, pinned for Python 3.11 on x86_64 Linux), then cia-jax itself on top
# without resolving anything again. `make lock` refreshes the lock to the newest versions.
PYTHON ?= python3
VENV ?= .venv
TASK ?= grasp
ARGS ?=
BIN := $(VENV)/bin
LOCK := requirements-lock.txt
LOCK_CMD := uv pip compile pyproject.toml --extra dev --python-version 3.11 \
	--python-platform x86_64-unknown-linux-gnu -o $(LOCK)

.PHONY: run test lint lock clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

$(VENV)/.installed: pyproject.toml $(LOCK) | $(BIN)/python
	$(BIN)/python -m pip install -r $(LOCK)
	$(BIN)/python -m pip install -e . --no-deps
	touch $@

run: $(VENV)/.installed
	$(BIN)/python -m experiments.run $(TASK) $(ARGS)

test: $(VENV)/.installed
	$(BIN)/python -m pytest --durations=20 $(PYTEST_ARGS)

# Re-resolves every dependency to its newest release (torch, the `bench` extra, stays out).
# Run `make test` on the new lock before committing it, and update the README's versions.
lock: | $(BIN)/python
	$(BIN)/python -m pip install uv
	$(BIN)/python -m $(LOCK_CMD) --upgrade

lint: $(VENV)/.installed
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	@! grep -rn --include='*.py' -e '# fmt: skip' -e '# fmt: off' cia_jax experiments benchmarks tests \
		|| (echo 'lint: ruff formats the whole tree; remove the # fmt: skip / off above' && false)

clean:
	rm -rf $(VENV) .pytest_cache
