"""The camera video of a LeRobot v3 dataset: ``VideoFile`` encodes episodes one after another into an
mp4 (``lerobot``), ``decode_video`` reads one episode's frames back (``lerobot_import``). PyAV (ffmpeg)
is imported where a video is encoded or decoded: it loads ffmpeg's shared libraries, which importing
the export for its names, schema or statistics does not need."""
from __future__ import annotations

import fractions
import math
import os
from pathlib import Path

import numpy as np

from tacit_pipeline.export.lerobot_format import LeRobotExportConfig


class VideoFile:
    """One mp4 of a camera feature: episodes appended one after another, frame k at pts k / fps."""

    def __init__(self, path: Path, fps: int, width: int, height: int, config: LeRobotExportConfig):
        import av  # PyAV: ffmpeg's encoders and the mp4 muxer; imported here, as it loads ffmpeg (module docstring)

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its banner on stderr unless told errors only
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.fps, self.frames, self.bytes = path, fps, 0, 0
        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream(config.video_codec, rate=fps)
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, config.pix_fmt
        self.stream.time_base = fractions.Fraction(1, fps)
        self.stream.options = {"crf": str(config.crf), "g": str(config.gop)}
        self._av = av

    def _mux(self, packets) -> None:
        for p in packets:
            self.bytes += p.size
            self.container.mux(p)

    def add(self, rgb: np.ndarray) -> tuple[float, float]:
        """Append (T, H, W, 3) uint8 frames; returns the episode's (from_timestamp, to_timestamp)."""
        start = self.frames
        for frame in rgb:
            vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            vf.pts = self.frames
            self.frames += 1
            self._mux(self.stream.encode(vf))
        return start / self.fps, self.frames / self.fps

    def close(self) -> dict:
        """Flush and close; returns the ``video.*`` info of the stream as written."""
        self._mux(self.stream.encode())
        self.container.close()
        with self._av.open(str(self.path)) as c:
            s = c.streams.video[0]
            return {"video.height": s.height, "video.width": s.width,
                    "video.codec": s.codec_context.codec.canonical_name, "video.pix_fmt": s.pix_fmt,
                    "video.fps": self.fps, "video.channels": 3}


def decode_video(path: Path, from_ts: float, to_ts: float, tol: float) -> np.ndarray:
    """(n, H, W, 3) uint8 frames of ``path`` with from_ts <= pts time < to_ts (within ``tol``)."""
    import av  # PyAV: ffmpeg's decoders; imported here, as it loads ffmpeg (module docstring)

    frames = []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        tb = s.time_base
        c.seek(max(0, int(math.floor(from_ts / tb))), stream=s, backward=True, any_frame=False)
        for f in c.decode(s):
            t = float(f.pts * tb)
            if t < from_ts - tol:
                continue
            if t >= to_ts - tol:
                break
            frames.append(f.to_ndarray(format="rgb24"))
    return np.stack(frames) if frames else np.zeros((0, 0, 0, 3), np.uint8)
