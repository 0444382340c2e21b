# make run   : the reference program at its defaults (CPU) -> outputs/ch1.4-diffusion/
# make test  : the whole test suite plus the page's drift checks
# make bench : speed and memory benchmarks (medians), never part of `make test`
# make setup : only the pinned .venv (what run/test/bench build first; the autograder's setup.sh uses it)
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell sha256sum requirements.lock | cut -c1-12)

.PHONY: setup run test bench lint browser clean

$(STAMP): requirements.lock
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# Everything pinned, transitive dependencies included; --no-deps skips the resolver.
	$(PY) -m pip install -q --no-deps -r requirements.lock
	# lerobot's declared pins conflict with torch 2.14.1: install it on its own, without them.
	$(PY) -m pip install -q --no-deps lerobot==0.4.4
	@rm -f $(VENV)/.installed-*
	@touch $@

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
	$(PY) -m pytest tests -q
	$(PY) -m site_render check

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf outputs build
