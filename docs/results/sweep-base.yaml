# Base TrainConfig of the sweeps on the demo's simulated data (README, "Main job").
test_objects: [tofu_box, yogurt_cup, bath_sponge]
val_count: 2
batch_size: 8
lr: 0.0001
start_offset: 2  # windows from the lift's first camera frame (recorded from 0.4 s, lift at 0.45 s: frame 2 at 30 Hz)
augment: true  # training-time visual jitter: without it C3D-VTFN's fusion fell below tactile-only (68.5 vs 76.5)
