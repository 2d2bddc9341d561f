"""Files in and out.

- ``readers``: frame sequences from OpenFOAM, VTK/EnSight, particle files and our cache;
- ``cache``: the Zarr frame cache the built-in solvers write;
- ``ply``: bubble and mesh PLY files, ``stats.csv``, atomic writes;
- ``usd``: one USD stage for a whole run;
- ``runfolder``: the layout of a run folder, every name spelled once.
"""
