"""Animations of a recorded game, one top view per frame, as GIF or MP4."""

from __future__ import annotations

import os
import struct
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_path
from perimeter_defense.plotting.events import Event, events_from_history
from perimeter_defense.plotting.style import _check_snapshot, _extent, _new_figure
from perimeter_defense.plotting.top_view import _top_view_axes, _TopView
from perimeter_defense.sim.outcome import Snapshot

#: Largest number of frames an animation keeps; longer histories are subsampled.
MAX_FRAMES = 200

#: Default frame size in pixels (width, height).
DEFAULT_SIZE = (840, 600)
#: Most pixels a GIF's frames may hold together (frames x width x height): a GIF encoder keeps
#: every frame until the file is written, so this bounds its memory (200 frames of 1280 x 720,
#: a few hundred megabytes). MP4 streams its frames through ffmpeg and has no such bound.
MAX_GIF_PIXELS = 200 * 1280 * 720

#: Frame rates an animation may have: a GIF stores whole milliseconds per frame (0 past
#: 1000 fps), and no screen shows more than a few hundred.
MAX_FPS = 240

#: Animation formats by suffix.
ANIMATION_FORMATS = (".gif", ".mp4")


def _frame_indices(length: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` evenly spaced indices into ``length`` items, the last included."""
    if length <= max_frames:
        return np.arange(length)
    return np.unique(np.round(np.linspace(0, length - 1, max_frames)).astype(int))


def check_fps(fps: object) -> None:
    """Refuse a frame rate outside ``[1, MAX_FPS]`` (``--fps``)."""
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= MAX_FPS:
        raise PerimeterDefenseError(
            f"--fps must be a whole number of frames per second in [1, {MAX_FPS}]; got {fps!r}"
        )


def check_animation_path(
    path: str | os.PathLike, size: tuple[int, int] = DEFAULT_SIZE, max_frames: int = MAX_FRAMES
) -> None:
    """Refuse an animation that cannot be written (suffix, size, a GIF over
    :data:`MAX_GIF_PIXELS`, the ``video`` extra for MP4) before any game is played."""
    suffix = Path(path).suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise PerimeterDefenseError(
            f"--animate expects a .gif or .mp4 file; got {os.fspath(path)!r}"
        )
    width, height = size
    if not (64 <= width <= 7680 and 64 <= height <= 4320):
        raise PerimeterDefenseError(
            f"--size {width}x{height} is out of range: each side from 64 to 7680x4320 pixels"
        )
    if suffix == ".gif" and max_frames * width * height > MAX_GIF_PIXELS:
        raise PerimeterDefenseError(
            f"a GIF of {max_frames} frames of {width}x{height} holds"
            f" {max_frames * width * height / 1e6:.0f} million pixels, over the"
            f" {MAX_GIF_PIXELS / 1e6:.0f} million a GIF may hold in memory; use a smaller --size"
            " or an .mp4 file"
        )
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ModuleNotFoundError:
            raise PerimeterDefenseError(
                "MP4 needs the video extra: pip install 'perimeter-defense[video]'"
            ) from None


def save_animation(
    history: Sequence[Snapshot],
    radius: float,
    path: str | os.PathLike,
    title: str | None = None,
    fps: int = 10,
    max_frames: int = MAX_FRAMES,
    dpi: int | None = None,
    trails: bool = True,
    size: tuple[int, int] = DEFAULT_SIZE,
    events: Sequence[Event] | None = None,
    progress: bool = False,
) -> None:
    """Write the game as a GIF or MP4 of top views (by the suffix of ``path``), atomically.

    The view is fixed over the whole game; capture and intrusion markers appear as they
    happen; each frame's title shows the captures and intrusions so far and its box the
    elapsed time. Histories longer than ``max_frames`` snapshots are subsampled evenly (the
    first and last snapshots are always kept).

    Args:
        history: recorded snapshots (``play(..., record=True).history`` or
            ``Trajectory.snapshots()``).
        radius: dome radius ``R``.
        path: output ``.gif`` or ``.mp4`` file (MP4 needs the ``video`` extra).
        title: title shown above every frame, before the counts so far.
        fps: frames per second.
        max_frames: largest number of frames.
        dpi: resolution of the frames; default from ``size``.
        trails: draw each agent's path so far.
        size: ``(width, height)`` of the frames in pixels (MP4: rounded down to even).
        events: exact events (default: rebuilt from ``history``).
        progress: show a progress bar while frames are drawn.
    """
    if not history:
        raise PerimeterDefenseError("cannot animate an empty history; record the game first")
    check_fps(fps)
    if max_frames < 1:
        raise PerimeterDefenseError(f"max_frames must be >= 1; got {max_frames}")
    check_animation_path(path, size, max_frames)
    _check_snapshot(history[0], radius)
    mp4 = Path(path).suffix.lower() == ".mp4"
    width, height = (size[0] // 2 * 2, size[1] // 2 * 2) if mp4 else size
    if dpi is not None:
        width, height = round(8.4 * dpi), round(6.0 * dpi)
    events = list(events) if events is not None else events_from_history(history)
    extent = _extent(radius, [np.asarray(s.intruders, dtype=float) for s in history])
    fig = _new_figure((8.4, 8.4 * height / width))
    fig.set_dpi(width / 8.4)
    view = _TopView(_top_view_axes(fig), radius, extent, title, counts_in_title=True)
    indices = _frame_indices(len(history), max_frames)

    def frames() -> Iterator[np.ndarray]:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(indices), unit="frame", desc="animation", leave=False)
        # blitting: the axes, ticks, legend and title are drawn only when they change
        moving = view.moving_artists()
        for artist in moving:
            artist.set_animated(True)
        canvas: Any = fig.canvas
        background, drawn = None, None
        try:
            for k in indices:
                view.update(history[k], events, history if trails else None)
                if background is None or view.static_key() != drawn:
                    canvas.draw()
                    background = canvas.copy_from_bbox(fig.bbox)
                    drawn = view.static_key()
                else:
                    canvas.restore_region(background)
                for artist in moving:
                    fig.draw_artist(artist)
                rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]  # type: ignore[attr-defined]
                yield _fit(rgb, width, height)
                if bar is not None:
                    bar.update()
        finally:
            if bar is not None:
                bar.close()

    with atomic_path(path) as tmp:
        if mp4:
            _write_mp4(tmp, frames(), (width, height), fps)
        else:
            _write_gif(tmp, frames(), fps)


def _fit(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Crop or pad (white) a frame to exactly ``width`` x ``height``."""
    out = np.full((height, width, 3), 255, dtype=np.uint8)
    h, w = min(height, rgb.shape[0]), min(width, rgb.shape[1])
    out[:h, :w] = rgb[:h, :w]
    return out


def _write_gif(path: Path, frames: Iterator[np.ndarray], fps: int) -> None:
    from PIL import Image

    # frames are handed to the encoder one at a time: no list of RGB frames beside its own
    first = Image.fromarray(next(frames))
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=(Image.fromarray(frame) for frame in frames),
        duration=int(1000 / fps),
        loop=0,
    )


def _write_mp4(path: Path, frames: Iterator[np.ndarray], size: tuple[int, int], fps: int) -> None:
    """Pipe the frames through ffmpeg (H.264); raise unless ffmpeg read every frame, reports
    success and wrote a video holding them all, so a video cut short (a full disk at the
    trailer, an encoder that exits 0 early, say) never replaces a good file."""
    import errno
    import subprocess

    import imageio_ffmpeg

    # H.264 in yuv420p needs even sides: an odd one loses its last row or column
    width, height = size[0] // 2 * 2, size[1] // 2 * 2
    command = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{width}x{height}",
        "-r",
        str(fps),
        "-i",
        "-",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-f",
        "mp4",
        "-movflags",
        "+faststart",
        str(path),
    ]
    sent, stopped = 0, False
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=log, stderr=log)
        assert proc.stdin is not None
        try:
            for frame in frames:
                proc.stdin.write(np.ascontiguousarray(frame[:height, :width]).tobytes())
                sent += 1
            proc.stdin.close()
        except BrokenPipeError:
            stopped = True  # ffmpeg stopped reading: an error even if it then exits 0
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        code = proc.wait()
        log.seek(0)
        lines = [x for x in log.read().decode(errors="replace").splitlines() if x.strip()]
    if code != 0:
        why = lines[-1].strip() if lines else f"exit status {code}"
        if "No space left" in why:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        raise OSError(errno.EIO, f"ffmpeg could not write the video: {why[:200]}", str(path))
    if stopped:
        raise OSError(
            errno.EIO, f"ffmpeg stopped reading the frames after {sent} (exit status 0)", str(path)
        )
    # an exit status of 0 is not proof: the video must hold every frame sent
    held = mp4_frame_count(path) if path.exists() else None
    if held != sent:
        written = path.stat().st_size if path.exists() else 0
        found = "no complete MP4 video" if held is None else f"a video of {held} frames"
        raise OSError(
            errno.EIO, f"ffmpeg wrote {found} ({written:,} bytes) of the {sent} sent", str(path)
        )


def _boxes(read, start: int, end: int) -> list[tuple[bytes, int, int]] | None:
    """``(kind, payload start, end)`` of the MP4 boxes that tile ``[start, end)`` exactly,
    their headers read by ``read(offset, count)``; ``None`` if they do not (a file cut short
    ends inside its last box)."""
    out, i = [], start
    while i < end:
        head = read(i, 16)
        if len(head) < 8:
            return None
        size, kind = struct.unpack_from(">I4s", head)
        header = 8
        if size == 1:  # a 64-bit size follows the kind
            if len(head) < 16:
                return None
            size, header = struct.unpack_from(">Q", head, 8)[0], 16
        elif size == 0:  # the box runs to the end
            size = end - i
        if size < header or i + size > end:
            return None
        out.append((kind, i + header, i + size))
        i += size
    return out


#: Largest ``moov`` box read to count a video's frames (a few kilobytes per thousand frames).
MAX_MOOV_BYTES = 64 << 20


def mp4_frame_count(path: Path) -> int | None:
    """Frames of the first track of an MP4 file (the sample count of its ``stsz`` box), or
    ``None`` unless its top-level boxes tile the file and hold ``ftyp``, ``moov`` and a
    non-empty ``mdat``: a check of a written video that needs no decoder and reads only its
    index, never the frames."""
    with open(path, "rb") as f:

        def read(offset: int, count: int) -> bytes:
            f.seek(offset)
            return f.read(count)

        top = _boxes(read, 0, os.fstat(f.fileno()).st_size)
        if top is None:
            return None
        kinds = {kind: (begin, end) for kind, begin, end in reversed(top)}
        if not {b"ftyp", b"moov", b"mdat"} <= set(kinds) or kinds[b"mdat"][0] == kinds[b"mdat"][1]:
            return None
        begin, end = kinds[b"moov"]
        if end - begin > MAX_MOOV_BYTES:
            return None
        moov = read(begin, end - begin)

    def within(offset: int, count: int) -> bytes:
        return moov[offset : offset + count]

    begin, end = 0, len(moov)
    for name in (b"trak", b"mdia", b"minf", b"stbl", b"stsz"):
        found = [(b, e) for kind, b, e in _boxes(within, begin, end) or () if kind == name]
        if not found:
            return None
        begin, end = found[0]
    if end - begin < 12:  # version and flags, the common sample size, the sample count
        return None
    return int(struct.unpack_from(">I", moov, begin + 8)[0])
