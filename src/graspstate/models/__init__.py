"""graspstate.models"""
