# DemoConfig for `python -m graspstate.app.view_shift --config docs/results/view-shift-48-aug-photo.yaml --seed S --jitter 1.5 --out DIR`:
# view-shift-48-aug.yaml on the demo's photo-like objects (session 11, docs/results/camera.md "Session 11").
# The loop settings are unused.
trials_per_object: 48
starts: [excessive]
controllers: [adaptive]
augment: {rotate: 0.15, zoom: 0.1}
trial: {photo_textures: 1.0}
