"""graspstate.control"""
