# Set-up and entry points. Needs only Python 3.11+ and make.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test bench docs clean browser

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "pamarm needs Python 3.11 or newer"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pamarm reproduce --out results --overwrite

# the documentation site into site/, with the tutorials run (tests/test_docs.py builds it strictly)
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 PAMARM_DOCS_EXECUTE=true $(VENV)/bin/mkdocs build --strict

test: $(STAMP) browser
	$(PY) -m pytest -q

# The browser tests (tests/test_explore_browser.py) drive Debian's chromium. As root with apt-get it
# is installed here; otherwise those tests are skipped with the reason (in CI they fail instead).
CHROMIUM := /usr/bin/chromium
browser:
	@if [ -x $(CHROMIUM) ]; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing Debian's chromium for the browser tests"; \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null; } \
			|| echo "make: chromium could not be installed; the browser tests will be skipped (failed in CI)"; \
	else \
		echo "make: no $(CHROMIUM), and installing it needs root and apt-get: the browser tests will be skipped"; \
	fi

# speed on this machine (benchmarks/README.md): pamarm bench, then the 10,000-case Monte Carlo
bench: $(STAMP)
	$(VENV)/bin/pamarm bench
	$(PY) benchmarks/monte_carlo.py --cases 1000 10000

clean:
	rm -rf $(VENV) results site .pytest_cache
