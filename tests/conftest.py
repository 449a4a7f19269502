import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data"  # the shipped CC BY 3.0 surfaces (data/README.md)

# The tests' forms compiled at -O1 (tests/jit_options/dolfinx/dolfinx_jit_options.json): a cold suite is
# compile-bound (357 s at -O2, 303 s at -O1); runs keep dolfinx's -O2, whose kernels are 6-30 % faster
# (docs/environment.md#test-times). Set before any form is compiled (dolfinx reads its options once), and
# inherited by the tests' subprocesses; matplotlib keeps its own configuration directory.
os.environ.setdefault("MPLCONFIGDIR", str(Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config"))
                                          / "matplotlib"))
os.environ["XDG_CONFIG_HOME"] = str(REPO / "tests" / "jit_options")


@pytest.fixture(scope="session")
def data_dir():
    """The repository's data/ directory (always present in a clone)."""
    assert DATA.is_dir(), f"{DATA} missing: the repository's data/ directory ships with the clone"
    return DATA


def pytest_configure(config):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
