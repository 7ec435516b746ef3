"""adhesive-dem: granular mechanics of adhesive micrometre grains (SI units throughout)."""
import os as _os

# Numba picks TBB when a system libtbb exists; on small machines it was ~13x slower than
# OpenMP for our kernels (shared/architecture.md).  Choose OpenMP unless the user chose.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

__version__ = "0.1.0"

from .model.material import Material  # noqa: E402
from .state import Box, State  # noqa: E402

__all__ = ["Material", "Box", "State", "__version__"]

from .simulation import Simulation, SimulationUnstable  # noqa: E402

__all__ += ["Simulation", "SimulationUnstable"]

from . import analysis, build, io  # noqa: E402  (adem.io.read_lammps_data etc. after `import adem`)

__all__ += ["analysis", "build", "io"]
