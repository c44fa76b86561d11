# Set-up and checks. `make test` and `make demo` work on a fresh machine with only Python >= 3.10.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# Two stamps in the same venv: what the offline demo needs (the base dependencies, no torch, Ray or
# DA3), and on top of it what the whole suite needs (the extras below and the DA3 wheel).
DEMO_STAMP := $(VENV)/.tadreamer-demo
STAMP := $(VENV)/.tadreamer-test

.PHONY: test test-fast demo lint bench install install-demo install-da3 clean check-determinism ros

# The Depth Anything 3 wheel, installed without its declared dependencies (see pyproject's [da3]).
DA3_WHEEL := depth-anything-3==0.1.1

# Re-install when the project's metadata changes; otherwise reuse the environment (idempotent).
$(DEMO_STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $(DEMO_STAMP)

$(STAMP): $(DEMO_STAMP)
	$(PY) -m pip install --quiet -e ".[test,px4,da3,ray]"
	$(PY) -m pip install --quiet --no-deps "$(DA3_WHEEL)"
	touch $(STAMP)

# Everything the suite needs (make test does this first).
install: $(STAMP)

# Only what `make demo` needs.
install-demo: $(DEMO_STAMP)

# Depth Anything 3 into an existing environment: the [da3] extra, then the wheel with --no-deps.
install-da3:
	$(PY) -m pip install --quiet -e ".[da3]"
	$(PY) -m pip install --quiet --no-deps "$(DA3_WHEEL)"

test: $(STAMP)
	$(PY) -m pytest -q

# The suite without the tests marked slow (each over ~1.5 s, or a whole command run end to end).
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# A closed-loop mission offline on a simulated scenario with the sim backends (no key, GPU or
# network); prints the loop's outcome, the report's path and the ground-truth verdict (exit 0, reached
# or missed). `tadreamer demo --loop open` is the paper's one-shot pipeline. Installs only the base
# dependencies (no torch, Ray or DA3).
demo: $(DEMO_STAMP)
	$(PY) -m tadreamer demo

# ROS 1 for `tadreamer ros` (docs/ros.md): Debian's packages (apt, as root) when missing, then a check
# that the venv's Python imports them: Debian's Python is 3.11 like the venv's, and the node appends
# /usr/lib/python3/dist-packages to sys.path only when rospy is missing (the venv's packages still win).
ROS_DEBS := ros-core python3-rospy python3-rosbag python3-std-msgs python3-geometry-msgs \
	python3-nav-msgs python3-sensor-msgs python3-tf2-msgs python3-visualization-msgs
ros: $(STAMP)
	@dpkg -s $(ROS_DEBS) >/dev/null 2>&1 || { test "$$(id -u)" = 0 \
	  && DEBIAN_FRONTEND=noninteractive apt-get update -qq \
	  && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(ROS_DEBS) >/dev/null; } \
	  || { echo "make ros: as root, run: apt-get install $(ROS_DEBS)" >&2; exit 1; }
	$(PY) -c "from tadreamer.ros.node import import_rospy; print('rospy:', import_rospy().__file__)"

# ruff (the rules, then the layout: `ruff format .` fixes the latter), then the type checker
# (mypy: strict on the core, see [tool.mypy] in pyproject.toml).
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy

# Results must not depend on the CPU or the load: the determinism-sensitive tests and a fixed
# workload rerun under numpy's dispatch switches, older OpenBLAS kernels and CPU load (a few minutes).
check-determinism: $(STAMP)
	$(PY) tools/check_determinism.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build dist src/*.egg-info
