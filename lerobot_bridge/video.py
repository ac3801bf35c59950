"""MP4 video in and out, through PyAV (the only module of dualres that imports ``av``).

Frames are HxWx3 uint8 RGB arrays. The writer gives frame ``i`` the presentation time ``i / fps``
s (time base ``1 / fps``), so a LeRobot reader finds frame ``i`` of an episode that starts at
``from_timestamp`` at ``from_timestamp + i / fps`` exactly. H.264 (libx264) is preferred: every
LeRobot video backend (torchcodec, PyAV, torchvision) decodes it; AV1 (libsvtav1, LeRobot's own
default) is the fallback when the local FFmpeg has no x264.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

from dualres.data.errors import ContractError

PIX_FMT = "yuv420p"
CODECS = ("libx264", "libsvtav1", "libaom-av1", "mpeg4")  # first one this FFmpeg has wins
CODEC_NAMES = {"libx264": "h264", "libsvtav1": "av1", "libaom-av1": "av1", "mpeg4": "mpeg4"}


@dataclass(frozen=True)
class VideoConfig:
    """How camera streams are encoded; saved in ``meta/dualres.json``."""

    codec: str = ""  # an FFmpeg encoder name; "" = the first of CODECS available here
    crf: int = 18  # constant rate factor: lower = closer to the source, larger files
    preset: str = "veryfast"  # libx264 speed preset (libsvtav1: "8")
    gop: int = 10  # a key frame every this many frames: random access costs at most gop decodes
    threads: int = 0  # encoder threads (0: FFmpeg decides)

    def __post_init__(self) -> None:
        if not 0 <= self.crf <= 63:
            raise ValueError(f"crf must be in [0, 63], got {self.crf}")
        if self.gop < 1:
            raise ValueError(f"gop must be >= 1, got {self.gop}")


def available_codec(preferred: str = "") -> str:
    """The encoder to use: ``preferred`` when given (it must exist), else the first of CODECS."""
    have = av.codecs_available
    if preferred:
        if preferred not in have:
            raise ContractError(
                f"video codec {preferred!r} is not in this PyAV's FFmpeg; available here: "
                + ", ".join(c for c in CODECS if c in have)
            )
        return preferred
    for codec in CODECS:
        if codec in have:
            return codec
    raise ContractError("this PyAV's FFmpeg has none of the encoders " + ", ".join(CODECS))


def _options(codec: str, config: VideoConfig) -> dict[str, str]:
    options = {"g": str(config.gop), "crf": str(config.crf)}
    if codec == "libx264":
        options["preset"] = config.preset
    elif codec == "libsvtav1":
        options["preset"] = "8" if not config.preset.isdigit() else config.preset
    if config.threads:
        options["threads"] = str(config.threads)
    return options


@dataclass
class VideoWriter:
    """Appends frames to one MP4 file; the frame count is the next frame's index."""

    path: Path
    fps: int
    width: int
    height: int
    config: VideoConfig = field(default_factory=VideoConfig)
    frames: int = 0

    def __post_init__(self) -> None:
        self.codec = available_codec(self.config.codec)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container: Any = av.open(os.fspath(self.path), "w", format="mp4")
        stream: Any = self._container.add_stream(
            self.codec, rate=self.fps, options=_options(self.codec, self.config)
        )
        stream.width, stream.height, stream.pix_fmt = self.width, self.height, PIX_FMT
        stream.time_base = Fraction(1, self.fps)
        self._stream = stream

    def add(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self.height, self.width, 3):
            raise ContractError(
                f"{self.path}: frame {self.frames} is {rgb.shape[1]}x{rgb.shape[0]}, the video "
                f"is {self.width}x{self.height}; every frame of a camera must have one size"
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        frame.time_base = Fraction(1, self.fps)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()

    def abort(self) -> None:
        with contextlib.suppress(Exception):  # already failing: the file is thrown away
            self._container.close()


def decode_frames(
    path: Path, from_s: float = 0.0, to_s: float = float("inf")
) -> Iterator[tuple[float, np.ndarray]]:
    """(time in s, RGB frame) of every frame with ``from_s - 1e-4 <= time < to_s - 1e-4``.

    A file that cannot be opened or decoded (truncated, not a video) raises ContractError naming
    it; so does one without a video stream.
    """
    try:
        container: Any = av.open(os.fspath(path), "r")
    except (av.FFmpegError, OSError) as exc:
        raise ContractError(f"{path}: not a readable video ({exc}); is it truncated?") from exc
    try:
        if not container.streams.video:
            raise ContractError(f"{path}: holds no video stream")
        stream = container.streams.video[0]
        base = float(stream.time_base)
        if from_s > 0:
            container.seek(int(from_s / base), stream=stream, backward=True, any_frame=False)
        for frame in container.decode(stream):
            t = float(frame.pts) * base if frame.pts is not None else float(frame.time)
            if t < from_s - 1e-4:
                continue
            if t >= to_s - 1e-4:
                break
            yield t, frame.to_ndarray(format="rgb24")
    except av.FFmpegError as exc:
        raise ContractError(
            f"{path}: the video cannot be decoded ({exc}); is it truncated?"
        ) from exc
    finally:
        container.close()


def probe(path: Path) -> dict[str, Any]:
    """The ``video.*`` facts of a file's first video stream (as LeRobot records them)."""
    with av.open(os.fspath(path), "r") as container:
        stream: Any = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.name,
            "video.pix_fmt": stream.pix_fmt,
        }
