"""graspstate.rig: the live rig (real transports or the digital twin), above hardware, control and sim."""
