# Two commands from a fresh clone: `make demo` and `make test` (README).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test bench clean

$(STAMP): setup.py package.xml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[ros,test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/fblin demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -rxs

bench: $(STAMP)
	$(BIN)/python -m fblin_ros.bench

clean:
	rm -rf build install log .pytest_cache
