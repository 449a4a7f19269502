# Every target runs through docker/run: natively on a host that already has dolfinx 0.9 and the
# packages of docker/packages.txt, otherwise in the cached mmdebstrap+bwrap trixie rootfs (built on
# first use, ~2 min).  See docs/environment.md.
RUN := docker/run
# Tests marked "slow" are excluded from make test (pyproject.toml); run them with
#   docker/run python3 -m pytest -q -m slow tests
PYTEST := python3 -m pytest -q

.PHONY: test test-serial test-mpi test-launcher test-next lint demo demo-long bench shell env

test: test-serial test-mpi test-launcher

# One pytest-xdist worker more than there are cores: with one a core, 10 % of the cores' time idled (tests that
# wait on a subprocess, a lock or a stalled rank), with one more 1 %: 148 -> 130 s warm on 2 cores. Whole files
# to a worker (--dist loadfile: a file's module fixtures are built once, and its tests share their compiled
# forms); docs/environment.md#test-times.  WORKERS=N to choose.
WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))
test-serial:
	$(RUN) $(PYTEST) -p no:cacheprovider -n $(WORKERS) --dist loadfile -m "not slow" tests

# Tests marked "mpi" again under 2 ranks.  pytest exits 5 when it collects no test: not a failure.
test-mpi:
	$(RUN) mpirun -n 2 bash -c '$(PYTEST) -p no:cacheprovider -m "mpi and not slow" tests; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "no mpi-marked tests collected"; rc=0; fi; exit $$rc'

# docker/run itself, from the host (not through docker/run): a SIGKILL of the launcher's process group leaves
# no process of the run behind, serially and under mpirun -n 2; concurrent calls do not collide (~5 s).
test-launcher:
	bash tests/launcher/check.sh

# The same suite in docker/run's second environment: Debian unstable ("sid", dolfinx 0.10+, from
# docker/packages-next.txt; built on first use, ~3 min).  A forward-compatibility check, not part of test.
test-next:
	BONE_DOLFINX_ENV=next $(MAKE) test-serial test-mpi test-launcher

# ruff (pinned in docker/requirements-tools.txt; configuration in pyproject.toml [tool.ruff]).
lint:
	$(RUN) ruff check .

# The humerus and the lecture demos, each timed (README.md: what it shows, how long it takes).
demo:
	$(RUN) bash demos/run_all.sh

# The demos too long for make demo (docs/demos.md): the Weinans plate as published (40 x 40) with its mesh
# study 20/40/80, where the explicit runs of the two unstable laws stop early on 80 x 80 (expected).
demo-long:
	$(RUN) python3 demos/weinans_plate.py --out results/demos/weinans_plate

bench:
	$(RUN) python3 benchmarks/run.py

shell:
	$(RUN) bash

env:
	$(RUN) true
