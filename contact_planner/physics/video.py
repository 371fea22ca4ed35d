"""Pictures of a MuJoCo rollout: frames rendered off-screen (EGL), written as MP4, GIF or PNG strips.

Headless rendering uses Mesa's EGL (`MUJOCO_GL=egl`, set by the package unless the caller chose another);
video files are written by imageio (MP4 through its ffmpeg plugin, GIF through Pillow).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")


class FrameRecorder:
    """Renders the world every 1/fps s of simulated time with a camera following the body's centre.

    Sizes are multiples of 16 (video codecs' macro blocks). Software EGL renders about 4 frames/s here.
    """

    def __init__(self, fps: float = 30.0, width: int = 640, height: int = 352, distance_m: float = 0.6,
                 max_frames: int = 3000):
        if not 1 <= fps <= 120:
            raise ValueError(f"fps must be in [1, 120], got {fps}")
        self.fps, self.width, self.height, self.distance = fps, width, height, distance_m
        self.max_frames = max_frames
        self.frames: list[np.ndarray] = []
        self.next_s = 0.0
        self._renderer: mujoco.Renderer | None = None
        self._camera = mujoco.MjvCamera()
        self._camera.azimuth, self._camera.elevation, self._camera.distance = 120.0, -30.0, distance_m

    def __call__(self, world) -> None:
        if world.time + 1e-9 < self.next_s or len(self.frames) >= self.max_frames:
            return
        if self._renderer is None:
            self._renderer = mujoco.Renderer(world.model, self.height, self.width)
        seg = world.data.xpos[1 : 1 + world.robot.n_segments]
        self._camera.lookat[:] = [seg[:, 0].mean(), seg[:, 1].mean(), 0.03]
        self._renderer.update_scene(world.data, self._camera)
        self.frames.append(self._renderer.render().copy())
        self.next_s = world.time + 1.0 / self.fps

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def write(self, path: str | Path) -> Path:
        """Write the frames as a video (.mp4, .gif) at fps; returns the path."""
        import imageio.v3 as iio

        path = Path(path)
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(f"video files end in {' or '.join(VIDEO_SUFFIXES)}, got {path.name!r}")
        if not self.frames:
            raise ValueError("no frames were rendered")
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".gif":
            iio.imwrite(path, np.stack(self.frames), duration=1000.0 / self.fps, loop=0)
        else:
            iio.imwrite(path, np.stack(self.frames), fps=self.fps)  # imageio's ffmpeg plugin (H.264)
        return path

    def write_strip(self, folder: str | Path, count: int = 8) -> list[Path]:
        """`count` frames spread over the run as PNG files frame_00.png, ... in `folder`."""
        import imageio.v3 as iio

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        idx: list[int] = (np.unique(np.linspace(0, len(self.frames) - 1, count).round().astype(int)).tolist()
                          if self.frames else [])
        out = []
        for k, i in enumerate(idx):
            p = folder / f"frame_{k:02d}.png"
            iio.imwrite(p, self.frames[i])
            out.append(p)
        return out

