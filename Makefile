# humanav — two commands: `make demo` and `make test`. Both set up .venv idempotently.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test venv clean base-image image

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/humanav demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# Docker image without Docker Hub or the PyTorch index (PyPI + Debian only): deploy/README.md "Offline build"
base-image:
	bash deploy/base-image.sh

image:
	bash deploy/build-image.sh

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
