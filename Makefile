# make run   : the reference program at its defaults (CPU) -> outputs/ch1.4-diffusion/
# make test  : the whole test suite plus the page's drift checks
# make quick : the edit loop: the tests with no grading child, training run or browser (tests/conftest.py)
# make bench : speed and memory benchmarks (medians), never part of `make test`
# make lock  : regenerate requirements.lock and requirements-rerun.lock (uv, with hashes)
# make setup : only the pinned .venv (what run/test/bench build first; the autograder's setup.sh uses it)
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat requirements.lock pyproject.toml | sha256sum | cut -c1-12)
RERUN_STAMP := $(VENV)/.rerun-$(shell sha256sum requirements-rerun.lock | cut -c1-12)
UV_TARGET := --python-version 3.11 --python-platform x86_64-manylinux_2_28 --generate-hashes
LOCK_MAIN := $(VENV)/bin/uv pip compile pyproject.toml requirements-lerobot.in --extra test \
	--override lock-overrides.txt $(UV_TARGET) -o requirements.lock
LOCK_RERUN := $(VENV)/bin/uv pip compile requirements-rerun.in --constraint requirements.lock \
	$(UV_TARGET) -o requirements-rerun.lock
# What `pip check` reports because of the overrides (and nothing else may be reported).
OVERRIDDEN := ^(lerobot 0\.4\.4 has requirement (torch|torchvision)[<>=]|lerobot 0\.4\.4 requires (torchcodec|rerun-sdk), which is not installed)

.PHONY: setup run test quick bench lint browser clean lock

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# Every package pinned and hash-checked (requirements.lock: uv's resolution, with lerobot's
	# torch pins overridden, see lock-overrides.txt). --no-deps: pip's resolver would reject
	# exactly those overridden pins; the lock is already complete and consistent.
	$(PY) -m pip install -q --require-hashes --no-deps -r requirements.lock
	# The project itself, editable (the checkout's code is what runs), for its console scripts.
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	# pip check may disagree only where lock-overrides.txt says a pin is overridden.
	@if $(PY) -m pip check | grep -v -E "$(OVERRIDDEN)"; then \
	  echo "pip check: conflicts beyond those lock-overrides.txt declares (above)"; exit 1; fi
	@rm -f $(VENV)/.installed-*
	@touch $@

# The optional rerun extra (for --rerun and lerobot-dataset-viz), hash-checked on top of the lock.
$(RERUN_STAMP): $(STAMP) requirements-rerun.lock
	$(PY) -m pip install -q --require-hashes --no-deps -r requirements-rerun.lock
	@touch $@

# Regenerate the locks (after changing pyproject.toml or an input file); needs the test extra's uv.
lock: $(STAMP)
	$(LOCK_MAIN)
	$(LOCK_RERUN)

setup: $(STAMP)

run: $(STAMP)
	$(PY) reference/diffusion.py --seed 0 --device cpu --out outputs/ch1.4-diffusion

# Debian's chromium for the real-browser page test, and bubblewrap for the graders' sandbox
# (root: apt; otherwise they must be there).
browser:
	@{ command -v chromium >/dev/null && command -v bwrap >/dev/null; } || { [ "$$(id -u)" = 0 ] && \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium bubblewrap >/dev/null; } \
	  || { echo "missing: apt-get install chromium bubblewrap (the page test and the graders' sandbox need them)"; exit 2; }

test: $(STAMP) browser
	$(PY) -m pytest tests -q -n 2 --dist loadgroup
	$(PY) -m site_render check

quick: $(STAMP)
	Z2R_QUICK=1 $(PY) -m pytest tests -q -n 2 --dist loadgroup -m "not child and not training and not browser and not install"
	$(PY) -m site_render check

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP) $(RERUN_STAMP)
	$(PY) -m bench

clean:
	rm -rf outputs build
