"""Meshes made from the fields and the bubbles (paper Sec. 3.1).

- ``surfaces``: the liquid surface and large bubbles of grid data (marching cubes);
- ``surfaces_sph``: the same for particle data, by anisotropic kernels (Yu and Turk 2013);
- ``foam``: bubbles in contact as power-diagram membranes (Busaryev et al. 2012).
"""
