"""graspstate: is a grasp on a deformable object sliding, appropriate or excessive?

Visual-tactile grasp state assessment after C3D-VTFN (Cui et al., ICRA 2020), with baselines, a
MuJoCo simulator of the paper's rig and closed-loop grasp adjustment.
"""

__version__ = "0.1.0"
