"""Built-in primary simulations, so the whole pipeline runs with nothing else installed.

- ``grid``: an Eulerian liquid-gas drift-flux mixture solver on a MAC grid;
- ``sph``: a mixture-model multi-fluid SPH (WCSPH or DFSPH pressure) with gas sources;
- ``synthetic``: an analytic swirling bubbly flow (benchmarks);
- ``driver``: the one frame/checkpoint loop and the ``PrimarySolver`` protocol.
"""
