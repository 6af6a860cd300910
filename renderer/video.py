"""Video files through PyAV: frames in (Load Image on a movie), preview movies out.

PyAV (``av``, FFmpeg's libraries) is imported only when a video is read or
written.  Frames are numbered from 1 (frame 1 is the first decoded frame), as
image sequences off a camera usually are, so ``clip.mov`` replays to
``clip.0001.png`` ….  Reading is sequential: one open decoder per file is
kept, and asking for a later frame decodes forward from where it stands (an
earlier one reopens the file), so a batch over a movie decodes it once.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from .errors import InputError

__all__ = ["VIDEO_SUFFIXES", "MOVIE_CODECS", "is_video", "VideoInfo", "video_info", "read_video_frame",
           "write_movie"]

#: File suffixes read as video (lower case).
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".avi", ".webm", ".mxf")
#: Preview movie codecs: name -> (FFmpeg encoder, pixel format, options).
MOVIE_CODECS = {"h264": ("libx264", "yuv420p", {"crf": "18", "preset": "medium"}),
                "prores": ("prores_ks", "yuv422p10le", {"profile": "2"})}


def is_video(path: str | os.PathLike) -> bool:
    """True when ``path``'s suffix is one of :data:`VIDEO_SUFFIXES`."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def _av():
    try:
        import av
    except ImportError:  # pragma: no cover - av is a dependency; a broken install says so
        raise InputError("reading or writing video needs PyAV (pip install av)") from None
    return av


@dataclass(frozen=True)
class VideoInfo:
    """A video's first video stream: size in pixels, frame count and rate (frames per second)."""

    width: int
    height: int
    frames: int
    fps: float


def _open(path: Path):
    av = _av()
    if not path.is_file():
        raise InputError(f"{path}: no such video file")
    try:
        container = av.open(str(path), mode="r")
    except (av.FFmpegError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a video PyAV can read ({exc})") from None
    if not container.streams.video:
        container.close()
        raise InputError(f"{path}: holds no video stream")
    return container


def video_info(path: str | os.PathLike) -> VideoInfo:
    """The size, frame count and rate of a video (the count by decoding when the header lacks it)."""
    p = Path(path)
    av = _av()
    container = _open(p)
    try:
        stream = container.streams.video[0]
        width, height = int(stream.codec_context.width), int(stream.codec_context.height)
        fps = float(stream.average_rate) if stream.average_rate else 0.0
        frames = int(stream.frames or 0)
        if frames <= 0:
            try:
                frames = sum(1 for _ in container.decode(stream))
            except av.FFmpegError as exc:
                raise InputError(f"{p}: the video cannot be decoded ({exc})") from None
        return VideoInfo(width, height, frames, fps)
    finally:
        container.close()


class _Reader:
    """One open decoder of a file, standing after frame ``next - 1``."""

    def __init__(self, path: Path, stamp) -> None:
        self.path, self.stamp = path, stamp
        self.container = _open(path)
        self.stream = self.container.streams.video[0]
        self.frames = self.container.decode(self.stream)
        self.next = 1

    def close(self) -> None:
        self.container.close()


_LOCK = threading.Lock()
_READER: _Reader | None = None


def read_video_frame(path: str | os.PathLike, frame: int, max_pixels: int | None = None) -> np.ndarray:
    """Frame ``frame`` (1-based) of a video as (H, W, 3) uint8 sRGB.

    ``max_pixels``: refuse a video whose frames are larger, from its header,
    before anything is decoded.

    Raises
    ------
    InputError
        Not a readable video, larger than ``max_pixels``, or it has fewer frames.
    """
    global _READER
    av = _av()
    p = Path(path).resolve()
    if frame < 1:
        raise InputError(f"{p}: frame {frame}: video frames are numbered from 1")
    st = p.stat() if p.exists() else None
    stamp = (st.st_mtime_ns, st.st_size) if st else None
    with _LOCK:
        reader = _READER
        if reader is None or reader.path != p or reader.stamp != stamp or frame < reader.next:
            if reader is not None:
                reader.close()
            _READER = reader = None
            reader = _READER = _Reader(p, stamp)
        ctx = reader.stream.codec_context
        if max_pixels is not None and int(ctx.width) * int(ctx.height) > max_pixels:
            raise InputError(f"{p}: its frames are {ctx.width} x {ctx.height} pixels, more than the limit of "
                             f"{max_pixels / 1e6:g} megapixels; nothing was decoded")
        try:
            while True:
                try:
                    decoded = next(reader.frames)
                except StopIteration:
                    raise InputError(f"{p}: has {reader.next - 1} frames, frame {frame} was asked for") from None
                reader.next += 1
                if reader.next - 1 == frame:
                    return decoded.to_ndarray(format="rgb24")
        except av.FFmpegError as exc:
            reader.close()
            _READER = None
            raise InputError(f"{p}: frame {frame} cannot be decoded ({exc})") from None


def write_movie(frames: Iterable[np.ndarray], path: str | os.PathLike, *, fps: float = 24.0,
                codec: str = "h264") -> int:
    """Encode linear RGB frames (H, W, 3) float into a preview movie, atomically.

    Parameters
    ----------
    frames : iterable of (H, W, 3) float arrays
        Linear light; encoded to sRGB and clipped, as an 8-bit image is.
        Every frame must have the first one's size (odd sizes are cropped by
        one pixel for 4:2:x chroma).
    path : str or PathLike
        The movie (``.mp4`` for H.264, ``.mov`` for ProRes, or either).
    fps : float
        Frame rate.
    codec : str
        ``h264`` (libx264, yuv420p, CRF 18) or ``prores`` (ProRes 422 HQ, 10 bit).

    Returns
    -------
    int
        The frames written.
    """
    from fractions import Fraction

    from .atomic import atomic_path
    from .colour import linear_to_srgb
    av = _av()
    if codec not in MOVIE_CODECS:
        raise InputError(f"movie codec {codec!r}: choose one of {', '.join(MOVIE_CODECS)}")
    encoder, pix_fmt, options = MOVIE_CODECS[codec]
    count = 0
    with atomic_path(path) as tmp:
        container = av.open(str(tmp), mode="w", format="mov" if Path(path).suffix.lower() == ".mov" else "mp4")
        try:
            stream = None
            for image in frames:
                rgb = np.asarray(image, np.float32)[..., :3]
                if stream is None:
                    h, w = rgb.shape[0] - rgb.shape[0] % 2, rgb.shape[1] - rgb.shape[1] % 2
                    stream = container.add_stream(encoder, rate=Fraction(fps).limit_denominator(1001))
                    stream.width, stream.height, stream.pix_fmt = w, h, pix_fmt
                    stream.options = dict(options)
                if rgb.shape[0] < h or rgb.shape[1] < w:
                    raise InputError(f"{path}: frame {count + 1} is {rgb.shape[1]}×{rgb.shape[0]}, smaller "
                                     f"than the first ({w}×{h})")
                code = np.round(np.clip(linear_to_srgb(np.clip(rgb[:h, :w], 0.0, 1.0)), 0.0, 1.0) * 255.0)
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(code.astype(np.uint8)), format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
                count += 1
            if stream is None:
                raise InputError(f"{path}: no frames to write")
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()
    return count
