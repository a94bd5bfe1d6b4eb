"""Watching a game: GIF/MP4 animations and the interactive HTML page, opened in a real browser."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from perimeter_defense import plotting
from perimeter_defense.cli import main
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments.recording import play_recorded
from perimeter_defense.plotting.animation import _top_view_axes, _TopView
from perimeter_defense.plotting.style import _new_figure
from perimeter_defense.policies.registry import make_policy
from perimeter_defense.sim.scenarios import sample_scenario


@pytest.fixture(scope="module")
def game():
    _, trajectory = play_recorded(sample_scenario(4, seed=0), make_policy("expert"))
    return trajectory.snapshots(0), trajectory.radius, plotting.events_from_trajectory(trajectory)


def test_gif_has_the_requested_size_and_frames(game, tmp_path):
    history, radius, events = game
    path = tmp_path / "a.gif"
    plotting.save_animation(history, radius, path, events=events, size=(320, 240), max_frames=5)
    with Image.open(path) as gif:
        assert gif.size == (320, 240) and gif.n_frames == 5


def test_mp4_is_written_with_the_requested_fps_and_size(game, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio_ffmpeg

    history, radius, events = game
    path = tmp_path / "a.mp4"
    plotting.save_animation(
        history, radius, path, events=events, size=(321, 240), fps=7, max_frames=6
    )
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240)  # rounded down to even for the codec
    assert meta["fps"] == pytest.approx(7)
    assert sum(1 for _ in reader) == 6


def test_mp4_without_the_video_extra_names_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(PerimeterDefenseError, match=r"perimeter-defense\[video\]"):
        plotting.check_animation_path(tmp_path / "a.mp4")


def test_each_frame_title_counts_what_happened_so_far(game):
    history, radius, events = game
    fig = _new_figure((8.4, 6.0))
    view = _TopView(_top_view_axes(fig), radius, 5.0, "expert: 4 vs 4", counts_in_title=True)
    view.update(history[0], events, history[:1])
    assert view.ax.get_title() == "expert: 4 vs 4: 0 captures, 0 intrusions"
    view.update(history[-1], events, history)
    n = sum(e.kind == "capture" for e in events)
    assert view.ax.get_title().startswith(f"expert: 4 vs 4: {n} capture")


def test_the_clock_box_covers_no_marker(game):
    history, radius, events = game
    fig = plotting.plot_top_view(history[-1], radius, events=events, history=history)
    fig.canvas.draw()
    ax = fig.axes[0]
    clock = next(t for t in ax.texts if t.get_text().startswith("t = "))
    box = clock.get_window_extent()
    inside = ax.get_window_extent()
    assert box.x0 >= inside.x1  # beside the axes, below the legend


def test_cli_animate_options(capsys, tmp_path):
    path = tmp_path / "a.gif"
    code = main(
        [
            "simulate",
            "--team-size",
            "3",
            "--animate",
            str(path),
            "--fps",
            "4",
            "--size",
            "300x200",
        ]  # fmt: skip
    )
    assert code == 0
    with Image.open(path) as gif:
        assert gif.size == (300, 200)
        assert gif.info["duration"] == 250
    capsys.readouterr()
    for bad, needle in (("a.avi", ".gif or .mp4"), ("a.gif --size 10", "WIDTHxHEIGHT")):
        argv = ["simulate", "--animate", str(tmp_path / bad.split()[0]), *bad.split()[1:]]
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
        assert code == 2 and needle in capsys.readouterr().err


def _html(game, tmp_path):
    pytest.importorskip("plotly")
    history, radius, events = game
    path = tmp_path / "view.html"
    plotting.save_html_view(history, radius, path, title="expert: 4 vs 4", events=events,
                            max_frames=20)  # fmt: skip
    return path


def test_html_view_is_self_contained(game, tmp_path):
    text = _html(game, tmp_path).read_text()
    assert "<script src=" not in text  # plotly.js inlined: the page works offline
    assert '"Play"' in text and '"Pause"' in text and "sliders" in text
    assert "scatter3d" in text and "surface" in text
    assert text.count('"name":"') >= 20  # one frame per instant


def test_view_without_the_view_extra_names_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "plotly", None)
    with pytest.raises(PerimeterDefenseError, match=r"perimeter-defense\[view\]"):
        plotting.check_view_path(tmp_path / "v.html")
    with pytest.raises(PerimeterDefenseError, match=".html"):
        plotting.check_view_path(tmp_path / "v.htm")


def _browser() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.mark.slow
def test_html_view_draws_in_a_headless_browser(game, tmp_path):
    browser = _browser()
    if browser is None:
        pytest.skip("no Chromium installed (Debian: apt-get install chromium)")
    page = _html(game, tmp_path)
    shot = tmp_path / "shot.png"
    flags = [
        "--headless", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--hide-scrollbars", "--window-size=1000,760",
        "--virtual-time-budget=8000",
    ]  # fmt: skip
    subprocess.run(
        [browser, *flags, f"--screenshot={shot}", page.as_uri()],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert shot.exists(), "the browser wrote no screenshot"
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)

    def share(rgb: tuple[int, int, int]) -> float:
        return float((np.abs(pixels - np.array(rgb)).sum(axis=-1) < 60).mean())

    assert share((31, 119, 180)) > 1e-4, "no defender (blue) drawn"
    assert share((214, 39, 40)) > 1e-4, "no intruder (red) drawn"
    assert share((44, 160, 44)) > 1e-4, "no perimeter (green) drawn"
    dom = subprocess.run(
        [browser, *flags, "--dump-dom", page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    ).stdout
    assert "slider-container" in dom and "updatemenu" in dom and "gl-container" in dom


def test_a_video_ffmpeg_fails_to_finish_never_replaces_the_old_one(game, tmp_path, monkeypatch):
    """ffmpeg that dies at the trailer (a full disk) is an error naming the file, and the
    video already there stays as it was."""
    pytest.importorskip("imageio_ffmpeg")
    import imageio_ffmpeg

    fake = tmp_path / "ffmpeg"
    fake.write_text(
        "#!/bin/sh\ncat > /dev/null\n"
        "echo 'Error writing trailer of out.mp4: No space left on device' >&2\nexit 1\n"
    )
    fake.chmod(0o755)
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(fake))
    history, radius, events = game
    path = tmp_path / "out.mp4"
    path.write_bytes(b"the good video")
    with pytest.raises(OSError, match="No space left") as info:
        plotting.save_animation(history, radius, path, events=events, max_frames=3)
    assert info.value.filename == str(path)
    assert path.read_bytes() == b"the good video"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_a_gif_too_large_to_hold_is_refused_before_any_frame(tmp_path):
    with pytest.raises(PerimeterDefenseError, match="million pixels.*mp4"):
        plotting.check_animation_path(tmp_path / "a.gif", (1920, 1080))
    plotting.check_animation_path(tmp_path / "a.gif", (1920, 1080), max_frames=50)
    plotting.check_animation_path(tmp_path / "a.gif")  # the default size fits


@pytest.mark.parametrize(
    "script, message",
    [
        ("exit 0", "stopped reading the frames after 0"),  # never reads its input
        ("cat > /dev/null\nexit 0", r"wrote no complete MP4 video \(0 bytes\) of the 3 sent"),
        (
            'cat > /dev/null\nhead -c 100 "$REAL" > "$OUT"',
            r"wrote no complete MP4 video \(100 bytes\)",
        ),
        ('cat > /dev/null\nhead -c -1 "$REAL" > "$OUT"', "wrote no complete MP4 video"),
        ('cat > /dev/null\ncp "$REAL" "$OUT"', "wrote a video of 1 frames .* of the 3 sent"),
    ],
)
def test_a_video_ffmpeg_only_claims_to_write_never_replaces_the_old_one(
    game, tmp_path, monkeypatch, script, message
):
    """ffmpeg that exits 0 without reading its frames, or writes nothing, part of a file or
    fewer frames than it was sent, is an error naming the file; the old video stays."""
    pytest.importorskip("imageio_ffmpeg")
    import imageio_ffmpeg

    history, radius, events = game
    real = tmp_path / "real.mp4"
    plotting.save_animation(history, radius, real, events=events, max_frames=1)
    fake = tmp_path / "ffmpeg"
    # the output file is ffmpeg's last argument
    fake.write_text(f"#!/bin/sh\nfor OUT; do :; done\nREAL={real}\n{script}\n")
    fake.chmod(0o755)
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(fake))
    path = tmp_path / "out.mp4"
    path.write_bytes(b"the good video")
    with pytest.raises(OSError, match=message) as info:
        plotting.save_animation(history, radius, path, events=events, max_frames=3)
    assert info.value.filename == str(path)
    assert path.read_bytes() == b"the good video"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_the_frames_of_a_written_video_are_counted_from_its_index(game, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from perimeter_defense.plotting.animation import mp4_frame_count

    history, radius, events = game
    path = tmp_path / "a.mp4"
    plotting.save_animation(history, radius, path, events=events, max_frames=7)
    assert mp4_frame_count(path) == 7
    data = path.read_bytes()
    cut = tmp_path / "cut.mp4"
    for size in (0, 8, 40, len(data) // 2, len(data) - 1):
        cut.write_bytes(data[:size])
        assert mp4_frame_count(cut) is None
