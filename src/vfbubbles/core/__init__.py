"""What every stage shares: the data model and the paper's definitions.

- ``frames``: uniform grids, grid frames and particle frames (struct-of-arrays), ``FrameError``;
- ``phases``: phases, rest densities, volume and mass fractions (paper Sec. 3: ``c_k``);
- ``categories``: small, medium and large bubbles from ``theta1`` and ``theta2`` (Sec. 3.1);
- ``sph``: SPH smoothing kernels (``W`` of Eqs. 2-5) and the cell-grid neighbour search;
- ``params``: one mechanism for typed, documented, validated parameter tables;
- ``failures``: one line and an exit code for every failure; size bounds.
"""
