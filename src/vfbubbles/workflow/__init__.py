"""The stages put together: what the command line calls.

- ``pipeline``: bubbles for a stored simulation (``add_bubbles``, ``run_bubbles``);
- ``bubble_frames``: the one loop that writes a model's frames, offline or coupled;
- ``outputs``: the per-frame meshes beside the bubbles;
- ``scene`` and ``scene_run``: TOML scenes of the built-in solvers, run end to end;
- ``config``: bubble-model parameters from TOML.
"""
