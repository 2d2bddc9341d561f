"""OpenFOAM cases as grid frame sequences, read with foamlib (``OpenFOAMCase``).

What a case may be (``docs/openfoam.md`` has the table of the tutorial runs each is tested on):

- Solver families (``families``): Euler-Euler (twoPhaseEulerFoam, reactingTwoPhaseEulerFoam,
  multiphaseEulerFoam, reactingMultiphaseEulerFoam: ``alpha.<phase>`` and ``U.<phase>`` per
  phase), VOF (interFoam, interIsoFoam, multiphaseInterFoam: any number of phases, one mixture
  ``U``), compressible VOF (compressibleInterFoam, compressibleMultiphaseInterFoam) and
  drift-flux (driftFluxFoam, where the dispersed phase is a gas). The gas is the lightest phase
  at the first frame unless named; every other phase is liquid, and bubbles live in all of them.
- Densities (``thermo``): rhoConst, perfectFluid, perfectGas, incompressiblePerfectGas,
  adiabaticPerfectFluid, Boussinesq and rPolynomial, of pure phases or of species mixtures
  (``multiComponentMixture``, ``reactingMixture``: by the species' molar masses and mass
  fractions, or the density field the solver wrote); or ``rho`` of ``transportProperties``.
- Dictionaries (``dictionaries``): as OpenFOAM reads them, ``#include``, ``#includeEtc``,
  macros, regex keywords, ``#inputMode``, ``#remove``; ``#calc`` and ``#codeStream`` refused.
- Storage (``storage``, ``polymesh``): ASCII or binary, compressed or not, reconstructed or
  decomposed (``processor*/``, read through ``cellProcAddressing``) or both.
- Round-off (``fractions``): fractions a little outside [0, 1], or summing a little off 1, are
  clipped or renormalised and counted (``GridFrame.clipped_cells``); beyond the tolerance the
  frame is refused.
- Bubble diameters: ``d.<gas>`` (IATE, population balance) into ``GridFrame.cell_diameter``.

Time index ``i`` is the i-th stored time in increasing order (``0`` is index 0). Fields are
read one frame at a time; uniform fields are broadcast; the mesh is mapped onto a uniform grid
exactly where it is one, resampled conservatively otherwise (``vfbubbles.io.readers.mesh``).
"""

from vfbubbles.io.readers.openfoam.case import OpenFOAMCase, is_openfoam_case
from vfbubbles.io.readers.openfoam.fractions import FRACTION_TOLERANCE
from vfbubbles.io.readers.openfoam.thermo import R_UNIVERSAL

__all__ = ["FRACTION_TOLERANCE", "R_UNIVERSAL", "OpenFOAMCase", "is_openfoam_case"]
