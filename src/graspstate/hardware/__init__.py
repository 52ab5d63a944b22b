"""graspstate.hardware"""
