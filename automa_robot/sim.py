"""Process-wide robosuite setup and the fast offscreen render path."""

from __future__ import annotations

import logging
import os
from typing import Any

_configured = False


def configure_runtime() -> None:
    """Pick a headless GL backend, quiet robosuite and use top-row-first images; idempotent."""
    global _configured
    if _configured:
        return
    # MuJoCo reads MUJOCO_GL at import time, so this must run before robosuite is imported.
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    # llvmpipe spawns one thread per core by default; with several workers that oversubscribes.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    # robosuite warns about optional extras while importing; silence logging just for that.
    logging.disable(logging.WARNING)
    try:
        import robosuite.macros as macros
    finally:
        logging.disable(logging.NOTSET)

    # Row 0 at the top of the image, as in OpenCV and every image library; the labels assume it.
    macros.IMAGE_CONVENTION = "opencv"
    macros.CONSOLE_LOGGING_LEVEL = "ERROR"
    import contextlib
    import io

    import robosuite  # noqa: F401  (import after the macros so they take effect)

    # robosuite.wrappers prints a gym notice on import; gym is not used here.
    with contextlib.redirect_stdout(io.StringIO()):
        import robosuite.wrappers  # noqa: F401

    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    for handler in logging.getLogger("robosuite_logs").handlers:
        handler.setLevel(logging.ERROR)
    _configured = True


def controller_config(robot: str) -> dict[str, Any]:
    """The OSC pose controller config for ``robot`` (delta actions: 1.0 = 5 cm or 0.5 rad)."""
    configure_runtime()
    from robosuite.controllers import load_composite_controller_config

    return load_composite_controller_config(controller="BASIC", robot=robot)


def apply_fast_render(env: Any) -> None:
    """Turn off shadows, reflections, skybox and MSAA; size the offscreen buffer to the camera."""
    import mujoco

    context = env.sim._render_context_offscreen
    if context is None:
        return
    # These three passes dominate llvmpipe's frame time and add nothing a policy needs.
    for flag in (
        mujoco.mjtRndFlag.mjRND_SHADOW,
        mujoco.mjtRndFlag.mjRND_REFLECTION,
        mujoco.mjtRndFlag.mjRND_SKYBOX,
    ):
        context.scn.flags[flag] = 0
    model = env.sim.model._model
    # The default 640x480 buffer is cleared and resolved every frame, whatever the viewport;
    # robosuite grows it again by itself if a larger image is ever asked for.
    width = max(getattr(env, "camera_widths", None) or [model.vis.global_.offwidth])
    height = max(getattr(env, "camera_heights", None) or [model.vis.global_.offheight])
    if (model.vis.quality.offsamples, model.vis.global_.offwidth, model.vis.global_.offheight) != (
        0,
        width,
        height,
    ):
        # Sample count and size are fixed when the context is made, so rebuild it.
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = width
        model.vis.global_.offheight = height
        context.gl_ctx.make_current()
        context.con.free()
        context._set_mujoco_context_and_buffers()
