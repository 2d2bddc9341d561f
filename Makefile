# make demo / make test / make bench: each creates .venv and installs into it when needed.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)

# Debian packages VTK (pyvista) needs to load headless: GL/EGL through Mesa's software renderer;
# libllvm19: the LLVM that Mitsuba 3's CPU variant (llvm_ad_rgb, render --final) compiles with.
SYSPKGS := libgl1 libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libxrender1 libllvm19

.PHONY: demo test bench lint clean sysdeps

sysdeps:
	@if command -v dpkg >/dev/null && ! dpkg -s $(SYSPKGS) >/dev/null 2>&1; then \
	  echo "installing system packages: $(SYSPKGS)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(SYSPKGS) >/dev/null; \
	fi

$(STAMP): pyproject.toml | sysdeps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@rm -f $(VENV)/.installed-*
	@touch $@

# Blender as a module, for tests/test_usd_blender.py only (make test, not make demo: 820 MB).
# bpy 5.0.1 asks for numpy<2 but imports, reads our stages and renders with numpy 2: --no-deps
# keeps the project's numpy.
BPY_STAMP := $(VENV)/.bpy-5.0.1
$(BPY_STAMP): $(STAMP)
	$(PY) -m pip install -q --no-deps 'bpy==5.0.1'
	@touch $@

demo: $(STAMP)
	$(VENV)/bin/vfbubbles demo --out out

test: $(STAMP) $(BPY_STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/eulerian_secondary.py
	$(PY) benchmarks/lagrangian_secondary.py

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

clean:
	rm -rf $(VENV) out
