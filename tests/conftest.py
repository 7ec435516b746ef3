"""Test-session settings: the CUDA backend's tests run on Numba's CUDA simulator (no GPU
needed) unless NUMBA_ENABLE_CUDASIM=0 is set to test a real GPU.  Set before Numba loads."""
import functools
import os

import pytest

os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")


@pytest.fixture(scope="module")
def no_figures():
    """The run folders this module finishes in its own process get no figures (each costs
    about 3 s of Matplotlib): for modules that check none.  Every scenario's figures are
    checked where its runs draw them (test_impact_run, test_collision, test_compression,
    test_study, test_figures); runs in a subprocess or a Dask worker still draw theirs."""
    from adem.experiments import runs

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runs, "analyze_run", functools.partial(runs.analyze_run, plots=False))
        yield
