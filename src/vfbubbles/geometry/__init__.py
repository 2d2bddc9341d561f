"""Meshes made from the fields and the bubbles (paper Sec. 3.1).

- ``surfaces``: the liquid surface and large bubbles of grid data (marching cubes; by default at
  the large-category boundary ``c_g = theta2``);
- ``surfaces_sph``: the same for particle data, by anisotropic kernels (Yu and Turk 2013);
- ``large``: the large bubbles, the gas regions inside the liquid: found, tracked over frames,
  meshed as the liquid surface's cavities;
- ``foam``: bubbles in contact as power-diagram membranes (Busaryev et al. 2012).
"""
