# The paper's rig: UR3 + OnRobot RG2 (Compute Box) + XELA uSkin 4x4 + USB wrist camera.
# graspstate live --rig examples/rig/rig.yaml --run runs/demo/runs/fusion
xela:
  url: ws://127.0.0.1:5000        # the XELA server (run it on this PC, or sync the clocks)
  sensor: "1"                     # the 4x4 pad's entry; other sensors on the server are skipped
  encoding: raw                   # raw counts against the unloaded pad; "calibrated" uses the server's N
  counts_per_pixel: [8, 8, 16]    # must match how your training data were encoded
  baseline_frames: 10
rg2:
  host: 192.168.1.1               # Compute Box, Modbus TCP
  port: 502
  unit: 65
  fingertip_offset: true          # grip with control 16: widths between the pads
  busy_timeout_s: 3.0
  force_quantum_n: null           # 2.0 for the paper's older tool-flange RG2
arm:
  kind: ur                        # ur_rtde
  host: 192.168.1.2
camera:
  source: 0                       # /dev/video0; a file or stream URL works too
  crop: center                    # or [x, y, w, h]
  size: null                      # null: the model's image size
  jpeg_quality: 95                # through the dataset's JPEG, as the training frames
  stamps: receipt
protocol:                         # from the trial's first camera frame
  close_at_s: 0.1
  lift_at_s: 0.45
  lift_mm: 20
  lift_speed_mm_s: 10
  hold_s: 0.2
safety:
  stale_s: 0.1                    # older tactile/camera data: hold the command
  lost_s: 0.5                     # no data this long, or the XELA server gone: stop the lift, hold the grasp
