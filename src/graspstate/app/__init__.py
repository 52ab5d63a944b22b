"""The main job and its report: the pipeline that drives sim, training and control (the top layer)."""
