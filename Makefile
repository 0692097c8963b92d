# kagura: two commands set up everything on a fresh Debian 12 machine.
#   make demo   builds .venv and runs the demo graphs on generated assets (results in out/)
#   make test   builds .venv and .venv-blender and runs the test suite
# Both install what is missing, Debian packages included (apt-get, as root or with sudo).

PYTHON ?= python3
VENV := .venv
BLENDER_VENV := .venv-blender
PY := $(VENV)/bin/python
KAGURA := $(VENV)/bin/kagura
# torch first, pinned: the local CPU wheel; any other spec pulls a multi-GB CUDA build
TORCH_SPEC ?= torch==2.13.0
BPY_SPEC ?= bpy==5.0.1
# chromium: the browser tests; iproute2: the Link test's loopback-only network; jackd2: a real
# virtual MIDI port for the port tests (this machine kind has no ALSA sequencer device)
APT_PACKAGES := python3-venv libgl1 libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 \
                libsm6 libice6 libxext6 libxcb1 chromium iproute2 jackd2
DEMO_GRAPHS ?= graphs/hello.yaml graphs/character_transfer.yaml graphs/singing_train.yaml graphs/singing_predict.yaml graphs/dance_mix.yaml
# live graphs, rendered --fast from recorded input (a performer runs them without --fast)
DEMO_LIVE_GRAPHS ?= graphs/singing_live.yaml graphs/dance_live.yaml
# real motion capture (CMU, Bandai Namco) mixed to a real song: run when the project's shared
# data is there (CI has it beside the clone; a user's clone does not, and the demo says so)
SHARED_DATA ?= ../shared/data
REAL_DANCE_GRAPH := graphs/dance_mix_real.yaml
# the performer shot, last: it composes the results of the three systems above
DEMO_SHOT_GRAPHS ?= graphs/performer.yaml
# the node cache is the CLI's own ($KAGURA_CACHE, else ~/.cache/kagura): a plain `kagura run`
# after `make demo` finds the demo's results (`kagura cache info` names the one in use)
export NUMBA_CACHE_DIR ?= $(CURDIR)/.cache/numba

.PHONY: demo farm-demo live-demo test bench deps clean

deps: .deps-stamp
.deps-stamp:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@touch $@

$(VENV)/.installed: pyproject.toml setup.py .deps-stamp
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[test]"
	@touch $@

$(BLENDER_VENV)/.installed: .deps-stamp
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install -q "$(BPY_SPEC)" usd-core
	@touch $@

demo: $(VENV)/.installed
	@for g in $(DEMO_GRAPHS); do \
	  echo "== kagura run $$g"; $(KAGURA) run $$g --out out -j 2 || exit 1; done
	@if [ -d "$(SHARED_DATA)/bvh" ] && [ -d "$(SHARED_DATA)/audio" ]; then \
	  echo "== kagura run $(REAL_DANCE_GRAPH) (real mocap and song from $(SHARED_DATA))"; \
	  $(KAGURA) run $(REAL_DANCE_GRAPH) --out out -j 2 --set data=$(abspath $(SHARED_DATA)) --set trials=100 || exit 1; \
	else echo "== skipping $(REAL_DANCE_GRAPH): no real mocap at $(SHARED_DATA) (make demo SHARED_DATA=DIR to point at it)"; fi
	@for g in $(DEMO_LIVE_GRAPHS); do \
	  echo "== kagura live $$g --fast"; $(KAGURA) live $$g --fast --out out -j 2 || exit 1; done
	@for g in $(DEMO_SHOT_GRAPHS); do \
	  echo "== kagura run $$g"; $(KAGURA) run $$g --out out -j 2 || exit 1; done
	@echo "demo results in out/ (the performer shot: out/performer/shot.usda)"

# the DanceDJ show in real time with its browser screen (open the URL it prints); Ctrl-C ends it
live-demo: $(VENV)/.installed
	$(KAGURA) live graphs/dance_live.yaml --out out

# the dance set at three tempi as one farm on a dask LocalCluster (after `make demo`: shared nodes come from the cache)
farm-demo: $(VENV)/.installed
	$(KAGURA) farm graphs/dance_mix.yaml --matrix graphs/dance_tempi.csv --set trials=40 --out out/farm/dance_tempi

test: $(VENV)/.installed $(BLENDER_VENV)/.installed
	$(PY) -m pytest -q -p no:cacheprovider tests

bench: $(VENV)/.installed
	@mkdir -p out/bench
	@for b in tests/benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b --json out/bench/$$(basename $$b .py).json || exit 1; done

clean:
	rm -rf out .cache .deps-stamp
