"""graspstate.training"""
