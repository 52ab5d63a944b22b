# DemoConfig for `python -m graspstate.app.view_shift --config docs/results/view-shift-48.yaml --seed S --out DIR`:
# the demo's defaults with 48 trials per object (twice the training views in the randomised regime);
# session 6, docs/results/camera.md "With 48 trials per object". The loop settings are unused by the study.
trials_per_object: 48
starts: [excessive]
controllers: [adaptive]
# the checker scene these studies were measured on (the demo's default before session 11)
trial: {photo_textures: 0.0}
