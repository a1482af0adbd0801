# Two commands from a fresh clone: `make demo` and `make test` (README).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv demo test test-long bench soak clean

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

# the tests marked long (realtime fault runs, 20 lockstep bags, more arms and demos)
test-long: $(STAMP)
	$(BIN)/python -m pytest -q -rxs -m long

bench: $(STAMP)
	$(BIN)/pip install -q -e '.[ros,test,bench]'
	$(BIN)/python -m benchmarks

# 10 minutes of the two-link CT loop at 1 kHz in realtime (recorder, telemetry), then a bare echo
soak: $(STAMP)
	$(BIN)/python -m benchmarks.soak --duration 600 --echo 45

clean:
	rm -rf build install log .pytest_cache
