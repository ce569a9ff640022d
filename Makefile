# hygromorph: set-up, the default scene, tests and reference runs.
# `make run` and `make check` install what is missing first (`make setup`, idempotent).
SHELL := /bin/bash
VENV ?= .venv
PYTHON ?= python3
HYGROMORPH := $(VENV)/bin/hygromorph
# Debian's FreeFEM looks for plugins in the wrong place (docs/numerics.md); the driver sets these too.
export FF_LOADPATH := /usr/lib/freefem++
export FF_INCLUDEPATH := $(CURDIR)/edp
# FreeFEM and its plugins; OpenBLAS (single-threaded) for MUMPS's dense kernels instead of the
# reference BLAS (factorisations 2.2 times faster on the draft strip); the system libraries the
# gmsh wheel links (import gmsh fails without)
APT_PACKAGES := freefem++ libfreefem++ libopenblas0-serial libglu1-mesa libgl1 libxrender1 libxcursor1 libxft2 \
                libxinerama1 libfontconfig1
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup system run check references figures clean

setup: system $(VENV)/.installed

system:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "make setup: installing Debian packages:$$missing"; \
	  $(SUDO) apt-get update -q && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q $$missing; \
	fi
	@command -v FreeFem++ >/dev/null || { echo "make setup: FreeFem++ is still missing after apt-get" >&2; exit 1; }
	@test -f $(FF_LOADPATH)/MUMPS_seq.so || { echo "make setup: $(FF_LOADPATH)/MUMPS_seq.so missing (package libfreefem++)" >&2; exit 1; }

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -e '.[test]'
	$(VENV)/bin/python -c "import gmsh, meshio, numpy, pandas, matplotlib, pytest, distributed"
	touch $@

# Solves the default scene, the paper's Fig. 3(b).
run: setup
	$(HYGROMORPH) run cases/fig3b.toml --out results/fig3b

# All tests (regression scenes at draft quality, verification checks); never writes references.
# One pytest worker per core; tests that share a fixture's runs stay on one worker (conftest.py).
check: setup
	$(VENV)/bin/pytest -q -n auto --dist loadgroup --no-loadscope-reorder --durations=15 tests

# Regenerates the regression references in tests/references/ (review the diff before committing).
references: setup
	$(VENV)/bin/python -m hygromorph.references --out tests/references

# The paper's Figs. 3-5 as results/figures/fig3.png ... from the shipped scenes; runs found in results/
# with the same scene hash are reused. QUALITY=draft for a quick look (default: each scene's own).
figures: setup
	$(HYGROMORPH) figures --out results/figures --from results $(if $(QUALITY),--quality $(QUALITY))

# Accuracy versus wall time on every paper scene: the `clamp` ladder (the presets, and P3 refined
# along the length, across the width, both at once and through the layers on a mesh graded
# towards the clamp, across the width on rows graded towards the free edges, and the grading
# itself) on Figs. 3 and 4, the same on uniform rows along the length (`coil`) on the coils of
# Fig. 5, the presets on Figs. 6 and 7 (quasi-static; measured against Figs. 4(b) and 5(a), the
# steady states their ramps end at), and a coupled transient on a short strip (`coupled`:
# slow-wetting on 10 mm x 2 mm at t = 5 s, refined in time, length, width and thickness);
# then their converged values and preset runs into tests/references/converged.csv and
# presets.csv (review the diff before committing them; tests/test_presets.py holds the presets to
# their promises), and the table of docs/performance.md on stdout. A benchmark, not a test: about
# 5 hours on 2 cores (the coupled study 2 of them), one run at a time so that wall times are not
# disturbed; resumable (rerun it).
ACCURACY_CLAMP := fig3a fig3b fig3c fig4a fig4b fig4c
ACCURACY_COIL := fig5a fig5b
.PHONY: accuracy
accuracy: setup
	for s in $(ACCURACY_CLAMP); do $(HYGROMORPH) accuracy cases/$$s.toml --out results/accuracy/$$s --ladder clamp || exit 1; done
	for s in $(ACCURACY_COIL); do $(HYGROMORPH) accuracy cases/$$s.toml --out results/accuracy/$$s --ladder coil || exit 1; done
	for s in fig6 fig7; do $(HYGROMORPH) accuracy cases/$$s.toml --out results/accuracy/$$s --ladder presets || exit 1; done
	$(HYGROMORPH) accuracy cases/slow-wetting.toml --out results/accuracy/slow-wetting-short --ladder coupled \
		--set geometry.length=0.01 --set geometry.width=0.002 --set load.end_time=5.0
	$(VENV)/bin/python -m hygromorph.references --converged-from results/accuracy
	$(VENV)/bin/python -m hygromorph.accuracy_report results/accuracy/*/ --ends-at fig6=fig4b --ends-at fig7=fig5a

# Where a steady solve spends its time: mesh ladders (P2, P3) on Figs. 3(a), 3(b) and 5(a) and a
# nested P2 run of a few hundred thousand dofs; bench/results.csv and bench/scaling.png. A benchmark,
# not a test: about 30 minutes on 2 cores, the 459k-dof level 11 of them (docs/performance.md); one run at a
# time; resumable (rerun it). LADDER=quick: 4 minutes; LADDER=standard: standard's uniform mesh on
# the eight steady paper scenes; LADDER=start: the standard preset as it resolves today, from the
# reduced model (the default) and from the load path (9 minutes); LADDER=fine: their fine preset;
# LADDER=large: the levels of 60k dofs and more (assembly against factorisation); LADDER=coupled:
# transient cost (issue 25) of
# slow-wetting, the coupled hard cases step and diffusion-slow, and Figs. 6 and 7 forced coupled,
# at draft and standard with BDF1 and BDF2, beside a time reference and the quasi-static paths
# of the three (bench/coupled/results.csv, lag.csv; about 1.5 h, docs/transient.md). A
# LADDER other than the full one writes bench/LADDER/.
.PHONY: bench
bench: setup
	$(VENV)/bin/python -m hygromorph.bench --out bench$(if $(LADDER),/$(LADDER)) $(if $(LADDER),--ladder $(LADDER))

# The hard cases of cases/hard/ at draft and standard quality into results/hard/hard.csv; fails when
# one does not converge, moves between the two levels by more than its stated tolerance, or (with the
# self-contact) enters itself deeper than 1 % of its thickness. make check
# runs the cheapest of them (tests/test_hard.py). Hours on 2 cores; resumable (rerun it).
.PHONY: hard
hard: setup
	$(VENV)/bin/python -m hygromorph.hard --out results/hard --levels draft,standard

clean:
	rm -rf results .pytest_cache
