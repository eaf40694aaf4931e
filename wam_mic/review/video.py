"""An MP4 of a WAM run rendered offscreen by MuJoCo from a review camera, frames for the recording.

The MP4 (H.264, yuv420p, playable everywhere) is encoded by the ``ffmpeg`` binary that the
PyPI package ``imageio-ffmpeg`` ships (the optional dependency ``video``): no system package
is needed. The recording gets the same frames as JPEG images (``rr.EncodedImage``) on
``sim_time``, which every Rerun viewer shows without a video decoder of its own (the native
viewer decodes H.264 only through an ``ffmpeg`` on ``PATH``).
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wam_mic.errors import InputError
from wam_mic.review.entities import nearest_ticks, replay
from wam_mic.sim import gl

if TYPE_CHECKING:
    from wam_mic.experiments.run import RunResult

DEFAULT_FPS = 25.0
"""Frames per simulated second [Hz]."""


@dataclass(frozen=True)
class Video:
    """A rendered video of a run, plain data: the MP4 file and the frames (the recording logs
    them, :func:`wam_mic.review.recording.log_video`)."""

    path: Path
    """The MP4 file."""
    times: np.ndarray
    """Simulated time of each frame from the run's first tick, shape (F,), [s]."""
    frames_jpeg: tuple[bytes, ...]
    """Each frame, JPEG-encoded (F of them)."""
    camera: str
    """The MuJoCo camera it was rendered from."""


def frame_ticks(time: np.ndarray, fps: float) -> np.ndarray:
    """Indices of the ticks nearest to ``t0, t0 + 1/fps, ...`` up to the last tick, shape (F,)."""
    return nearest_ticks(time, fps, through_end=True)


def write_video(
    result: RunResult,
    path: str | os.PathLike,
    *,
    camera: str = "side",
    fps: float = DEFAULT_FPS,
    width: int = 640,
    height: int = 480,
    shadows: bool = False,
    jpeg_quality: int = 85,
) -> Video:
    """Render the WAM run ``result`` from ``camera`` into the MP4 ``path`` (folders created).

    Each frame replays the logged state through MuJoCo's kinematics (joints, bag, hand and
    the posed human), as the recording does, then renders it offscreen with MuJoCo's
    ``mjr_render`` (EGL on a machine without a display, whatever ``MUJOCO_GL`` said).
    Shadows are off by default: with a software OpenGL they triple the cost of a frame
    (~0.12 s at 640 x 480 without).

    Args:
        result: a WAM run (a :class:`~wam_mic.experiments.run.RunResult` with ``log.q``).
        path: the MP4 file to write.
        camera: one of the scene's review cameras (``"side"``, ``"front"``, ``"ee"``).
        fps: frames per simulated second [Hz].
        width, height: frame size [px], at most the scene's offscreen buffer (1280 x 960).
        shadows: render shadows.
        jpeg_quality: JPEG quality of the frames kept for the recording (1-95).

    Raises:
        InputError: a unit-mass run (there is no scene to render), a bad camera, size or rate.
        ImportError: imageio-ffmpeg is not installed (``pip install 'wam_mic[video]'``).
    """
    scene = result.scene
    if scene is None or result.log.q is None:
        raise InputError("video: a unit-mass run has no robot or scene to render")
    if not (np.isfinite(fps) and fps > 0.0):
        raise InputError(f"fps: expected a positive frame rate, got {fps!r}")
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ImportError(
            "video: MP4 encoding needs imageio-ffmpeg (pip install 'wam_mic[video]')"
        ) from exc
    import mujoco
    from PIL import Image

    model = scene.model
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        raise InputError(f"camera: the scene has no camera {camera!r}")
    buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
    if not (0 < width <= buffer[0] and 0 < height <= buffer[1]):
        raise InputError(f"width, height: {width} x {height} exceeds {buffer[0]} x {buffer[1]}")
    # H.264 in yuv420p needs even sizes; 16 keeps every encoder's macroblocks whole.
    if width % 16 or height % 16:
        raise InputError(f"width, height: must be multiples of 16, got {width} x {height}")

    log = result.log
    ticks = frame_ticks(log.time, fps)
    data = mujoco.MjData(model)
    scene.reset(data)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.mp4")
    frames = []
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (width, height), fps=fps, codec="libx264", quality=7, macro_block_size=16
    )
    try:
        writer.send(None)  # start ffmpeg
        with _Offscreen(model, camera, width, height, shadows=shadows) as render:
            for n in ticks:
                replay(scene, data, log, n)
                mujoco.mj_forward(model, data)  # kinematics, and the cameras and lights
                pixels = render(data)
                writer.send(pixels)
                jpeg = io.BytesIO()
                Image.fromarray(pixels).save(jpeg, format="JPEG", quality=jpeg_quality)
                frames.append(jpeg.getvalue())
        writer.close()
        os.replace(tmp, path)
    finally:
        writer.close()
        tmp.unlink(missing_ok=True)
    return Video(path, log.time[ticks] - log.time[0], tuple(frames), camera)


def _gl_context_class():
    """The OpenGL context to render with: EGL without a display, else MuJoCo's choice.

    Chosen here rather than through ``MUJOCO_GL``, which MuJoCo reads once, when first
    imported: whichever module imported it first (with GLFW, its default) would otherwise
    leave a headless process unable to render.
    """
    if gl.use_egl():
        from mujoco.egl import GLContext
    else:
        from mujoco.rendering.classic.gl_context import GLContext
    return GLContext


class _Offscreen:
    """Offscreen rendering of one MuJoCo camera; called with an ``MjData``, returns the
    frame, shape (height, width, 3), uint8, top row first."""

    def __init__(self, model, camera: str, width: int, height: int, *, shadows: bool) -> None:
        import mujoco

        self._mujoco = mujoco
        self._model = model
        self._gl = _gl_context_class()(width, height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=10_000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def __call__(self, data) -> np.ndarray:
        mujoco = self._mujoco
        mujoco.mjv_updateScene(
            self._model,
            data,
            self._option,
            None,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._context)
        return np.ascontiguousarray(self._pixels[::-1])  # OpenGL's rows run bottom-up

    def __enter__(self) -> _Offscreen:
        return self

    def __exit__(self, *exc) -> None:
        self._context.free()
        self._gl.free()
