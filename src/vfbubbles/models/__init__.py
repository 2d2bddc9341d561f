"""The secondary bubble simulations: the paper's method.

- ``base``: the contract both models share (``BubbleModel`` protocol, ``FrameResult``, the
  ``stats.csv`` row, parameter checks); Eq. 1 is what both enforce;
- ``eulerian``: grid data, Sec. 4.2 and Algorithm 1 (Eqs. 9 and 10);
- ``lagrangian``: particle data, Sec. 4.1 (Eqs. 5-8);
- ``coupled``: the Lagrangian model stepped inside a primary solver's loop;
- ``bubbles``: the bubbles' struct-of-arrays state.
"""
