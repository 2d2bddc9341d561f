"""Pictures of a run: the camera, pyvista frames (``render``), the video and the statistics plot."""
