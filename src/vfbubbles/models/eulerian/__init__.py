"""The Eulerian bubble model (paper Sec. 4.2, Algorithm 1): Eq. 9 (volume change as a bubble
crosses cells), Eq. 10 (per-cell excess shared, deficit spawned), deletion and advection.

``model`` orchestrates, ``kernels`` holds the numba kernels, ``simd`` the vector advection,
``reference`` the plain-NumPy references the kernels are tested against.
"""
