test_objects: [tofu_box, yogurt_cup, bath_sponge]
val_count: 2
batch_size: 8
lr: 0.0001
