# sweep-base.yaml plus the reference frame (beyond the paper; docs/results/camera.md): every visual
# window starts with the frame at the lift start, so C3D-VTFN's visual input has m + 1 frames.
test_objects: [tofu_box, yogurt_cup, bath_sponge]
val_count: 2
batch_size: 8
lr: 0.0001
start_offset: 2  # windows from the lift's first camera frame (recorded from 0.4 s, lift at 0.45 s: frame 2 at 30 Hz)
augment: true
reference_frame: true
