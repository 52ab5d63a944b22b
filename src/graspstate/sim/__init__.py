"""graspstate.sim: the MuJoCo rig simulator and the dataset generator (docs/simulator.md).

``import mujoco`` already sets up the OpenGL backend named by ``MUJOCO_GL`` and fails with an obscure
PyOpenGL error when that backend's library is missing; the package import turns that into an error
that names ``MUJOCO_GL`` and the remedy.
"""

import os

try:
    import mujoco  # noqa: F401
except Exception as exc:  # noqa: BLE001 - PyOpenGL raises AttributeError, not ImportError
    backend = os.environ.get("MUJOCO_GL")
    if not backend:
        raise
    raise ImportError(
        f"importing mujoco failed with MUJOCO_GL={backend!r} ({type(exc).__name__}: {exc}). "
        "Set MUJOCO_GL=egl (needs libEGL, e.g. Mesa) or MUJOCO_GL=osmesa (needs libOSMesa), or unset it."
    ) from exc
