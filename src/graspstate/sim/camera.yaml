# The simulated wrist camera and what it sees (sim/camera.py loads and checks this file).
#
# The paper's rig (Cui et al., ICRA 2020, §IV-A) has a 1080p USB camera mounted on top of the
# gripper, looking down past the fingers at the grasped object; the GSA dataset's frames are that
# view cropped to a square and resized to 112x112. Here the camera is in the lift stage's frame
# (origin: the pad centres' midpoint; x the grasp axis, z up), so it moves with the gripper.
#
# Nominal pose: every trial uses it when TrialConfig.view_jitter is 0. A fixed shifted view adds
# TrialConfig.camera_{dx,dy,dz}_mm / camera_{pitch,roll,fov}_deg; view_jitter = s (0-2) draws, per trial,
# a uniform offset in +- s x each range below (s = 1: the full ranges). Each drawn pose is written
# in the case's camera_pose.npy (columns: x_mm, y_mm, z_mm, pitch_deg, roll_deg, fovy_deg).
# (Session 5: lowered and tilted from [0, -45, 115] mm, 68 deg, 58 deg, so the fingertips and the
# object's side are in view and a slip shows as the object sinking between the fingers: visual-only
# F1 with a reference frame 88.1 / 89.3 / 86.7 against 74.5 / 77.4 / 87.3, seeds 0-2, docs/results/camera.md.)
nominal:
  pos_mm: [0.0, -65.0, 95.0]   # behind the fingers' plane (-y) and above the pads
  pitch_deg: 53.0              # view direction below the horizontal, looking towards +y
  roll_deg: 0.0
  fovy_deg: 66.0               # vertical field of view of the square (cropped) frame
  supersample: 2               # rendered at this many times the image size, then area-resized (anti-aliasing)
view_jitter:                   # +- ranges at view_jitter = 1
  x_mm: 12.0
  y_mm: 12.0
  z_mm: 12.0
  pitch_deg: 8.0
  roll_deg: 8.0
  fovy_deg: 6.0
# Lighting, exposure, clutter and texture ranges at TrialConfig.scene_randomisation = 1; at s < 1 each
# range shrinks towards its nominal value (the first number of ambient/diffuse/gain ranges' midpoint).
lighting:
  ambient: [0.15, 0.45]        # headlight ambient level (grey)
  diffuse: [0.2, 0.6]          # headlight diffuse level
  lamp_diffuse: [0.3, 0.9]     # the room lamp's level
  lamp_offset_m: 0.35          # +- lamp position offset (x, y)
  colour_temperature: [0.85, 1.15]  # red/blue balance of the lights (1: white)
exposure:
  gain_ev: 0.6                 # +- exposure gain, in stops
  gamma: [0.85, 1.15]
  white_balance: 0.08          # +- per-channel gain
  noise_dn: [0.5, 4.0]         # sensor noise std per frame and pixel, in 8-bit levels
  vignetting: [0.0, 0.35]      # darkening of the corners (share)
clutter:
  count: [0, 6]                # background objects on the table (visual only: no contacts, no mass)
  size_mm: [12.0, 45.0]
  keep_out_mm: 80.0            # none closer than this to the grasp (xy), so none touches the fingers
  area_mm: [-160.0, 160.0, -40.0, 220.0]  # x_min, x_max, y_min, y_max on the table
