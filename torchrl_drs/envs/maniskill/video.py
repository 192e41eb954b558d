"""Episode videos: collect the frames of one env and write each episode to a file.

:class:`~torchrl_drs.envs.ManiSkillEnv` uses :class:`EpisodeVideoWriter` for its
``record_video`` option (env 0 of the batch, rendered through ManiSkill's
``render_rgb_array``). torchrl's :class:`~torchrl.envs.transforms.VideoRecorder`
is not used because it needs a logger and pixels in every tensordict of the batch;
an evaluation video of one env needs neither.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import torch

__all__ = ["VIDEO_FORMATS", "EpisodeVideoWriter", "write_video"]

#: The file formats :func:`write_video` knows.
VIDEO_FORMATS: tuple[str, ...] = ("mp4", "gif")
VideoFormat = Literal["mp4", "gif"]


def _as_frame(frame: np.ndarray | torch.Tensor) -> np.ndarray:
    if isinstance(frame, torch.Tensor):
        frame = frame.detach().cpu().numpy()
    frame = np.asarray(frame)
    if frame.ndim == 4 and frame.shape[0] == 1:
        frame = frame[0]
    if frame.ndim != 3 or frame.shape[-1] not in (3, 4):
        raise ValueError(f"a video frame must be [H, W, 3] (RGB), got shape {frame.shape}.")
    if frame.dtype != np.uint8:
        if np.issubdtype(frame.dtype, np.floating) and frame.max(initial=0.0) <= 1.0:
            frame = frame * 255.0
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    return frame[..., :3]


def write_video(
    path: str | os.PathLike,
    frames: Sequence[np.ndarray | torch.Tensor],
    fps: float = 20.0,
) -> Path:
    """Writes RGB frames ``[H, W, 3]`` (uint8) to an mp4 (H.264, imageio-ffmpeg) or gif file.

    The format comes from the file's suffix (``.mp4`` or ``.gif``).

    Args:
        path (str or PathLike): the file to write; its folder is created.
        frames (sequence of arrays or tensors): the frames, ``[H, W, 3]`` uint8 (or
            floats in ``[0, 1]``); all of the same size.
        fps (float): frames per second. Defaults to ``20.0``.

    Returns:
        The path written.

    Examples:
        >>> import tempfile, imageio.v3 as iio, numpy as np
        >>> frames = [np.full((16, 16, 3), 40 * i, dtype=np.uint8) for i in range(4)]
        >>> with tempfile.TemporaryDirectory() as d:
        ...     out = write_video(f"{d}/clip.gif", frames, fps=10)
        ...     iio.imread(out).shape
        (4, 16, 16, 3)
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in VIDEO_FORMATS:
        raise ValueError(
            f"video file {path} must end in one of {['.' + f for f in VIDEO_FORMATS]}."
        )
    if not frames:
        raise ValueError(f"no frames to write to {path}.")
    import imageio.v3 as iio

    stack = np.stack([_as_frame(f) for f in frames])
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "gif":
        iio.imwrite(path, stack, extension=".gif", duration=1000.0 / fps, loop=0)
    else:
        # imageio-ffmpeg's H.264 (yuv420p); sizes that are not a multiple of 16 are
        # padded up by imageio.
        iio.imwrite(path, stack, plugin="FFMPEG", fps=fps, codec="libx264")
    return path


class EpisodeVideoWriter:
    """Collects the frames of one env and writes one video file per episode.

    Frames are added with :meth:`add`; :meth:`end_episode` writes the episode so
    far to ``<directory>/<prefix>_<index>.<format>`` (index counted from 0) and
    starts a new one. :meth:`close` writes an unfinished episode.

    Args:
        directory (str or PathLike): the folder of the videos (created on first write).
        video_format (str): ``"mp4"`` or ``"gif"``. Defaults to ``"mp4"``.
        fps (float): frames per second. Defaults to ``20.0``.
        prefix (str): file name prefix. Defaults to ``"episode"``.
        max_episodes (int, optional): stop recording after this many files.
            Defaults to ``None`` (no limit).

    Examples:
        >>> import tempfile, numpy as np
        >>> with tempfile.TemporaryDirectory() as d:
        ...     writer = EpisodeVideoWriter(d, video_format="gif", fps=10)
        ...     for i in range(3):
        ...         writer.add(np.zeros((8, 8, 3), dtype=np.uint8))
        ...     [p.name for p in [writer.end_episode()]]
        ['episode_0000.gif']
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        video_format: VideoFormat = "mp4",
        fps: float = 20.0,
        prefix: str = "episode",
        max_episodes: int | None = None,
    ) -> None:
        if video_format not in VIDEO_FORMATS:
            raise ValueError(
                f"video_format must be one of {list(VIDEO_FORMATS)}, got {video_format!r}."
            )
        self.directory = Path(directory)
        self.video_format = video_format
        self.fps = float(fps)
        self.prefix = prefix
        self.max_episodes = max_episodes
        self.paths: list[Path] = []
        self._frames: list[np.ndarray] = []

    @property
    def active(self) -> bool:
        """Whether frames are still being recorded (``max_episodes`` not reached)."""
        return self.max_episodes is None or len(self.paths) < self.max_episodes

    def add(self, frame: np.ndarray | torch.Tensor) -> None:
        """Appends a frame ``[H, W, 3]`` (or ``[1, H, W, 3]``) to the current episode."""
        if self.active:
            self._frames.append(_as_frame(frame))

    def end_episode(self) -> Path | None:
        """Writes the current episode (if it has frames) and starts a new one.

        Returns:
            The file written, or ``None`` when there was nothing to write.
        """
        frames, self._frames = self._frames, []
        if not frames or not self.active:
            return None
        path = self.directory / f"{self.prefix}_{len(self.paths):04d}.{self.video_format}"
        write_video(path, frames, fps=self.fps)
        self.paths.append(path)
        return path

    def close(self) -> Path | None:
        """Writes an unfinished episode, if any."""
        return self.end_episode()
