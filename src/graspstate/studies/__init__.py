"""Studies above the demo: the camera's view-shift test, the multi-seed modality ablation and the
occlusion map of what the visual branch looks at (docs/results/camera.md). Each is a function with a
``python -m graspstate.studies.<name>`` entry point; like the demo, they sit above sim, training
and control."""
