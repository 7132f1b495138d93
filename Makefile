# Each target sets itself up: it makes .venv if missing and installs the project into it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup run test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	$(BIN)/python -c 'from services.tasks.docking import warm_up; warm_up()'  # numba's cache, once
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/enact up

# Two workers, a test file each at a time (a file's module fixtures stay on one worker); most
# tests wait on Zenoh and HTTP, so a 2-core machine runs two at once in little more than one's time.
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/enact bench runtime

clean:
	rm -rf $(VENV) build *.egg-info
