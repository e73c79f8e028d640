"""Shared helpers of the study tests (not a test module): tiny settings and output checks."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# Fewer path samples: the runs stay real PathProblem runs, only cheaper (tests must stay fast).
SMALL = {"n_samples": 30}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def check_png(path: Path) -> None:
    """A real, non-blank PNG: signature, size, decodable, and pixels that vary."""
    from matplotlib.image import imread

    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert len(data) > 5_000, f"{path} is suspiciously small ({len(data)} bytes)"
    image = imread(path)  # (H, W, 3 or 4) floats in [0, 1]
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200, image.shape
    assert float(image[..., :3].std()) > 0.03, f"{path} looks blank"
    rgb = (image[::2, ::2, :3] * 255).astype(np.int64)  # (H/2, W/2, 3)
    colours = np.unique(rgb[..., 0] * 65536 + rgb[..., 1] * 256 + rgb[..., 2])
    assert colours.size > 50, f"{path} has too few colours ({colours.size})"


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def num(text: str) -> float:
    return float(text) if text not in ("", "None") else float("nan")


def drawn_texts(fig) -> list:
    """The texts a draw of ``fig`` shows (non-empty, visible): the tick labels of the ticks inside
    each axis' view, axis labels, titles, legend entries, annotations. Draws ``fig`` (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.draw(fig.canvas.get_renderer())  # runs the layout engine, places the ticks

    def showing(t):
        return t.get_visible() and bool(t.get_text().strip())

    tick_labels, shown = set(), []
    for ax in fig.axes:
        for axis in ax._axis_map.values():
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(abs(lo), abs(hi), 1e-300)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                tick_labels.update(map(id, (tick.label1, tick.label2)))
                if ax.axison and axis.get_visible() and lo - eps <= tick.get_loc() <= hi + eps:
                    shown += [t for t in (tick.label1, tick.label2) if showing(t)]
    shown += [t for t in fig.findobj(Text) if id(t) not in tick_labels and showing(t)
              and (t.axes is None or t.axes.get_visible())]
    return list(dict.fromkeys(shown))


def layout_problems(fig, tolerance: float = 0.5) -> list[str]:
    """What makes ``fig`` hard to read: a text (tick label, axis label, title, legend entry) that
    sticks out of the figure, or two texts that overlap. Empty when the figure is readable."""
    texts = drawn_texts(fig)
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    problems = []
    boxes = [(t, t.get_window_extent(renderer)) for t in texts]
    for t, b in boxes:
        if (b.x0 < box.x0 - tolerance or b.y0 < box.y0 - tolerance or b.x1 > box.x1 + tolerance
                or b.y1 > box.y1 + tolerance):
            problems.append(f"{t.get_text()!r} at {b.bounds} outside the figure {box.bounds}")
    for i, (t, b) in enumerate(boxes):
        for u, c in boxes[i + 1:]:
            w = min(b.x1, c.x1) - max(b.x0, c.x0)
            h = min(b.y1, c.y1) - max(b.y0, c.y0)
            if w > tolerance and h > tolerance:
                problems.append(f"{t.get_text()!r} overlaps {u.get_text()!r}")
    return problems


def capture_figures(monkeypatch) -> dict:
    """Record every figure the study's figure functions save: path name -> Figure (then saved as usual)."""
    from nurbs_env.study import figures

    made, save = {}, figures._save

    def recording(fig, path):
        made[Path(path).name] = fig
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", recording)
    return made


def assert_readable(made: dict) -> None:
    """No figure in ``made`` (name -> Figure) has a text outside it or two texts that overlap."""
    assert made, "no figure was drawn"
    problems = {name: p for name, fig in made.items() if (p := layout_problems(fig))}
    assert not problems, problems


def assert_redrawn_figures_readable(out: Path, tmp_path: Path, monkeypatch) -> None:
    """Redraw the study in ``out`` from its stored runs (into a copy) and assert that every figure it writes
    is captured and readable (:func:`assert_readable`)."""
    import shutil

    from nurbs_env.study.render import render_study

    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("figures"))
    made = capture_figures(monkeypatch)
    render_study(copy)
    assert sorted(made) == sorted(p.name for p in (copy / "figures").iterdir())
    assert_readable(made)
