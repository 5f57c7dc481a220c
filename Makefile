# Two commands do all set-up on a fresh clone:
#   make demo   creates .venv if missing, installs jaxsim, runs the main job
#   make test   creates .venv if missing, installs jaxsim with test extras, runs the tests
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: demo test install clean browser

$(VENV)/.base:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	touch $@

$(VENV)/.installed: $(VENV)/.base pyproject.toml
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.base pyproject.toml
	$(PY) -m pip install -q -e '.[test]'
	touch $@

install: $(VENV)/.installed

# The main job: the paper's scenario (a), 10 steps on flat ground waving the right hand.
demo: $(VENV)/.installed
	$(PY) -m jaxsim walk --terrain flat --steps 10 --wave-hand --out runs/demo

# The viewer's tests drive a headless chromium through playwright (no browser download):
# $(JAXSIM_CHROMIUM), `chromium` or `chromium-browser` on PATH. Root without one gets
# Debian's chromium installed (the CI path); any other user gets one line saying what to
# install, and the suite still runs, with the browser tests failing by name.
browser:
	@if [ -n "$$JAXSIM_CHROMIUM" ] || command -v chromium >/dev/null 2>&1 || \
	    command -v chromium-browser >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  export DEBIAN_FRONTEND=noninteractive; \
	  apt-get update -qq && apt-get install -y -qq chromium >/dev/null; \
	else echo "make browser: no chromium found; install chromium (or set JAXSIM_CHROMIUM=/path/to/chromium) to run the viewer's browser tests" >&2; fi

# Two pytest-xdist workers, one test file each at a time (a file's fixtures compile once):
# most of the suite's time is XLA compiling on one thread.
TEST_WORKERS ?= 2

test: $(VENV)/.installed-test browser
	JAXSIM_REQUIRE_BROWSER=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

clean:
	rm -rf $(VENV) runs .pytest_cache
