# DemoConfig for `python -m graspstate.app.view_shift --config docs/results/view-shift-48-aug.yaml --seed S --jitter 1.5 --out DIR`:
# view-shift-48.yaml plus turning and zooming the training frames (VisualAugment rotate / zoom: up to
# +-13.5 deg and +-10 %), session 10, docs/results/camera.md "Session 10". The loop settings are unused.
trials_per_object: 48
starts: [excessive]
controllers: [adaptive]
augment: {rotate: 0.15, zoom: 0.1}
# the checker scene these studies were measured on (the demo's default before session 11)
trial: {photo_textures: 0.0}
