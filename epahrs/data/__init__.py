"""Logs in and out: the readers (CSV with its vendor columns, BROAD HDF5, ROS bags),
the simulator and its scenarios, the disturbances added to a log, and the CSV a run
writes. Nothing here needs a model."""
