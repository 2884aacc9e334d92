"""Pure placement logic: numpy/opencv/open3d/fcl in, results out.

No web, no MAVLink, no global state. Model backends (pipeline.localize.editors/pointers)
are the one place here that does HTTP, behind the Localizer interface.
"""
