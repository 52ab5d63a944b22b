"""graspstate.sim"""
