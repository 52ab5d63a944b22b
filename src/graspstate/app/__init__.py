"""The main job and its report: the pipeline that drives sim, training and control (the top layer).

Beside the demo, the camera studies (docs/results/camera.md), each a function with a
``python -m graspstate.app.<name>`` entry point: ``view_shift`` (a model trained at one camera view
or at randomised views, scored at moved views), ``ablation`` (the modality ablation over seeds) and
``occlusion`` (what the visual branch looks at)."""
