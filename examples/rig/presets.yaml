# graspstate record --rig examples/rig/twin.yaml --presets examples/rig/presets.yaml --out data/lab
seed: 0
objects:
  tofu_box:
    - {width_mm: 62, force_n: 5, label: sliding}
    - {width_mm: 54, force_n: 14, label: appropriate}
    - {width_mm: 44, force_n: 32}                 # no label: the twin's physics label (a real rig needs one)
  yogurt_cup:
    - {width_mm: 57, force_n: 4}
    - {width_mm: 50, force_n: 12}
