# The digital twin and the rig that talks to it, in one file:
#   graspstate twin --config examples/rig/twin.yaml
#   graspstate live --rig examples/rig/twin.yaml --run runs/demo/runs/fusion
# The device sections are derived from twin: (ports on its host); any of them may be given to override.
twin:
  host: 127.0.0.1
  xela_port: 5000
  modbus_port: 5020
  camera_port: 8080
  arm_port: 5030
  object: tofu_box                # on the table at start-up; live/record place each object themselves
  image_size: 48                  # the demo model's image size
  fingertip_offset_mm: 8.0
  trial:                          # sim.trial.TrialConfig fields: the demo's appearance randomisation
    random_colours: 1.0
    size_jitter: 0.1
