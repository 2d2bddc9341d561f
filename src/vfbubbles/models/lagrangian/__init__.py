"""The Lagrangian bubble model (paper Sec. 4.1): Eq. 5 (bubble estimate at a particle), Eq. 6
(volume change), Eqs. 7-8 (spawning where gas is short), medium and large bubbles by particle.

``model`` orchestrates the steps, ``segment`` holds the particles between two frames,
``workspace`` the scan scratch, ``kernels`` the numba kernels, ``reference`` the plain-NumPy
references.
"""
